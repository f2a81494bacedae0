"""Typer options generated from the configuration's fields, so each run flag is declared once, in config.py.

A config field made with `_flag` carries its flag, help, panel and metavar; its type and default
are the field's own. `options_of` turns fields into Typer options and `takes_options` gives a
command those options in place of one of its parameters, which then receives their values as
one dict (or what `convert` makes of it). `mapgpt run`, `mapgpt sweep` and `mapgpt views
caption` build their run and client flags this way; nothing else rewrites a command's signature.
"""

from __future__ import annotations

import functools
import inspect
import types
import typing
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import Field, dataclass, fields
from typing import Any, TypeVar, cast

import typer

from mapgpt_cli.config import PANELS, Choice

F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True)
class ConfigOption:
    """One generated option: the field's name (the parameter's and its value's key), its type for Typer, the option."""

    name: str
    annotation: Any
    info: Any  # typer.models.OptionInfo


def flag_fields(part: type) -> tuple[Field[Any], ...]:
    """The fields of a config part that have a command-line option (a `_flag` without `cli=False`)."""
    return tuple(f for f in fields(part) if "flag" in f.metadata and f.metadata.get("cli", True))


def command_line_default(f: Field[Any]) -> Any:
    """A field's default as the command line spells it: a choice's value, None for an empty tuple."""
    if isinstance(f.default, Choice):
        return f.default.value
    if f.default == ():
        return None
    return f.default


def _value_type(part: type, f: Field[Any]) -> Any:
    """What Typer parses: a choice as its text, a tuple as one comma-separated text (or, `repeat`, a list)."""
    if f.metadata.get("repeat"):
        return list[str]
    hint = typing.get_type_hints(part)[f.name]
    members = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    kind = next(typing.get_origin(m) or m for m in members if m is not type(None))
    if kind is tuple or (isinstance(kind, type) and issubclass(kind, Choice)):
        return str
    return kind


def config_option(part: type, name: str, *, panel: bool = False, help: str | None = None) -> ConfigOption:
    """The Typer option of one field of `part` (without its help panel unless `panel`)."""
    f = next(f for f in flag_fields(part) if f.name == name)
    default = command_line_default(f)
    kind = _value_type(part, f)
    meta = f.metadata
    info = typer.Option(
        default,
        meta["flag"],
        help=meta["help"] if help is None else help,
        metavar=meta.get("metavar"),
        rich_help_panel=(meta["panel"] or None) if panel else None,
    )
    return ConfigOption(name, kind | None if default is None else kind, info)


def options_of(
    *parts: type, panels: bool = False, skip: Collection[str] = (), help: Mapping[str, str] | None = None
) -> tuple[ConfigOption, ...]:
    """The options of every flag field of `parts` but `skip`, in field order; `help` replaces some fields' help."""
    helps = help or {}
    return tuple(
        config_option(part, f.name, panel=panels, help=helps.get(f.name))
        for part in parts
        for f in flag_fields(part)
        if f.name not in skip
    )


def _panel_rank(parameter: inspect.Parameter) -> int:
    panel = getattr(parameter.default, "rich_help_panel", None)
    return PANELS.index(panel) if panel in PANELS else -1


def takes_options(
    options: Sequence[ConfigOption], into: str, convert: Callable[[dict[str, Any]], Any] | None = None
) -> Callable[[F], F]:
    """A decorator: `options` replace the command's parameter `into`, which receives their values by name.

    The options go where `into` stands; then every parameter is ordered by help panel (config.PANELS),
    which Rich shows in the order of their first option. `convert` turns the values into what `into` takes.
    """

    def decorate(command: F) -> F:
        signature = inspect.signature(command, eval_str=True)
        at = list(signature.parameters).index(into)
        # Keyword-only: Typer passes every value by name, and generated and own ones may then mix freely.
        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in signature.parameters.values() if p.name != into]
        added = [
            inspect.Parameter(o.name, inspect.Parameter.KEYWORD_ONLY, default=o.info, annotation=o.annotation)
            for o in options
        ]
        parameters = sorted([*own[:at], *added, *own[at:]], key=_panel_rank)
        names = [o.name for o in options]

        @functools.wraps(command)
        def with_options(*args: Any, **kwargs: Any) -> Any:
            values = {name: kwargs.pop(name) for name in names}
            return command(*args, **{into: convert(values) if convert is not None else values}, **kwargs)

        with_options.__signature__ = signature.replace(parameters=parameters)  # type: ignore[attr-defined]
        with_options.__annotations__ = {p.name: p.annotation for p in parameters}
        return cast(F, with_options)

    return decorate
