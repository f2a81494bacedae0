"""Build the agent a `--llm` name asks for: a calibration baseline, the heuristic, or MapGPT on a model."""

from __future__ import annotations

from pathlib import Path

from mapgpt_cli.agent.baselines import BASELINES, RandomAgent
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.config import RunConfig


def build_agent(config: RunConfig, *, data_dir: Path) -> AgentHandle:
    """The agent `config.agent` describes, ready for the episode loop."""
    agent = config.agent
    if agent.llm == "random":
        return AgentHandle(agent=RandomAgent(seed=agent.seed))
    if agent.is_baseline:
        return AgentHandle(agent=BASELINES[agent.llm]())
    # Deferred for start-up time only: a baseline run never loads httpx, sqlite or the prompt stack.
    from mapgpt_cli.agent.llm_setup import build_model_agent

    return build_model_agent(config, data_dir=data_dir)
