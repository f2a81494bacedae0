"""`mapgpt agents`, `mapgpt agents show NAME`, and the notes `mapgpt run` prints about --agent / --llm."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from mapgpt_cli import __version__
from mapgpt_cli.cli.app import app

runner = CliRunner()


def _ok(*args: str) -> str:
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def test_agents_lists_the_built_ins_with_package_version_and_needs() -> None:
    out = _ok("agents")
    rows = {line.split()[0]: line for line in out.splitlines() if line.strip() and line.split()[0] in
            ("mapgpt", "heuristic", "navgpt", "oracle", "random", "stop")}  # fmt: skip
    assert set(rows) == {"mapgpt", "heuristic", "navgpt", "oracle", "random", "stop"}
    assert all("mapgpt-cli" in row and __version__ in row for row in rows.values())
    assert "model, images or text" in rows["mapgpt"] and "no model, text" in rows["heuristic"]
    assert "no model, the graph only" in rows["oracle"]


def test_agents_show_prints_each_option_with_type_default_and_help() -> None:
    out = _ok("agents", "show", "random")
    assert "reads the run flags: --seed" in out
    moves = next(line for line in out.splitlines() if line.split()[:1] == ["moves"])
    assert moves.split()[1:3] == ["int", "5"] and "forward moves at most" in moves
    mapgpt = _ok("agents", "show", "mapgpt")
    assert "temperature" in mapgpt and "float" in mapgpt and "--map" in mapgpt and "--images" in mapgpt
    assert "options: none" in _ok("agents", "show", "oracle")


def test_run_notes_an_agent_given_as_llm_and_a_model_an_agent_does_not_use(tmp_path: Path) -> None:
    out = _ok("run", "--llm", "stop", "--limit", "1", "--out", str(tmp_path / "a"), "--quiet")
    assert "note: --llm stop is an agent; use --agent stop (it needs no model)" in out
    out = _ok("run", "--agent", "stop", "--llm", "gpt-4o", "--limit", "1", "--out", str(tmp_path / "b"), "--quiet")
    assert "note: --agent stop needs no model; --llm gpt-4o is not used" in out
    assert "note:" not in _ok("run", "--agent", "stop", "--limit", "1", "--out", str(tmp_path / "c"), "--quiet")
