"""`mapgpt fork` on the command line: the worked example of docs/analysis.md from the shipped cache, and its one-line errors.

The example forks examples/scripted-gpt/run-r2r at step 2 onto the second scripted policy, whose
replies the shipped response cache holds: nothing listens on the base URL, so a request the cache
lacks would fail the command.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.support.cli import assert_one_line_error, clean_env, run_mapgpt

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "scripted-gpt"
PARENT = EXAMPLE / "run-r2r"
PATIENT = "openai:scripted-gpt-patient"


def _recorded_fork_args() -> list[str]:
    return json.loads((EXAMPLE / "run_args.json").read_text())["runs"]["fork-r2r-patient-at2"]


@pytest.fixture()
def cache(tmp_path: Path) -> Path:
    target = tmp_path / "cache"
    shutil.copytree(EXAMPLE / "cache", target)
    return target


def test_the_worked_example_forks_analyses_and_compares_from_the_cache(cache: Path, tmp_path: Path) -> None:
    env = clean_env(drop_data=True)
    out = tmp_path / "fork"
    args = [*_recorded_fork_args(), "--cache", "read-only", "--cache-dir", str(cache), "--out", str(out)]
    assert args[:2] == ["fork", "examples/scripted-gpt/run-r2r"] and PATIENT in args
    forked = run_mapgpt(*args, env=env, cwd=REPO)
    assert forked.returncode == 0, forked.stderr
    assert "forked 6 episodes of examples/scripted-gpt/run-r2r at step 2" in forked.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["fork"]["at_step"] == 2 and manifest["fork"]["parent_run"] == "examples/scripted-gpt/run-r2r"
    assert manifest["model"] == "scripted-gpt-patient"

    analysed = run_mapgpt("analyze", f"gpt={PARENT}", f"fork={out}", env=env, cwd=REPO)
    assert analysed.returncode == 0, analysed.stderr
    assert "fork fixed 1: 9007_0 (lost -> success, differs at step 7)" in analysed.stdout
    compared = run_mapgpt("compare", str(PARENT), str(out), env=env, cwd=REPO)
    assert compared.returncode == 0, compared.stderr
    assert "success: both 4, run-r2r only 0, fork only 1, neither 1" in compared.stdout

    again = run_mapgpt(*args, env=env, cwd=REPO)  # the same command resumes: all six are done
    assert again.returncode == 0 and "resumed: 6 episodes were already finished" in again.stderr


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        ([], ("one of --episodes IDS, --all or --class CLASS",)),
        (["--all", "--class", "lost"], ("one of --episodes IDS, --all or --class CLASS",)),
        (["--class", "nowhere"], ("--class must be one of", "lost")),
        (["--episodes", "9002_0"], ("episode 9002_0 is not among the 6 finished",)),
        (["--all", "--at", "-1"], ("--at must be 0 or more steps",)),
    ],
    ids=["no-choice", "two-choices", "bad-class", "unknown-episode", "negative-at"],
)
def test_bad_choices_are_one_line_errors(extra: list[str], fragments: tuple[str, ...], tmp_path: Path) -> None:
    at = [] if "--at" in extra else ["--at", "2"]
    result = run_mapgpt("fork", str(PARENT), *at, *extra, "--out", str(tmp_path / "f"), env=clean_env(drop_data=True))
    assert_one_line_error(result, *fragments)
    assert not (tmp_path / "f").exists()


def test_fork_needs_out_and_a_run_directory(tmp_path: Path) -> None:
    env = clean_env(drop_data=True)
    assert_one_line_error(run_mapgpt("fork", str(PARENT), "--at", "2", "--all", env=env), "needs --out DIR")
    assert_one_line_error(
        run_mapgpt("fork", str(tmp_path), "--at", "2", "--all", "--out", str(tmp_path / "f"), env=env),
        "is not a run directory",
    )
    assert_one_line_error(
        run_mapgpt("fork", str(PARENT), "--at", "2", "--all", "--out", str(PARENT), env=env), "is the parent run"
    )


def test_a_run_recorded_before_model_calls_is_refused(tmp_path: Path) -> None:
    old = REPO / "tests" / "fixtures" / "previous_release" / "scripted-gpt"  # run-r2r as version 1 wrote it
    result = run_mapgpt(
        "fork", str(old), "--at", "2", "--all", "--out", str(tmp_path / "f"), env=clean_env(drop_data=True)
    )
    assert_one_line_error(result, "recorded before mapgpt logged each model call", "run it again")


def test_another_fork_step_into_the_same_folder_is_refused(cache: Path, tmp_path: Path) -> None:
    env = clean_env(drop_data=True)
    out = tmp_path / "fork"
    base = [*_recorded_fork_args(), "--cache", "read-only", "--cache-dir", str(cache), "--out", str(out)]
    assert run_mapgpt(*base, env=env, cwd=REPO).returncode == 0
    at = base.index("--at") + 1
    other = [*base[:at], "3", *base[at + 1 :]]
    assert_one_line_error(run_mapgpt(*other, env=env, cwd=REPO), str(out))
