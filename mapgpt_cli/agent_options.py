"""An agent's own options: a frozen dataclass per agent, set with `--agent-option KEY=VALUE` or an `[agent]` table.

A leaf module (it imports nothing of the package but errors.py), so config.py checks the options
when it builds the run configuration. An options class is a plain frozen dataclass whose fields
are `bool`, `int`, `float` or `str` (or `X | None`), each with a default and a `help` in its
metadata:

    @dataclass(frozen=True)
    class MyOptions:
        depth: int = field(default=2, metadata={"help": "places looked ahead"})

A field whose metadata also names a `flag` (MapGPT's `map_mode`: `"flag": "--map"`) is set by that
`mapgpt run` flag, not by `--agent-option`: it is left out of the options listed, checked and recorded here.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from mapgpt_cli.errors import ConfigError, did_you_mean

_TRUE, _FALSE = ("true", "yes", "1", "on"), ("false", "no", "0", "off")


@dataclass(frozen=True)
class OptionField:
    """One option as `mapgpt agents show` lists it."""

    name: str
    type: str  # "int", "float | None", ...
    default: Any
    help: str


def _kinds(cls: type, name: str) -> tuple[tuple[type, ...], bool]:
    """The non-None types an option's annotation allows, and whether it may be None."""
    hint = typing.get_type_hints(cls)[name]
    members = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    return tuple(m for m in members if m is not type(None)), type(None) in members


def flag_bound(cls: type) -> dict[str, str]:
    """The fields of an options class a run flag sets, with that flag (`{"map_mode": "--map"}`)."""
    return {f.name: str(f.metadata["flag"]) for f in dataclasses.fields(cls) if "flag" in f.metadata}


def option_fields(cls: type) -> list[OptionField]:
    """The `--agent-option`s of an options class, in declaration order (the fields no run flag sets)."""
    out = []
    for f in dataclasses.fields(cls):
        if "flag" in f.metadata:
            continue
        kinds, optional = _kinds(cls, f.name)
        text = " | ".join(getattr(k, "__name__", str(k)) for k in kinds) + (" | None" if optional else "")
        default = f.default if f.default is not dataclasses.MISSING else None
        out.append(OptionField(f.name, text, default, str(f.metadata.get("help", ""))))
    return out


def _convert(value: Any, kinds: tuple[type, ...], optional: bool) -> Any:
    """`value` as one of `kinds` (text from a command line is read as the type); ValueError when it is not."""
    if value is None or (isinstance(value, str) and value.strip().lower() == "none"):
        if optional:
            return None
        raise ValueError
    if bool in kinds:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
            return value.strip().lower() in _TRUE
        raise ValueError
    if isinstance(value, bool):
        raise ValueError
    if int in kinds:
        if isinstance(value, int):
            return value
        if isinstance(value, str):
            return int(value.strip())
        raise ValueError
    if float in kinds:
        if isinstance(value, int | float):
            return float(value)
        if isinstance(value, str):
            return float(value.strip())
        raise ValueError
    if str in kinds and isinstance(value, str | int | float):
        return str(value)
    raise ValueError


def check_options(cls: type, agent: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """`given` as typed option values of `cls`; a one-line error naming the valid keys for an unknown key or bad value."""
    known = {f.name: f for f in option_fields(cls)}
    valid = ", ".join(f"{f.name} ({f.type})" for f in known.values()) or "none"
    out: dict[str, Any] = {}
    bound = flag_bound(cls)
    for key, value in given.items():
        option = known.get(key)
        if option is None and key in bound:
            raise ConfigError(
                f"--agent-option {key}: agent {agent} takes {key} from {bound[key]}; its options: {valid}"
            )
        if option is None:
            hint = did_you_mean(key, known)
            raise ConfigError(f"--agent-option {key}: agent {agent} has no option {key!r}{hint}; its options: {valid}")
        kinds, optional = _kinds(cls, key)
        try:
            out[key] = _convert(value, kinds, optional)
        except ValueError:
            raise ConfigError(
                f"--agent-option {key}={value}: {agent}'s {key} takes {option.type}, got {value!r}; its options: {valid}"
            ) from None
    return out


def parse_assignments(texts: Iterable[str]) -> dict[str, str]:
    """`["depth=3", "greedy=true"]` -> {"depth": "3", "greedy": "true"} (a later key wins)."""
    out: dict[str, str] = {}
    for text in texts:
        key, sep, value = str(text).partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--agent-option must look like KEY=VALUE (e.g. temperature=0.2), got {text!r}")
        out[key.strip()] = value.strip()
    return out


def non_default(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """The options of `values` that differ from the class's defaults (what enters a run's identity)."""
    defaults = {f.name: f.default for f in option_fields(cls)}
    return {k: v for k, v in sorted(values.items()) if k in defaults and v != defaults[k]}
