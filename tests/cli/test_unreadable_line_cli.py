"""A garbled line in the middle of episodes.jsonl: score and replay warn and go on; a resumed run re-runs it.

The line is reported as unreadable (its number and, read off its text, its episode), never blamed
on another writer; the resuming `mapgpt run` keeps it in episodes.unreadable.jsonl.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.config import AgentConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from tests.reliability._support import cli_env, raw_lines, run_cli

LIMIT = 5
RUN_FLAGS = ["--llm", "heuristic", "--split", "demo", "--limit", str(LIMIT)]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("unreadable") / "run"
    execute_run(RunConfig(agent=AgentConfig(llm="heuristic"), split="demo", limit=LIMIT, out=out))
    assert len(raw_lines(out)) == LIMIT
    return out


def _garbled_copy(run_dir: Path, where: Path) -> tuple[Path, str, bytes]:
    """A copy of the run whose third line was cut off and overwritten with NULs, as a full disk leaves it."""
    copy = where / "run"
    shutil.copytree(run_dir, copy)
    lines = raw_lines(copy)
    instr_id = json.loads(lines[2])["instr_id"]
    lines[2] = lines[2][:80] + b"\x00" * 16 + b"\n"
    (copy / "episodes.jsonl").write_bytes(b"".join(lines))
    return copy, instr_id, lines[2].rstrip(b"\n")


def test_score_and_replay_warn_in_one_line_and_use_the_readable_episodes(finished_run, tmp_path):
    run_dir, bad_id, _ = _garbled_copy(finished_run, tmp_path)
    scored = CliRunner().invoke(app, ["score", str(run_dir), "--format", "json"])
    assert scored.exit_code == 0, scored.output
    assert len(json.loads(scored.stdout)["episodes"]) == LIMIT - 1
    assert scored.stderr.splitlines() == [
        f"warning: {run_dir / 'episodes.jsonl'} line 3 (episode {bad_id}) cannot be read and is left out; "
        f"`mapgpt run` resuming {run_dir} moves it to episodes.unreadable.jsonl and runs the episode again"
    ]
    other = json.loads(raw_lines(run_dir)[0])["instr_id"]
    replayed = CliRunner().invoke(app, ["replay", other, "--run", str(run_dir)])
    assert replayed.exit_code == 0, replayed.output
    assert [line for line in replayed.stderr.splitlines() if line.startswith("warning:")] == [
        line for line in scored.stderr.splitlines()
    ]
    # The episode of the unreadable line itself: what happened to it, not "not in the run".
    missing = CliRunner().invoke(app, ["replay", bad_id, "--run", str(run_dir)])
    assert missing.exit_code != 0  # the console entry point prints this DataError as one `error:` line
    assert str(missing.exception).startswith(f"episode {bad_id}: line 3 of {run_dir / 'episodes.jsonl'} cannot be read")
    assert "not written by mapgpt" not in scored.output + replayed.output


def test_score_still_refuses_a_run_missing_more_than_its_unreadable_lines(finished_run, tmp_path):
    run_dir, _, _ = _garbled_copy(finished_run, tmp_path)
    lines = raw_lines(run_dir)
    (run_dir / "episodes.jsonl").write_bytes(b"".join(lines[:-1]))  # one more episode simply absent
    scored = CliRunner().invoke(app, ["score", str(run_dir)])
    assert scored.exit_code != 0
    assert "2 of the 5 selected episodes" in str(scored.exception) and "have no trajectory" in str(scored.exception)


def test_the_resuming_run_keeps_the_line_aside_and_runs_its_episode_again(finished_run, tmp_path):
    run_dir, bad_id, garbled = _garbled_copy(finished_run, tmp_path)
    kept = [raw for k, raw in enumerate(raw_lines(run_dir)) if k != 2]
    resumed = run_cli(["run", *RUN_FLAGS, "--out", str(run_dir), "--quiet"], cli_env(), tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    side = run_dir / "episodes.unreadable.jsonl"
    assert resumed.stderr.splitlines()[0] == (
        f"warning: {run_dir / 'episodes.jsonl'} line 3 (episode {bad_id}) could not be read; moved to {side}, "
        "and its episode counts as unfinished and runs again"
    )
    assert f"resumed: {LIMIT - 1} episodes were already finished" in resumed.stderr
    assert side.read_bytes() == garbled + b"\n"
    after = raw_lines(run_dir)
    assert after[: LIMIT - 1] == kept and json.loads(after[-1])["instr_id"] == bad_id
    assert json.loads((run_dir / "summary.json").read_text())["run"]["episodes_finished"] == LIMIT
