"""Running `mapgpt` from a test: in-process through the console entry point, or as a real process.

`run_mapgpt` calls `mapgpt_cli.cli.app.main` (the app's own error handler included) inside Typer's
CliRunner isolation, so a test sees the exit code, stdout and stderr a user would, without paying
an interpreter start-up and the package's imports (about a second) for every command. The process
state a run could leave behind is put back afterwards: the environment (replaced whole, like a
subprocess's env=), the current directory, sys.argv, the SIGTERM handler and warnings.showwarning.

`run_mapgpt_process` is for what needs a real process: start-up, the installed console script.
Both return a `CliResult`, so `assert_one_line_error` checks either.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import traceback
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from typer import testing as typer_testing

# `python -m mapgpt_cli` is the console script of this interpreter, wherever pip put it.
MAPGPT_MODULE = (sys.executable, "-m", "mapgpt_cli")
# The console script pip installed beside this interpreter.
MAPGPT_SCRIPT = Path(sys.executable).with_name("mapgpt")


@dataclass(frozen=True)
class CliResult:
    """What one `mapgpt` command did: its exit code and its two output streams (text)."""

    returncode: int
    stdout: str
    stderr: str


def clean_env(drop_data: bool = False, **extra: str) -> dict[str, str]:
    """The caller's environment without OpenAI or mapgpt settings (MAPGPT_DATA kept unless drop_data), plus extra."""
    keep = {"MAPGPT_DATA"} if not drop_data else set()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OPENAI_", "MAPGPT_")) or k in keep}
    env.update(extra)
    return env


@contextmanager
def _environment(env: Mapping[str, str] | None) -> Iterator[None]:
    # A subprocess's env= replaces the environment whole; so does this, and puts it back after.
    saved = dict(os.environ)
    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


@contextmanager
def _process_state(args: Sequence[str], cwd: Path | None) -> Iterator[None]:
    # main() installs a SIGTERM handler and a warnings printer; a run may chdir nowhere, but the
    # test's cwd= must not outlive it.
    saved_argv, saved_cwd = sys.argv, os.getcwd()
    saved_sigterm = signal.getsignal(signal.SIGTERM)
    saved_showwarning = warnings.showwarning
    # Click names the program after __main__'s package when there is one: under `python -m pytest`
    # usage lines would read "python -m pytest.mapgpt"; the console script has none.
    main_module = sys.modules["__main__"]
    saved_package = getattr(main_module, "__package__", None)
    main_module.__package__ = None
    sys.argv = ["mapgpt", *args]
    if cwd is not None:
        os.chdir(cwd)
    try:
        with warnings.catch_warnings():
            yield
    finally:
        sys.argv = saved_argv
        main_module.__package__ = saved_package
        os.chdir(saved_cwd)
        signal.signal(signal.SIGTERM, saved_sigterm)
        warnings.showwarning = saved_showwarning


def run_mapgpt(
    *args: str | Path,
    env: Mapping[str, str] | None = None,
    cwd: Path | None = None,
    input: str | None = None,
) -> CliResult:
    """Run `mapgpt ARGS` in this process, through the console entry point; env replaces os.environ whole."""
    from mapgpt_cli.cli.app import main

    argv = [str(a) for a in args]
    runner = typer_testing.CliRunner()
    code = 0
    with _environment(env), _process_state(argv, cwd), runner.isolation(input=input) as (out, err, _):
        # CliRunner pins click's help width to 80; a piped process has none (click then uses 78).
        typer_testing.formatting.FORCED_WIDTH = None
        try:
            main()
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        except Exception:
            # What the interpreter does with an exception main() lets through (--debug): the
            # traceback on stderr and exit status 1.
            traceback.print_exc(file=sys.stderr)
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
        stdout, stderr = out.getvalue(), err.getvalue()
    return CliResult(code, stdout.decode("utf-8", "replace"), stderr.decode("utf-8", "replace"))


def run_mapgpt_process(
    *args: str | Path,
    env: Mapping[str, str] | None = None,
    cwd: Path | None = None,
    timeout_s: float = 120,
    installed: bool = False,
) -> CliResult:
    """Run `python -m mapgpt_cli ARGS` (or, installed=True, the `mapgpt` console script) as a child process."""
    command = [str(MAPGPT_SCRIPT)] if installed else list(MAPGPT_MODULE)
    done = subprocess.run(
        [*command, *(str(a) for a in args)],
        capture_output=True,
        text=True,
        env=dict(env) if env is not None else None,
        cwd=cwd,
        timeout=timeout_s,
    )
    return CliResult(done.returncode, done.stdout, done.stderr)


def assert_one_line_error(
    result: CliResult | subprocess.CompletedProcess[str],
    *fragments: str,
    code: int | None = None,
    prefix: str = "error: ",
) -> str:
    """Assert a failed command printed one non-blank stderr line (prefix, every fragment), no traceback; return it."""
    if code is None:
        assert result.returncode != 0, (result.returncode, result.stdout, result.stderr)
    else:
        assert result.returncode == code, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr + result.stdout, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(prefix), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]
