"""How `--help` shows parameters: flags as flags, value placeholders in upper case.

Recent Typer releases label every option with its Python type in angle brackets, booleans
included (`--quiet <bool>`), which reads as if a flag took a value. The group class below
rewrites the metavars of every command it hands out, once, for any Typer release.
"""

from __future__ import annotations

from typing import Any, get_args, get_origin

import typer.core

# Python annotation (or click type name) -> the placeholder shown after an option.
_PLACEHOLDERS = {"str": "TEXT", "text": "TEXT", "int": "INTEGER", "integer": "INTEGER", "float": "FLOAT"}
_PLACEHOLDERS |= {"Path": "PATH", "path": "PATH", "bool": "BOOLEAN", "boolean": "BOOLEAN"}


def _type_name(param: Any) -> str:
    descriptor = getattr(param, "type_descriptor", None)  # Typer with its own click copy
    if descriptor is not None:
        annotation = descriptor.annotation
        if get_origin(annotation) is list and get_args(annotation):
            annotation = get_args(annotation)[0]
        return str(getattr(annotation, "__name__", annotation))
    return str(getattr(getattr(param, "type", None), "name", ""))  # Typer on click


def placeholder(param: Any) -> str:
    """The upper-case placeholder of a value: TEXT, INTEGER, FLOAT, PATH or the type's name."""
    name = _type_name(param)
    return _PLACEHOLDERS.get(name, name.upper() or "VALUE")


def _no_type_column(ctx: Any) -> None:
    return None


def tidy_param(param: Any) -> None:
    """A flag without a value placeholder, an option or argument with an upper-case one (idempotent)."""
    if getattr(param, "param_type_name", "") == "argument":
        if param.metavar is None:
            param.metavar = param.name.upper()
        if hasattr(param, "display_type_rich"):
            # The name already says what to give; a "<str>" column beside it adds nothing.
            param.display_type_rich = _no_type_column
    elif getattr(param, "is_flag", False) and not getattr(param, "count", False):
        param.metavar = ""
    elif param.metavar is None:
        param.metavar = placeholder(param)


def tidy_params(command: Any) -> None:
    """Tidy a command's parameters, the --help option it adds on the fly, and its sub-commands'."""
    if getattr(command, "_mapgpt_tidied", False):
        return
    command._mapgpt_tidied = True
    collect = command.get_params

    def get_params(ctx: Any) -> Any:
        params = collect(ctx)
        for param in params:
            tidy_param(param)
        return params

    command.get_params = get_params
    for sub in getattr(command, "commands", {}).values():
        tidy_params(sub)


class TidyHelpGroup(typer.core.TyperGroup):
    """The `mapgpt` group: its own options and every sub-command get tidy help."""

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        command = super().get_command(ctx, cmd_name)
        if command is not None:
            tidy_params(command)
        return command

    def get_params(self, ctx: Any) -> Any:
        params = super().get_params(ctx)
        for param in params:
            tidy_param(param)
        return params
