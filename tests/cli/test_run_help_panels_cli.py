"""`mapgpt run --help` groups its options in named panels; every option is in one, and other commands are untouched."""

from __future__ import annotations

import re
from pathlib import Path

from typer.main import get_command

from mapgpt_cli.cli.app import app
from mapgpt_cli.cli.run import RUN_PANELS
from tests.reliability._support import cli_env, run_cli

PANELS = ["Data and episodes", "Agent and prompts", "Model and server", "Limits and cost", "Output and cache"]


def test_every_run_option_sits_in_one_named_panel() -> None:
    assert list(RUN_PANELS) == PANELS
    run = get_command(app).commands["run"]  # type: ignore[attr-defined]
    options = [p for p in run.params if p.name != "help"]
    missing = [p.name for p in options if not getattr(p, "rich_help_panel", None)]
    assert missing == [], f"give these `mapgpt run` options a panel in cli/run.py RUN_PANELS: {missing}"
    listed = [name for names in RUN_PANELS.values() for name in names]
    assert sorted(listed) == sorted(p.name for p in options)  # each once, and none that does not exist


def test_the_help_shows_the_panels_in_order_with_their_flags(tmp_path: Path) -> None:
    result = run_cli(["run", "--help"], cli_env(COLUMNS="120"), tmp_path)
    assert result.returncode == 0, result.stderr
    titles = re.findall(r"╭─ (.+?) ─", result.stdout)
    assert titles == ["Options", *PANELS]
    sections = dict(zip(titles, re.split(r"╭─ .+? ─+╮", result.stdout)[1:], strict=True))
    for panel, flag in (
        ("Data and episodes", "--episodes-file"),
        ("Agent and prompts", "--captions"),
        ("Model and server", "--base-url"),
        ("Limits and cost", "--cost-limit"),
        ("Output and cache", "--retry-failed"),
    ):
        assert flag in sections[panel], (panel, flag)


def test_shared_options_keep_no_panel_in_other_commands(tmp_path: Path) -> None:
    result = run_cli(["views", "caption", "--help"], cli_env(COLUMNS="120"), tmp_path)
    assert result.returncode == 0, result.stderr
    assert re.findall(r"╭─ (.+?) ─", result.stdout) == ["Options"]
