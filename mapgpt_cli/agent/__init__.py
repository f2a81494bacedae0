"""The agents: MapGPT, the heuristic and the baselines, one episode's loop, prompts and reply parsing.

What other layers and users may import from `mapgpt_cli.agent`; names load on first use, so
importing the package stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.agent.action_options import parse_action_options as parse_action_options
    from mapgpt_cli.agent.base import Agent as Agent
    from mapgpt_cli.agent.base import Decision as Decision
    from mapgpt_cli.agent.base import StepRecord as StepRecord
    from mapgpt_cli.agent.baselines import OracleAgent as OracleAgent
    from mapgpt_cli.agent.baselines import RandomAgent as RandomAgent
    from mapgpt_cli.agent.baselines import StopAgent as StopAgent
    from mapgpt_cli.agent.factory import build_agent as build_agent
    from mapgpt_cli.agent.handle import AgentHandle as AgentHandle
    from mapgpt_cli.agent.heuristic.reply import heuristic_agent as heuristic_agent
    from mapgpt_cli.agent.loop import EpisodeRun as EpisodeRun
    from mapgpt_cli.agent.loop import run_episode as run_episode
    from mapgpt_cli.agent.mapgpt import MapGPTAgent as MapGPTAgent
    from mapgpt_cli.agent.mapgpt_options import MapGPTOptions as MapGPTOptions
    from mapgpt_cli.agent.parse import parse_reply as parse_reply
    from mapgpt_cli.agent.prompts import build_prompt as build_prompt
    from mapgpt_cli.agent.topo_map import TopologicalMap as TopologicalMap

__getattr__ = lazy_exports(__name__)
