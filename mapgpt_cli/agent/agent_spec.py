"""An agent declared once: `AgentSpec`, what the registry, `mapgpt run`, the dry run and `prompts show` ask of it.

A package makes an agent available by naming its spec in the `mapgpt.agents` entry-point group
(mapgpt_cli/plugins.py reads them). The spec's questions (`needs_model`, `observations`,
`run_flags`) replace every comparison of agent names outside the agent's own code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Generic, Literal, Protocol, TypeVar

from mapgpt_cli.agent.base import Agent, EpisodePolicy
from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.sim.scan import Scan

if TYPE_CHECKING:  # the model and prompt stacks load only for the agents that use them
    from mapgpt_cli.agent.model import ChatBackend, Model
    from mapgpt_cli.agent.observations import ImageRef
    from mapgpt_cli.llm.models import ModelSpec
    from mapgpt_cli.llm.types import ChatRequest

OptionsT = TypeVar("OptionsT")

# What an agent looks at: nothing but the graph, text descriptions of the views, the views as
# images, or whichever of the two its model reads by default (--observations overrides it).
Observes = Literal["graph", "text", "images", "model"]

# The mapgpt run flags that shape a prompt: an agent that prompts lists them in its run_flags.
PROMPT_FLAGS = (
    "observations",
    "output",
    "map_mode",
    "planning",
    "stop_after",
    "max_tokens",
    "images_dir",
    "captions_file",
    "image_limit",
    "image_overflow",
    "objects",
    "prompts_file",
    "reasoning_effort",
)


@dataclass(frozen=True)
class NoOptions:
    """The options class of an agent that takes none."""


@dataclass(frozen=True)
class BuildContext(Generic[OptionsT]):
    """What a builder gets: the run, the agent's options, the data folder and (if it needs one) the model."""

    config: RunConfig
    options: OptionsT
    data_dir: Path
    model: Model | None  # connected before the first episode; None for an agent that needs no model


class OfferedOption(Protocol):
    """One option a prompt offers, as the dry run's walks choose among them (MapGPT's ActionOption is one)."""

    @property
    def label(self) -> str: ...
    @property
    def viewpoint(self) -> str | None: ...
    @property
    def is_stop(self) -> bool: ...


class OfflinePrompt(Protocol):
    """The prompt a policy last sent, as the dry run reads it: the options it offered (MapGPT's Prompt is one)."""

    @property
    def options(self) -> Sequence[OfferedOption]: ...


class OfflinePolicy(EpisodePolicy, Protocol):
    """A policy the dry run can steer: the prompt it last sent (a MapGPT Prompt with its options, or
    a text prompt answered by its build's `dry_reply`) and the viewpoints it walked."""

    @property
    def last_prompt(self) -> OfflinePrompt | str | None: ...
    @property
    def walked(self) -> list[str]: ...


class OfflineAgent(Protocol):
    """An agent whose episodes start OfflinePolicy instances."""

    name: str

    def start_episode(self, episode: Episode, scan: Scan) -> OfflinePolicy: ...


@dataclass(frozen=True)
class OfflineContext(Generic[OptionsT]):
    """What the offline hook gets: the run, the options, the model's table entry and a local backend."""

    config: RunConfig
    options: OptionsT
    data_dir: Path
    model: ModelSpec
    backend: ChatBackend  # answers at once, sends nothing
    image_loader: Callable[[int, Path], ImageRef]  # names images without reading them, unless --images is given
    read_images: bool


# Where a walk goes next: given the viewpoints a step may walk to, the one the walk takes.
Choose = Callable[[Sequence[str]], str]


class DryReply(Protocol):
    """The dry run's answer to an agent whose prompts are not MapGPT's lettered options.

    Called with the policy, the request and the walk's chooser; returns the reply text, which must
    walk where the chooser says (or stop when nothing is offered).
    """

    def __call__(self, policy: OfflinePolicy, request: ChatRequest, choose: Choose) -> str: ...


@dataclass(frozen=True)
class OfflineBuild:
    """The agent built on the local backend, and what the estimate reads of its settings."""

    agent: OfflineAgent
    stop_after: int  # the first step that may stop
    image_root: Path  # where image paths start
    notes: tuple[str, ...] = ()
    dry_reply: DryReply | None = None  # None: MapGPT's answer format, read from the Prompt's options
    step_limit: int | None = None  # the agent's own cap on steps per episode (below --max-steps)


@dataclass(frozen=True)
class AgentSpec(Generic[OptionsT]):
    """One agent: name, what it needs, its options, how it is built, and optional hooks."""

    name: str
    description: str  # one line, for `mapgpt agents`
    build: Callable[[BuildContext[OptionsT]], Agent]
    options: type[OptionsT]
    needs_model: bool = False
    observations: Observes = "graph"
    data: tuple[str, ...] = ("connectivity",)  # the data it reads besides the episodes
    # The `mapgpt run` flags (AgentConfig fields) it reads: they enter its run's identity.
    run_flags: tuple[str, ...] = ()
    # What a text run's captions file must describe: each viewpoint's candidate views (MapGPT's
    # prompt) or its 8 directions (NavGPT's); runs/caption_check.py counts it before the run.
    captions_cover: Literal["candidates", "directions"] = "candidates"
    # Chosen with `--llm NAME` before `--agent` existed: its runs record `llm: NAME` (their identity is kept).
    legacy_llm: bool = False
    # Its policies have `ground(sim, step, objects)` (agent/grounding.py): it may run with --grounding (REVERIE).
    grounds: bool = False
    # Builds it on a local backend: `mapgpt run --dry-run` walks it, `mapgpt prompts show` takes its first prompt.
    offline: Callable[[OfflineContext[OptionsT]], OfflineBuild] | None = None
    # False: its steps depend on more than its model's replies (a clock, an unseeded draw), so `mapgpt fork` refuses it.
    replayable: bool = True

    def needs(self) -> str:
        """What it needs, for `mapgpt agents`: 'model, images or text, connectivity'."""
        seen = {"graph": "the graph only", "text": "text", "images": "images", "model": "images or text"}
        return ", ".join(("model" if self.needs_model else "no model", seen[self.observations], *self.data))

    def make_options(self, values: dict[str, object]) -> OptionsT:
        """The options instance of checked values (AgentConfig.options)."""
        return self.options(**values)
