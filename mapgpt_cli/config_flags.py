"""The machinery of the configuration's flag-bound fields: `_flag`, value checks, help panels, identity.

A leaf module like errors.py (config.py and agent_config.py build their parts on it). Each field
made with `_flag` carries its flag, help and help panel; cli/config_options.py generates its Typer
option from them, and `_normalise` / `_identity` convert, check and record its value.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cache
from pathlib import Path
from typing import Any

from mapgpt_cli.choices import Choice
from mapgpt_cli.errors import ConfigError


@dataclass(frozen=True)
class Check:
    """A condition on a number flag, with the one-line message when it fails."""

    holds: Callable[[Any], bool]
    message: str  # formatted with flag= and value=


POSITIVE = Check(lambda v: v > 0, "{flag} must be a positive number, got {value}")
AT_LEAST_ONE = Check(lambda v: v >= 1, "{flag} must be at least 1, got {value}")
ZERO_OR_MORE = Check(lambda v: v >= 0, "{flag} must be 0 or more, got {value}")


# `mapgpt run --help` (and `mapgpt sweep --help`) show the run flags in these panels, in this order.
DATA_PANEL = "Data and episodes"
AGENT_PANEL = "Agent and prompts"
MODEL_PANEL = "Model and server"
LIMITS_PANEL = "Limits and cost"
OUTPUT_PANEL = "Output and cache"
PANELS = (DATA_PANEL, AGENT_PANEL, MODEL_PANEL, LIMITS_PANEL, OUTPUT_PANEL)


def _flag(
    default: Any,
    flag: str,
    *,
    help: str = "",
    panel: str = "",
    metavar: str | None = None,
    repeat: bool = False,
    cli: bool = True,
    key: str = "",
    check: Check | None = None,
    new: bool = False,
) -> Any:
    """A config field bound to its command-line flag (see the module docstring)."""
    metadata = {"flag": flag, "key": key, "check": check, "new": new}
    option = {"help": help, "panel": panel, "metavar": metavar, "repeat": repeat, "cli": cli}
    return field(default=default, metadata={**metadata, **option})


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _kinds(cls: type, name: str) -> tuple[type, ...]:
    """The non-None types a field's annotation allows (`Path | None` -> (Path,), `tuple[str, ...]` -> (tuple,))."""
    hint = _hints(cls)[name]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        members = typing.get_args(hint)
    else:
        members = (hint,)
    return tuple(typing.get_origin(m) or m for m in members if m is not type(None))


def _normalise(part: Any) -> None:
    """Turn raw values (strings from a manifest, a script or a test) into the field's type, then check them."""
    cls = type(part)
    for f in fields(part):
        value = getattr(part, f.name)
        if value is None:
            continue
        kinds = _kinds(cls, f.name)
        choice = next((k for k in kinds if isinstance(k, type) and issubclass(k, Choice)), None)
        if choice is not None and not isinstance(value, choice):
            value = choice.parse(value)
        elif Path in kinds and isinstance(value, str):
            value = Path(value)
        elif tuple in kinds and isinstance(value, str):  # --episodes a,b,c
            value = tuple(item.strip() for item in value.split(",") if item.strip())
            if not value:
                # An empty $IDS in a script would otherwise select the whole split: refuse it.
                raise ConfigError(
                    f"{f.metadata['flag']} {getattr(part, f.name)!r} names no instruction id; give comma-separated "
                    f"ids (e.g. 4332_0,4332_1), or leave {f.metadata['flag']} out to run the whole split"
                )
        object.__setattr__(part, f.name, value)
        check: Check | None = f.metadata.get("check")
        if check is not None and not _holds(check, value):
            raise ConfigError(check.message.format(flag=f.metadata["flag"], value=value))


def _holds(check: Check, value: Any) -> bool:
    # A value read from a manifest may not even be a number; that fails the check, never the comparison.
    try:
        return bool(check.holds(value))
    except TypeError:
        return False


def _json_value(value: Any) -> Any:
    if isinstance(value, Choice):
        return value.value
    if isinstance(value, Path):
        return str(value)
    return value


def _identity(part: Any) -> dict[str, Any]:
    """The identity-keyed fields of one part, as JSON values; `new` fields only when not at their default."""
    out: dict[str, Any] = {}
    for f in fields(part):
        key, value = f.metadata.get("key"), getattr(part, f.name)
        if not key or (f.metadata.get("new") and value == f.default):
            continue
        out[key] = _json_value(value)
    return out


def _from_identity(part: Any, stored: Mapping[str, Any]) -> Any:
    """`part` with every identity field `stored` records (the rest kept); values are checked as flags are."""
    by_key = {f.metadata["key"]: f.name for f in fields(part) if f.metadata.get("key")}
    return replace(part, **{by_key[k]: v for k, v in stored.items() if k in by_key})


def require(ok: bool, message: str) -> None:
    """A check across fields (a flag that needs another's value): the one-line error unless `ok`."""
    if not ok:
        raise ConfigError(message)
