"""The `mapgpt` command: a Typer app whose sub-commands live one per module in this folder."""

from __future__ import annotations

import importlib
import os
import signal
import sys
import warnings
from typing import Any

import typer

from mapgpt_cli import __version__
from mapgpt_cli.cli.help_format import TidyHelpGroup
from mapgpt_cli.errors import MapgptError

app = typer.Typer(
    name="mapgpt",
    help="Evaluate zero-shot LLM agents (MapGPT and baselines) for vision-and-language navigation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=TidyHelpGroup,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"mapgpt {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show the full traceback of an error (also MAPGPT_DEBUG=1); works after any command."
    ),
) -> None:
    """Evaluate zero-shot LLM agents (MapGPT and baselines) for vision-and-language navigation."""
    # --debug is read by main() before parsing (it may follow a sub-command); it is declared
    # here so that --help documents it.


# Each module defines register(app); adding a command is adding a name here.
COMMAND_MODULES = (
    "run",
    "sweep",
    "score",
    "export",
    "compare",
    "analyze",
    "fork",
    "report",
    "replay",
    "views",
    "data",
    "graph",
    "cache",
    "prompts",
    "agents",
)


def _register_all() -> None:
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"mapgpt_cli.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"mapgpt_cli.cli.{name}":
                continue
            raise
        module.register(app)


_register_all()


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    # A warning is for the user (a torn line dropped, a duplicate id): one line, no source location.
    typer.secho(f"warning: {message}", err=True, fg="yellow")


def _click_exception() -> type[Any]:
    """The base class of the usage errors Typer raises, whichever Click it runs on.

    Typer 0.26 and later vendor Click (typer._click) and no longer depend on the click package;
    older releases use click itself. Either way typer.BadParameter is defined in that Click's
    exceptions module, next to its ClickException.
    """
    exceptions = sys.modules[typer.BadParameter.__module__]
    base: type[Any] = exceptions.ClickException
    return base


_ClickException = _click_exception()


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM (a job scheduler, `kill`) saves and exits like Ctrl-C


def main() -> None:
    """Console entry point: one-line errors and a non-zero exit instead of tracebacks."""
    debug = "--debug" in sys.argv or os.environ.get("MAPGPT_DEBUG") == "1"
    if "--debug" in sys.argv:
        sys.argv.remove("--debug")
    if not debug:
        warnings.showwarning = _show_warning
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)

    def fail(message: str, code: int = 1, colour: str = "red") -> None:
        if debug and colour == "red":
            raise
        typer.secho(message, err=True, fg=colour)
        sys.exit(code)

    try:
        # Not standalone: usage errors reach us and print as one line like every other error.
        result = app(standalone_mode=False)
    except _ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":
            sys.exit(0)  # a bare `mapgpt` or `mapgpt views` asked for the help, which is printed already
        command = f" (see `{exc.ctx.command_path} --help`)" if getattr(exc, "ctx", None) is not None else ""
        fail(f"error: {exc.format_message()}{command}", exc.exit_code)
    except typer.Abort:
        fail("aborted", 1, "yellow")
    except MapgptError as exc:
        fail(f"error: {exc}", exc.exit_code)
    except KeyboardInterrupt:
        fail("interrupted: finished episodes are saved; run the same command to resume", 130, "yellow")
    except OSError as exc:
        # A file-system failure no layer named (a full disk, a permission): its words and its file.
        where = f": {exc.filename}" if exc.filename else ""
        fail(f"error: {exc.strerror or exc}{where} (run with --debug for the traceback)")
    except Exception as exc:
        fail(f"error: unexpected {type(exc).__name__}: {exc} (run with --debug for the traceback)")
    sys.exit(result if isinstance(result, int) else 0)
