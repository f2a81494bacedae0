"""tests/support/cli.py: an in-process run says what a real process says, and leaves no state behind."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

from tests.support.cli import CliResult, assert_one_line_error, run_mapgpt, run_mapgpt_process


@pytest.mark.slow
def test_in_process_output_matches_a_real_process(tmp_path: Path) -> None:
    # A one-line error, a usage error (click's, re-worded by main()) and the bare command's help,
    # against the installed console script (its program name is "mapgpt", like the in-process run's).
    env = {k: v for k, v in os.environ.items() if k != "MAPGPT_DEBUG"}
    for args in (["score", str(tmp_path / "absent.json")], ["graph", "candidates", "--format"], []):
        inside, outside = (
            run_mapgpt(*args, env=env, cwd=tmp_path),
            run_mapgpt_process(*args, env=env, cwd=tmp_path, installed=True),
        )
        assert inside == outside, args


def test_env_cwd_argv_and_handlers_are_put_back(tmp_path: Path) -> None:
    before = (dict(os.environ), os.getcwd(), list(sys.argv), signal.getsignal(signal.SIGTERM))
    env = {"PATH": os.environ.get("PATH", ""), "MAPGPT_DATA": str(tmp_path / "nodata")}
    result = run_mapgpt("data", "check", env=env, cwd=tmp_path)
    # The command saw only env= (its data folder), and the test process got its own state back.
    assert_one_line_error(result, str(tmp_path / "nodata"), "does not exist", code=1)
    assert (dict(os.environ), os.getcwd(), list(sys.argv), signal.getsignal(signal.SIGTERM)) == before


def test_debug_prints_the_traceback_with_status_1(tmp_path: Path) -> None:
    result = run_mapgpt("score", str(tmp_path / "absent.json"), "--debug")
    assert result.returncode == 1 and "Traceback (most recent call last)" in result.stderr


@pytest.mark.parametrize(
    "result",
    [
        CliResult(0, "", "error: fine words\n"),  # exit 0
        CliResult(1, "", "error: one\nerror: two\n"),  # two lines
        CliResult(1, "", "Traceback (most recent call last):\n"),  # a traceback
        CliResult(1, "", "warning: not an error line\n"),  # no error: prefix
        CliResult(1, "", "error: other words\n"),  # the fragment is missing
    ],
)
def test_the_one_line_assertion_fails_on_what_it_guards_against(result: CliResult) -> None:
    with pytest.raises(AssertionError):
        assert_one_line_error(result, "fine words")


def test_the_one_line_assertion_returns_the_line_and_checks_the_code() -> None:
    result = CliResult(2, "", "\nerror: bad --flag (see `mapgpt x --help`)\n")
    assert assert_one_line_error(result, "bad --flag", code=2) == "error: bad --flag (see `mapgpt x --help`)"
    with pytest.raises(AssertionError):
        assert_one_line_error(result, code=1)
