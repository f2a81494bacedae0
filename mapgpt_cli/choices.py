"""The fixed sets of values a flag takes (`--dataset r2r`, `--map topological`, ...), one str enum each.

A leaf module like errors.py: config.py builds the run configuration from these, and every layer
may import them (through config).
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from mapgpt_cli.errors import ConfigError, did_you_mean

C = TypeVar("C", bound="Choice")


class Choice(str, Enum):
    """A flag with a fixed set of values; `parse` turns what the user typed into a member or a ConfigError."""

    flag_name: ClassVar[str]
    unknown_message: ClassVar[str]

    def __init_subclass__(cls, flag: str = "", unknown: str = "", **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.flag_name = flag
        cls.unknown_message = unknown

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)

    @classmethod
    def values(cls) -> tuple[str, ...]:
        return tuple(str(member.value) for member in cls)

    @classmethod
    def parse(cls: type[C], value: str) -> C:
        """The member spelled `value`; a one-line ConfigError naming the flag and its choices otherwise."""
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            pass
        allowed = cls.values()
        hint = did_you_mean(str(value), allowed)
        if cls.unknown_message:
            raise ConfigError(cls.unknown_message.format(value=value, choices=", ".join(allowed)) + hint) from None
        choices = " or ".join(allowed) if len(allowed) == 2 else f"one of {', '.join(allowed)}"
        raise ConfigError(f"{cls.flag_name} must be {choices}, got {value!r}{hint}") from None


class Dataset(Choice, flag="--dataset", unknown="unknown dataset {value!r}; choose one of {choices}"):
    R2R = "r2r"
    REVERIE = "reverie"  # the original release
    REVERIE_V2 = "reverie-v2"


class Observations(Choice, flag="--observations"):
    IMAGES = "images"  # one-stage: the model reads the views
    TEXT = "text"  # two-stage: captions of the views


class Objects(Choice, flag="--objects"):
    CAPTIONS = "captions"  # only what the captions file names (the paper's two-stage setting)
    ANNOTATIONS = "annotations"  # REVERIE's per-view ground-truth labels, plus the captions' scene
    NONE = "none"  # no objects; the captions' scene alone

    def describe(self, captions_file: Path | str | None, *, split: str = "") -> str:
        """What a run shows of its object source, e.g. 'annotations (REVERIE ground truth)'."""
        if self is Objects.ANNOTATIONS:
            return (
                "annotations (the demo house's own labels)" if split == "demo" else "annotations (REVERIE ground truth)"
            )
        if self is Objects.CAPTIONS:
            return (
                f"captions ({captions_file})"
                if captions_file
                else "captions (none given: text descriptions name no objects)"
            )
        return "none (no objects named)"


class Output(Choice, flag="--output"):
    TEXT = "text"  # "Thought: ... Action: B"
    JSON = "json"


class MapMode(Choice, flag="--map"):
    NONE = "none"
    COORDINATE = "coordinate"
    TOPOLOGICAL = "topological"


class Planning(Choice, flag="--planning"):
    NONE = "none"
    ACTION = "action"  # unexplored places join the actions
    ADAPTIVE = "adaptive"  # text plans carried from step to step


class ImageOverflow(Choice, flag="--image-overflow"):
    DESCRIBE = "describe"  # candidates' images first, the places that do not fit described in text
    STOP = "stop"  # the official GPT-4o code: end the episode once the map holds more places than the limit


class ReasoningEffort(Choice, flag="--reasoning-effort"):
    """A reasoning model's effort, sent as `reasoning_effort` (gpt-5.x, o-series)."""

    MINIMAL = "minimal"
    LOW = "low"
    MEDIUM = "medium"
    HIGH = "high"


class CacheMode(Choice, flag="--cache"):
    READ_WRITE = "read-write"
    READ_ONLY = "read-only"  # a miss fails the run
    OFF = "off"


class SystemMessage(Choice, flag="--system-message"):
    SYSTEM = "system"  # sent as a system message, as the paper's agent sends it
    AS_USER = "as-user"  # folded into the first user message, for chat templates without a system role


class ReverieSpl(Choice, flag="--reverie-spl"):
    ANNOTATED = "annotated"  # against the annotated path's length (DUET)
    SHORTEST = "shortest"  # against the shortest distance to a goal (the official REVERIE script)
