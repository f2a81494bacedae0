"""Flags that several commands share, so they are spelled and documented once."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import typer

from mapgpt_cli.cli.config_options import config_option, options_of, takes_options
from mapgpt_cli.config import ClientConfig, RunConfig

# Declared on their RunConfig fields (config.py); other commands take them without `mapgpt run`'s panels.
DataDirOption: Any = config_option(RunConfig, "data_dir").info
DatasetOption: Any = config_option(RunConfig, "dataset").info
SplitOption: Any = config_option(RunConfig, "split").info
FormatOption: Any = typer.Option("table", "--format", help="table, json, csv or markdown.")


def quiet_option(panel: str | None = None) -> Any:
    """`--quiet` (in `panel` of the command's help, if given)."""
    return typer.Option(False, "--quiet", help="No progress bar.", rich_help_panel=panel)


QuietOption: Any = quiet_option()

# The Chat Completions client's flags, one per ClientConfig field (`mapgpt run`, `mapgpt views caption`).
CLIENT_OPTIONS = options_of(ClientConfig)
CLIENT_FLAGS = tuple(o.name for o in CLIENT_OPTIONS)

F = TypeVar("F", bound=Callable[..., Any])


def _client_config(values: dict[str, Any]) -> ClientConfig:
    return ClientConfig(**{name: value for name, value in values.items() if value is not None})


def client_options(command: F) -> F:
    """Give a Typer command the client's flags where its `client` parameter stands; it receives one ClientConfig."""
    return takes_options(CLIENT_OPTIONS, "client", convert=_client_config)(command)
