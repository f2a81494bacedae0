"""What a retry says at its end and on Ctrl-C, for each thing it can have done."""

from __future__ import annotations

from pathlib import Path

import pytest

from mapgpt_cli.cli.retry_lines import interrupted_retry_message, retry_notes
from mapgpt_cli.runs.retry_failed import RetryTally


def _tally(failed: int = 0, re_ran: int = 0, failed_again: int = 0, unfinished_run: int = 0) -> RetryTally:
    return RetryTally(
        failed=failed, re_ran=re_ran, failed_again=failed_again, left=failed - re_ran, unfinished_run=unfinished_run
    )


@pytest.mark.parametrize(
    ("tally", "notes"),
    [
        (None, ["no episode had ended with an API error or a parse failure; nothing to re-run"]),
        (_tally(), ["no episode had ended with an API error or a parse failure; nothing to re-run"]),
        (_tally(1, 1), ["re-ran 1 failed episode: it now ends cleanly"]),
        (_tally(6, 6, 2), ["re-ran 6 failed episodes: 4 now end cleanly, 2 failed again"]),
        (_tally(2, 2, 1), ["re-ran 2 failed episodes: 1 now ends cleanly, 1 failed again"]),
        (_tally(0, 0, 0, 3), ["ran 3 episodes the run had not finished"]),
        (
            _tally(5, 2, 0, 1),  # stopped at the cost limit
            [
                "re-ran 2 failed episodes: all now end cleanly",
                "ran 1 episode the run had not finished",
                "3 failed episodes not re-run yet (the earlier record still counts); the same command continues",
            ],
        ),
    ],
)
def test_the_closing_lines_say_what_was_re_run_and_what_is_left(tally, notes):
    assert retry_notes(tally) == notes


def test_ctrl_c_names_how_many_of_the_failed_episodes_were_re_run():
    assert interrupted_retry_message(_tally(6, 1), Path("runs/x")) == (
        "interrupted: re-ran 1 of the 6 failed episodes; every other episode keeps its earlier record in runs/x; "
        "run the same command to finish the retry"
    )
    assert interrupted_retry_message(_tally(1, 0, 0, 2), Path("r")).startswith(
        "interrupted: re-ran 0 of the 1 failed episode, ran 2 unfinished episodes;"
    )
