"""`--help` of every command: flags shown as flags, upper-case placeholders; --version and --debug."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from mapgpt_cli import __version__
from mapgpt_cli.cli.app import app
from tests.support.cli import run_mapgpt, run_mapgpt_process

runner = CliRunner()


def _commands() -> list[list[str]]:
    """Every command and sub-command the app has (read from it, so a new one is covered at once)."""
    found: list[list[str]] = [[]]

    def walk(command: Any, prefix: list[str]) -> None:
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            found.append([*prefix, name])
            walk(sub, [*prefix, name])

    walk(typer.main.get_command(app), [])
    return found


COMMANDS = _commands()


def test_every_command_is_covered() -> None:
    names = {" ".join(c) for c in COMMANDS}
    assert {"run", "score", "compare", "report", "replay", "views render", "views caption", "data check"} <= names
    assert len(COMMANDS) >= 16


def _help(args: list[str]) -> str:
    result = runner.invoke(app, [*args, "--help"], env={"COLUMNS": "140"})
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("args", COMMANDS, ids=lambda a: " ".join(a) or "mapgpt")
def test_help_shows_flags_as_flags_and_placeholders_in_upper_case(args: list[str]) -> None:
    text = _help(args)
    assert "<bool>" not in text and "BOOLEAN" not in text
    assert not re.search(r"<(str|int|float|path|Path|list\[\w+\])>", text), text  # no "<str>", "<list[Path]>"
    assert not re.search(r"\{[a-z_]+\}", text)  # argument names in the usage line are upper case


def test_value_options_name_their_kind() -> None:
    text = _help(["run"])
    for option, placeholder in (
        ("--limit", "INTEGER"),
        ("--split", "TEXT"),
        ("--out", "PATH"),
        ("--cost-limit", "FLOAT"),
    ):
        assert re.search(rf"{re.escape(option)}\s+{placeholder}\b", text), option
    assert re.search(r"--quiet\s+No progress bar", text)
    usage = _help(["graph", "candidates"])
    assert "SCAN" in usage and "VIEWPOINT" in usage


def test_version_and_debug_are_global_options() -> None:
    text = _help([])
    assert "--version" in text and "--debug" in text
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"mapgpt {__version__}"


def test_entry_point_prints_the_version_and_debug_shows_tracebacks(tmp_path: Path) -> None:
    # The installed entry point: --version, and --debug read after a sub-command by main().
    proc = run_mapgpt_process("--version", installed=True, timeout_s=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"mapgpt {__version__}"
    plain = run_mapgpt("score", str(tmp_path / "absent.json"), "--debug")
    assert plain.returncode == 1 and "Traceback" in plain.stderr  # --debug re-raises even a one-line error
    quiet = run_mapgpt("score", str(tmp_path / "absent.json"))
    assert quiet.returncode == 1 and quiet.stderr.startswith("error: ") and "Traceback" not in quiet.stderr
