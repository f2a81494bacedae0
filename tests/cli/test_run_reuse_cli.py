"""Reusing a run directory with other flags: one line naming only what differs, the run's value first."""

from __future__ import annotations

from pathlib import Path

from tests.reliability._support import cli_env, run_cli


def _refusal(tmp_path: Path, *flags: str) -> str:
    result = run_cli(["run", "--limit", "1", "--out", "d", "--quiet", *flags], cli_env(), tmp_path)
    assert result.returncode == 1, result.stderr
    (line,) = result.stderr.strip().splitlines()
    prefix, suffix = (
        "error: d holds a run with a different configuration (differs in: ",
        "); use another --out or the original flags",
    )
    assert line.startswith(prefix) and line.endswith(suffix), line
    return line[len(prefix) : -len(suffix)]


def test_only_the_fields_that_differ_are_listed_with_both_values(tmp_path: Path) -> None:
    made = run_cli(["run", "--llm", "heuristic", "--limit", "1", "--out", "d", "--quiet"], cli_env(), tmp_path)
    assert made.returncode == 0, made.stderr
    assert _refusal(tmp_path, "--llm", "heuristic", "--max-steps", "9") == "max_steps 15 -> 9"
    assert (
        _refusal(tmp_path, "--llm", "heuristic", "--map", "none", "--objects", "none")
        == 'map "topological" -> "none", objects (default) -> "none"'
    )
    # A baseline records none of the prompt settings: those follow from --llm and are not listed.
    assert _refusal(tmp_path, "--llm", "random") == 'llm "heuristic" -> "random"'
    # The same flags resume the run.
    again = run_cli(["run", "--llm", "heuristic", "--limit", "1", "--out", "d", "--quiet"], cli_env(), tmp_path)
    assert again.returncode == 0 and "resumed: 1 episodes were already finished" in again.stderr
