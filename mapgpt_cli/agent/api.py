"""The one module an agent author imports: `from mapgpt_cli.agent.api import AgentSpec, Decision, ...`.

An agent is declared once as an `AgentSpec` (name, description, options class, needs, builder,
optional offline hook) named in the `mapgpt.agents` entry-point group; `mapgpt run --agent NAME`
then gives it the whole harness: concurrency, the response cache, resume, retries, rate limits,
the Batch API, sweeps, scoring, replay and the report. See docs/agents.md.

The pieces, in the order an episode uses them:
- the builder gets a `BuildContext`: the run's `RunConfig`, the agent's options instance, the data
  folder and, for an agent with `needs_model=True`, the `Model` handle (`await model.complete(request)`
  goes through the cache, retries and rate limits; `model.usage(response)` gives the step's token,
  cost, latency and cache fields);
- the built `Agent` starts one `EpisodePolicy` per `Episode` (with the episode's `Scan`, the navigation
  graph: `neighbours`, `distance`, `shortest_path`, `position`);
- the loop asks `await policy.decide(sim, step)`: the `Simulator` holds the current viewpoint and
  heading (`sim.state`), the candidates with heading, elevation and distance (`sim.candidates()`,
  `panorama_candidates`), and what was walked (`sim.trajectory`);
- the policy answers a `Decision`: stop, or a `path` of adjacent viewpoints to walk, with a
  `StepRecord` the log writes (its `extra` dict holds the agent's own fields; replay shows them).
- with `--grounding` (REVERIE), a spec with `grounds=True` has policies with
  `async ground(sim, step, objects) -> Grounding`: after the stop, the loop hands it the annotated
  `ObjectSighting`s visible there and logs its `Grounding.record` (`ground_record` for a rule-based
  answer); `Grounding.obj_id` becomes the episode's `pred_obj_id` (predObjId), scored as RGS / RGSPL;
- an agent with an `offline` hook (for `--dry-run` and `prompts show`) keeps the `Prompt` it last
  sent, whose `ActionOption`s say where each option leads (the dry run's walks choose among them);
  one whose prompts are plain text gives its `OfflineBuild` a `dry_reply` that writes the reply
  walking where the walk's chooser says (agent/navgpt/dry_run.py is one).
"""

from __future__ import annotations

from mapgpt_cli.agent.agent_spec import PROMPT_FLAGS as PROMPT_FLAGS
from mapgpt_cli.agent.agent_spec import AgentSpec as AgentSpec
from mapgpt_cli.agent.agent_spec import BuildContext as BuildContext
from mapgpt_cli.agent.agent_spec import NoOptions as NoOptions
from mapgpt_cli.agent.agent_spec import OfflineBuild as OfflineBuild
from mapgpt_cli.agent.agent_spec import OfflineContext as OfflineContext
from mapgpt_cli.agent.agent_spec import OfflinePolicy as OfflinePolicy
from mapgpt_cli.agent.base import PARSE_NA as PARSE_NA
from mapgpt_cli.agent.base import PARSE_OK as PARSE_OK
from mapgpt_cli.agent.base import Agent as Agent
from mapgpt_cli.agent.base import Decision as Decision
from mapgpt_cli.agent.base import EpisodePolicy as EpisodePolicy
from mapgpt_cli.agent.base import StepRecord as StepRecord
from mapgpt_cli.agent.grounding import Grounding as Grounding
from mapgpt_cli.agent.grounding import GroundingPolicy as GroundingPolicy
from mapgpt_cli.agent.grounding import ground_record as ground_record
from mapgpt_cli.agent.model import ChatBackend as ChatBackend
from mapgpt_cli.agent.model import Model as Model
from mapgpt_cli.agent.observations import ObservationSource as ObservationSource
from mapgpt_cli.agent.observations import load_captions as load_captions
from mapgpt_cli.agent.observations import text_observation as text_observation
from mapgpt_cli.agent.prompts import ActionOption as ActionOption
from mapgpt_cli.agent.prompts import Prompt as Prompt
from mapgpt_cli.config import RunConfig as RunConfig
from mapgpt_cli.data.episodes import Episode as Episode
from mapgpt_cli.data.objects import ObjectSighting as ObjectSighting
from mapgpt_cli.llm.types import ChatRequest as ChatRequest
from mapgpt_cli.llm.types import ChatResponse as ChatResponse
from mapgpt_cli.sim.scan import Scan as Scan
from mapgpt_cli.sim.simulator import AgentState as AgentState
from mapgpt_cli.sim.simulator import Candidate as Candidate
from mapgpt_cli.sim.simulator import NavigableLocation as NavigableLocation
from mapgpt_cli.sim.simulator import Simulator as Simulator
from mapgpt_cli.sim.simulator import direction_phrase as direction_phrase
from mapgpt_cli.sim.simulator import navigable_locations as navigable_locations
from mapgpt_cli.sim.simulator import panorama_candidates as panorama_candidates

__all__ = [
    "PARSE_NA",
    "PARSE_OK",
    "PROMPT_FLAGS",
    "ActionOption",
    "Agent",
    "AgentSpec",
    "AgentState",
    "BuildContext",
    "Candidate",
    "ChatBackend",
    "ChatRequest",
    "ChatResponse",
    "Decision",
    "Episode",
    "EpisodePolicy",
    "Grounding",
    "GroundingPolicy",
    "Model",
    "NavigableLocation",
    "NoOptions",
    "ObjectSighting",
    "ObservationSource",
    "OfflineBuild",
    "OfflineContext",
    "OfflinePolicy",
    "Prompt",
    "RunConfig",
    "Scan",
    "Simulator",
    "StepRecord",
    "direction_phrase",
    "ground_record",
    "load_captions",
    "navigable_locations",
    "panorama_candidates",
    "text_observation",
]
