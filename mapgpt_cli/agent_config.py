"""The agent's part of the run configuration: which agent, its model, its prompt settings and options.

A leaf module like config.py, which re-exports `AgentConfig`; see config.py for how a flag is added.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mapgpt_cli.agent_options import check_options, non_default, option_fields, parse_assignments
from mapgpt_cli.choices import ImageOverflow, MapMode, Objects, Observations, Output, Planning, ReasoningEffort
from mapgpt_cli.config_flags import AGENT_PANEL, MODEL_PANEL, POSITIVE, ZERO_OR_MORE, _flag, _identity, _normalise
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.plugins import DEFAULT_AGENT, AgentTraits, agent_traits, legacy_agent


@dataclass(frozen=True)
class AgentConfig:
    """What defines the agent's behaviour; `None` for observations, output and image limit = the model's default.

    `agent` None means mapgpt, or the agent an old-style `--llm NAME` names (`--llm heuristic`, the
    default, is the heuristic agent); `llm` is the model, read only by agents that need one.
    """

    agent: str | None = _flag(
        None,
        "--agent",
        help="The agent: mapgpt (needs --llm), heuristic, oracle, random, stop, or an installed plug-in "
        "(`mapgpt agents`); default mapgpt, or the agent an old-style --llm NAME names.",
        panel=AGENT_PANEL,
        metavar="NAME",
        key="agent",
    )
    llm: str = _flag(
        "heuristic",
        "--llm",
        help="The model: an alias (gpt-4o, gpt-4v, gpt-4, gpt-4.1, gpt-5.1, o3, ...) or openai:<model>. "
        "heuristic (the default), oracle, random and stop still name those agents: use --agent.",
        panel=AGENT_PANEL,
        key="llm",
    )
    observations: Observations | None = _flag(
        None,
        "--observations",
        help="images (one-stage) or text (two-stage); default from --llm.",
        panel=AGENT_PANEL,
        key="observations",
    )
    output: Output | None = _flag(
        None, "--output", help="Reply format: text or json; default from --llm.", panel=AGENT_PANEL, key="output"
    )
    map_mode: MapMode = _flag(
        MapMode.TOPOLOGICAL,
        "--map",
        help="Map in the prompt: none, coordinate or topological.",
        panel=AGENT_PANEL,
        key="map",
    )
    planning: Planning = _flag(
        Planning.ADAPTIVE,
        "--planning",
        help="none, action (unexplored places join the actions) or adaptive.",
        panel=AGENT_PANEL,
        key="planning",
    )
    stop_after: int = _flag(
        3,
        "--stop-after",
        help="Offer the stop option only from this step on.",
        panel=AGENT_PANEL,
        key="stop_after",
        check=ZERO_OR_MORE,
    )
    max_tokens: int | None = _flag(
        1000,
        "--max-tokens",
        help="Completion token limit per call.",
        panel=MODEL_PANEL,
        key="max_tokens",
        check=POSITIVE,
    )
    images_dir: Path | None = _flag(
        None,
        "--images",
        help="Observation images DIR/<scan>/<viewpoint>/<view index>.jpg.",
        panel=AGENT_PANEL,
        key="images_dir",
    )
    captions_file: Path | None = _flag(
        None,
        "--captions",
        help="Scene captions JSON for text observations (format: docs/views.md).",
        panel=AGENT_PANEL,
        key="captions_file",
    )
    image_limit: int | None = _flag(
        None,
        "--image-limit",
        help="Most images per request (default from --llm).",
        panel=AGENT_PANEL,
        key="image_limit",
        check=POSITIVE,
    )
    image_overflow: ImageOverflow = _flag(
        ImageOverflow.DESCRIBE,
        "--image-overflow",
        help="Past --image-limit: describe the other places in text, or stop the episode (the official GPT-4o code).",
        panel=AGENT_PANEL,
        key="image_overflow",
        new=True,
    )
    # None until RunConfig resolves it with default_objects; in the identity only when not that default.
    objects: Objects | None = _flag(
        None,
        "--objects",
        help="Objects in the text: captions, annotations (REVERIE ground truth) or none; "
        "default annotations for REVERIE, --split demo and --llm heuristic, captions for R2R.",
        panel=AGENT_PANEL,
        key="objects",
        new=True,
    )
    # A prompt template (TOML); None = the built-in wording. The manifest also records its sha256.
    prompts_file: Path | None = _flag(
        None,
        "--prompts",
        help="Prompt template (TOML) for the wording; default mapgpt's own (see `mapgpt prompts`).",
        panel=AGENT_PANEL,
        key="prompts_file",
        new=True,
    )
    # REVERIE's remote grounding: name an object where the agent stops (one more request for a model agent).
    grounding: bool = _flag(
        False,
        "--grounding",
        help="REVERIE: when the agent stops, name the target object among those visible there (predObjId; RGS, RGSPL).",
        panel=AGENT_PANEL,
        key="grounding",
        new=True,
    )
    seed: int = _flag(  # in the identity of the random baseline only
        0, "--seed", help="Seed of the random agent.", panel=AGENT_PANEL, key="seed"
    )
    reasoning_effort: ReasoningEffort | None = _flag(
        None,
        "--reasoning-effort",
        help="minimal, low, medium or high: sent as reasoning_effort to a reasoning model (gpt-5.x, o-series).",
        panel=MODEL_PANEL,
        metavar="EFFORT",
        key="reasoning_effort",
        new=True,
    )
    # The agent's own options (its spec's options class), sorted (key, value) pairs; in the identity when not default.
    agent_options: tuple[tuple[str, Any], ...] = _flag(
        (),
        "--agent-option",
        help="One of the agent's own options (repeatable; `mapgpt agents show NAME` lists them).",
        panel=AGENT_PANEL,
        metavar="KEY=VALUE",
        repeat=True,
        key="agent_options",
    )

    def __post_init__(self) -> None:
        spec = self.spec  # an unknown agent fails here, in one line
        if spec.needs_model and legacy_agent(self.llm) is not None:
            raise ConfigError(
                f"--agent {spec.name} needs a model, and --llm {self.llm} is an agent, not a model; "
                "give --llm gpt-4o, openai:<model>, ..."
            )
        options = self.agent_options
        given = dict(options) if isinstance(options, Mapping) else _option_pairs(options)
        if self.grounding and not spec.grounds:
            raise ConfigError(
                f"--grounding: agent {spec.name} has no grounding step (its spec does not set grounds=True)"
            )
        checked = check_options(spec.options, spec.name, given)
        object.__setattr__(self, "agent_options", tuple(sorted(checked.items())))
        _normalise(self)

    @property
    def agent_name(self) -> str:
        """The agent that runs: `--agent`, else the one a legacy `--llm NAME` names, else mapgpt."""
        if self.agent is not None:
            return self.agent.strip()
        return legacy_agent(self.llm) or DEFAULT_AGENT

    @property
    def spec(self) -> AgentTraits:
        """The agent's spec from the registry (mapgpt_cli/plugins.py)."""
        return agent_traits(self.agent_name)

    @property
    def model(self) -> str | None:
        """The `--llm` model the agent talks to; None for an agent that needs no model."""
        return self.llm if self.spec.needs_model else None

    @property
    def options(self) -> dict[str, Any]:
        """The agent's options: its options class's defaults with what `--agent-option` set."""
        return {**{f.name: f.default for f in option_fields(self.spec.options)}, **dict(self.agent_options)}

    def run_label(self) -> str:
        """What names the run (folders, progress): the model for mapgpt, `agent-model` or the agent otherwise."""
        spec = self.spec
        if not spec.needs_model:
            return spec.name
        return self.llm if spec.name == DEFAULT_AGENT else f"{spec.name}-{self.llm}"

    def identity(self) -> dict[str, Any]:
        """What defines the agent's behaviour, for the run directory's configuration check.

        The old format holds: `llm` is the model, or the name of a built-in agent that needs none;
        `agent` is there only when that does not imply it, `agent_options` only when not at their defaults.
        """
        spec = self.spec
        out: dict[str, Any] = {}
        if spec.needs_model:
            out["llm"] = self.llm
        elif spec.legacy_llm:
            out["llm"] = spec.name
        implied = (DEFAULT_AGENT if spec.needs_model else legacy_agent(out.get("llm"))) if out else None
        if spec.name != implied:
            out["agent"] = spec.name
        keys = {f.metadata["key"] for f in fields(self) if f.name in spec.run_flags}
        out.update({k: v for k, v in _identity(self).items() if k in keys})
        if self.grounding:  # only when on, so runs made before the flag keep their identity
            out["grounding"] = True
        options = non_default(spec.options, dict(self.agent_options))
        if options:
            out["agent_options"] = options
        return out


def _option_pairs(options: Any) -> dict[str, Any]:
    """Agent options given as pairs, as KEY=VALUE texts (`--agent-option`) or as one such text."""
    if isinstance(options, str):
        options = [options]
    pairs: dict[str, Any] = {}
    texts = []
    for item in options or ():
        if isinstance(item, tuple | list) and len(item) == 2:
            pairs[str(item[0])] = item[1]
        else:
            texts.append(str(item))
    return {**pairs, **parse_assignments(texts)}
