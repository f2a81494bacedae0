"""The built-in agents' specs: mapgpt, heuristic, oracle, random, stop.

pyproject.toml names each in the `mapgpt.agents` entry-point group, the path a third-party agent
takes too. This module stays light (a baseline run never loads the model or prompt stack): each
builder imports what its agent needs when it is called.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.agent_spec import PROMPT_FLAGS, AgentSpec, BuildContext, NoOptions, OfflineBuild, OfflineContext
from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions, run_flag_values, run_options
from mapgpt_cli.errors import ConfigError


def build_mapgpt(ctx: BuildContext[MapGPTOptions]) -> Agent:
    """The paper's agent on the run's model."""
    from mapgpt_cli.agent.mapgpt import MapGPTAgent

    assert ctx.model is not None  # needs_model: the run always hands one
    options = run_options(ctx.config, ctx.options, ctx.model.spec)
    return MapGPTAgent(options, ctx.model, ctx.model.spec, data_dir=ctx.data_dir)


def offline_mapgpt(ctx: OfflineContext[MapGPTOptions]) -> OfflineBuild:
    """MapGPT on a local backend (the dry run's walks, `prompts show`); images named, not read, without --images."""
    from mapgpt_cli.agent.mapgpt import MapGPTAgent

    extra: dict[str, Any] = {}
    notes: tuple[str, ...] = ()
    images_dir = ctx.config.agent.images_dir
    if not ctx.read_images and (ctx.config.agent.observations or ctx.model.observations) == "images":
        if images_dir is None:
            notes = ("no --images given: images are counted by rule (detail low), none is read",)
        elif not images_dir.is_dir():
            notes = (
                f"images folder {images_dir} does not exist (yet): images are counted by rule (detail low); "
                "the run itself needs it",
            )
        if images_dir is None or not images_dir.is_dir():
            extra["images_dir"] = ctx.data_dir  # any existing folder stands in for the image root
    options = run_options(ctx.config, ctx.options, ctx.model, **extra)
    agent = MapGPTAgent(options, ctx.backend, ctx.model, image_loader=ctx.image_loader, data_dir=ctx.data_dir)
    return OfflineBuild(agent, options.stop_after, Path(options.images_dir or ctx.data_dir), notes)


MAPGPT: AgentSpec[MapGPTOptions] = AgentSpec(
    name="mapgpt",
    description="MapGPT (Chen et al., ACL 2024): map-guided prompting with adaptive path planning",
    build=build_mapgpt,
    options=MapGPTOptions,
    needs_model=True,
    observations="model",
    data=("connectivity", "captions or views"),
    run_flags=PROMPT_FLAGS,
    grounds=True,
    offline=offline_mapgpt,
)

# The run flags the heuristic follows: it reads text and writes text (a JSON reply with --output json).
HEURISTIC_FLAGS = (
    "dataset",
    "map_mode",
    "planning",
    "stop_after",
    "output",
    "captions_file",
    "objects",
    "prompts_file",
)


def build_heuristic(ctx: BuildContext[NoOptions]) -> Agent:
    """MapGPT's prompts answered by rule instead of a model (agent/heuristic); it reads each prompt's parts."""
    from mapgpt_cli.agent.heuristic import heuristic_agent

    given = {k: v for k, v in run_flag_values(ctx.config, HEURISTIC_FLAGS).items() if v is not None}
    return heuristic_agent(ctx.data_dir, **given)


HEURISTIC: AgentSpec[NoOptions] = AgentSpec(
    name="heuristic",
    description="answers MapGPT's prompts by rule (landmarks, directions, exploration); no model, no cost",
    build=build_heuristic,
    options=NoOptions,
    observations="text",
    data=("connectivity", "objects or captions"),
    run_flags=PROMPT_FLAGS,
    legacy_llm=True,
)


def build_oracle(ctx: BuildContext[NoOptions]) -> Agent:
    """Walks the shortest path to the goal."""
    from mapgpt_cli.agent.baselines import OracleAgent

    return OracleAgent()


def build_stop(ctx: BuildContext[NoOptions]) -> Agent:
    """Stops where it starts."""
    from mapgpt_cli.agent.baselines import StopAgent

    return StopAgent()


@dataclass(frozen=True)
class RandomOptions:
    """The R2R random baseline's budgets (the official code's numbers are the defaults)."""

    moves: int = field(default=5, metadata={"help": "forward moves at most"})
    actions: int = field(default=30, metadata={"help": "simulator actions at most, turns included"})


def build_random(ctx: BuildContext[RandomOptions]) -> Agent:
    """Turns a random number of times, then goes forward, seeded by --seed."""
    from mapgpt_cli.agent.baselines import RandomAgent

    if ctx.options.moves < 0 or ctx.options.actions < 0:
        raise ConfigError("--agent-option moves and actions must be 0 or more")
    return RandomAgent(seed=ctx.config.agent.seed, moves=ctx.options.moves, actions=ctx.options.actions)


ORACLE: AgentSpec[NoOptions] = AgentSpec(
    name="oracle",
    description="calibration: walks the shortest path to the goal (SR = SPL = 100)",
    build=build_oracle,
    options=NoOptions,
    legacy_llm=True,
    grounds=True,
)
STOP: AgentSpec[NoOptions] = AgentSpec(
    name="stop",
    description="calibration: stops at the start (NE = the start-goal distance)",
    build=build_stop,
    options=NoOptions,
    legacy_llm=True,
    grounds=True,
)
RANDOM: AgentSpec[RandomOptions] = AgentSpec(
    name="random",
    description="calibration: the R2R paper's random walk, seeded by --seed",
    build=build_random,
    options=RandomOptions,
    run_flags=("seed",),
    legacy_llm=True,
    grounds=True,
)
