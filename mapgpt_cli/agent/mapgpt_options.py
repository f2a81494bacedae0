"""MapGPT's options: one frozen dataclass holding every knob of the agent, its prompt and its requests.

It is the options class of MapGPT's AgentSpec (agent/builtins.py). A field whose metadata names a
`flag` is set by that `mapgpt run` flag (`--map`, `--planning`, ...: the field is named after the
run configuration's own field, so no table renames anything); the others (`temperature`,
`start_heading_zero`) are set with `--agent-option KEY=VALUE`. The prompt builder
(agent/prompts.py, agent/task_description.py) and the policy (agent/mapgpt.py) read it directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mapgpt_cli.config import Dataset, ImageOverflow, MapMode, Objects, Observations, Output, Planning, RunConfig
from mapgpt_cli.errors import ConfigError

if TYPE_CHECKING:  # a light module: the heuristic's and the baselines' specs import it
    from mapgpt_cli.llm.models import ModelSpec


def _opt(default: Any, help: str, flag: str | None = None) -> Any:
    """A field with its help, and the run flag that sets it (None: an `--agent-option`)."""
    metadata: dict[str, str] = {"help": help}
    if flag is not None:
        metadata["flag"] = flag
    return field(default=default, metadata=metadata)


@dataclass(frozen=True)
class MapGPTOptions:
    """How MapGPT prompts its model; the ablation switches are map_mode and planning."""

    dataset: str = _opt("r2r", "r2r, reverie or reverie-v2 (both REVERIE releases use the REVERIE prompt)", "--dataset")
    observations: str = _opt("images", "images (one-stage, needs images_dir) or text (two-stage)", "--observations")
    output: str = _opt("text", 'reply format: text ("Thought: ... Action: B") or json', "--output")
    map_mode: str = _opt("topological", "map in the prompt: none, coordinate or topological", "--map")
    planning: str = _opt("adaptive", "none, action (jumps to supplementary places) or adaptive", "--planning")
    stop_after: int = _opt(3, "the stop option is offered from this step on (0: from the first)", "--stop-after")
    max_tokens: int | None = _opt(1000, "completion token limit per call", "--max-tokens")
    reasoning_effort: str | None = _opt(None, "sent as reasoning_effort to a reasoning model", "--reasoning-effort")
    images_dir: Path | None = _opt(None, "observation images DIR/<scan>/<viewpoint>/<view index>.jpg", "--images")
    captions_file: Path | None = _opt(None, "scene captions JSON for text observations", "--captions")
    # The run configuration always sets it (config.default_objects); this default keeps direct callers as before.
    objects: str = _opt("annotations", "objects in the text: captions, annotations or none", "--objects")
    image_limit: int | None = _opt(None, "most images one prompt may carry; None = no limit", "--image-limit")
    image_overflow: str = _opt("describe", "past image_limit: describe the other places, or stop", "--image-overflow")
    prompts_file: Path | None = _opt(None, "prompt template (TOML); None = the built-in wording", "--prompts")
    temperature: float = _opt(0.0, "sampling temperature sent with every request")
    # The current official code measures step-0 directions from the episode's start heading, as
    # False (default) does; MapGPT's first release measured them from heading 0, which True reproduces.
    start_heading_zero: bool = _opt(False, "measure step 0's directions from heading 0, as MapGPT's first release did")

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("dataset", self.dataset, Dataset.values()),
            ("observations", self.observations, Observations.values()),
            ("output", self.output, Output.values()),
            ("map mode", self.map_mode, MapMode.values()),
            ("planning", self.planning, Planning.values()),
        ):
            if value not in allowed:
                raise ConfigError(f"unknown {name} {value!r}; choose one of {', '.join(allowed)}")
        if self.image_overflow not in ImageOverflow.values():
            raise ConfigError(f"--image-overflow must be describe or stop, got {self.image_overflow!r}")
        if self.objects not in Objects.values():
            raise ConfigError(f"--objects must be one of {', '.join(Objects.values())}, got {self.objects!r}")
        if self.stop_after < 0:
            raise ConfigError(f"stop_after must be 0 or more, not {self.stop_after}")
        if self.image_limit is not None and self.image_limit < 0:
            raise ConfigError(f"image limit must be 0 or more, not {self.image_limit}")
        if self.max_tokens is not None and self.max_tokens <= 0:
            raise ConfigError(f"max tokens must be positive, not {self.max_tokens}")

    @classmethod
    def flag_fields(cls) -> tuple[str, ...]:
        """The fields a `mapgpt run` flag sets (the others are `--agent-option`s)."""
        return tuple(f.name for f in fields(cls) if "flag" in f.metadata)

    def check_inputs(self) -> None:
        """The inputs these options need are given and exist (called when the agent is built)."""
        from mapgpt_cli.agent.observations import missing_captions_message

        if self.observations == "images" and self.images_dir is None:
            raise ConfigError(
                "image observations need --images DIR holding <scan>/<viewpoint>/<view_index>.jpg; "
                "or use --observations text"
            )
        if self.images_dir is not None and self.observations == "images" and not Path(self.images_dir).is_dir():
            raise ConfigError(f"images folder {self.images_dir} does not exist")
        if self.observations == "text" and self.objects == "captions" and self.captions_file is None:
            raise ConfigError(missing_captions_message(self.dataset))

    def for_model(self, spec: ModelSpec, **given: Any) -> MapGPTOptions:
        """These options with the model's defaults (observations, output, image limit), then `given` (None skipped)."""
        values: dict[str, Any] = {
            "observations": spec.observations,
            "output": spec.output,
            "image_limit": spec.image_limit,
        }
        values.update({k: v for k, v in given.items() if v is not None})
        if values.get("observations") == "images" and not spec.supports_images:
            raise ConfigError(f"model {spec.alias} cannot read images; use --observations text")
        return replace(self, **values)

    @property
    def prompt_dataset(self) -> str:
        """The prompt's dataset: r2r or reverie (both REVERIE releases use the REVERIE prompt)."""
        return "reverie" if self.dataset in ("reverie", "reverie-v2") else self.dataset

    @property
    def prompt_image_limit(self) -> int | None:
        """Most images one prompt carries: with --image-overflow stop every place's image is sent (the episode ends first)."""
        return None if self.image_overflow == "stop" else self.image_limit

    def images_overflow(self, places_on_map: int) -> bool:
        """Whether --image-overflow stop ends the episode now, counting images as the official GPT-4o code does.

        chen-judge/MapGPT vln/gpt_agent.py stops (action 0) when `len(node_imgs) > 20`, and
        GPT/one_stage_prompt_manager.py keeps one entry of `node_imgs` per place on the map in place
        order, place 0 (the start) holding an empty slot that still counts: so the count is the
        number of places on the map, whether or not each has an image.
        """
        return (
            self.image_overflow == "stop"
            and self.observations == "images"
            and self.image_limit is not None
            and places_on_map > self.image_limit
        )


def run_flag_values(run: RunConfig, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The values the run's flags give MapGPTOptions' flag fields (`names` of them; None = not given).

    Each field is named after its run configuration field (AgentConfig's, or RunConfig's dataset).
    """
    out: dict[str, Any] = {}
    for name in MapGPTOptions.flag_fields() if names is None else names:
        value = getattr(run.agent, name) if hasattr(run.agent, name) else getattr(run, name)
        out[name] = value.value if isinstance(value, Enum) else value
    return out


def run_options(run: RunConfig, options: MapGPTOptions, model: ModelSpec, **extra: Any) -> MapGPTOptions:
    """MapGPT's options for a run: the model's defaults, the run's flags, the `--agent-option`s, then `extra`."""
    return options.for_model(model, **{**run_flag_values(run), **extra})
