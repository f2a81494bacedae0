"""What `mapgpt run --retry-failed` says at its end and on Ctrl-C, from the tally summary.json records too."""

from __future__ import annotations

from pathlib import Path

from mapgpt_cli.runs.retry_failed import RetryTally


def _episodes(count: int, what: str = "episodes") -> str:
    return f"{count} {what.removesuffix('s') if count == 1 else what}"


def retry_notes(tally: RetryTally | None) -> list[str]:
    """The closing lines of a retry: what it re-ran, how that went, what is left."""
    if tally is None or not (tally.failed or tally.unfinished_run):
        return ["no episode had ended with an API error or a parse failure; nothing to re-run"]
    notes = []
    if tally.re_ran:
        fixed = tally.re_ran - tally.failed_again
        if not tally.failed_again:
            outcome = "it now ends cleanly" if tally.re_ran == 1 else "all now end cleanly"
        else:
            outcome = f"{fixed} now end{'s' if fixed == 1 else ''} cleanly, {tally.failed_again} failed again"
        notes.append(f"re-ran {_episodes(tally.re_ran, 'failed episodes')}: {outcome}")
    if tally.unfinished_run:
        notes.append(f"ran {_episodes(tally.unfinished_run)} the run had not finished")
    if tally.left:
        notes.append(
            f"{_episodes(tally.left, 'failed episodes')} not re-run yet (the earlier record still counts); "
            "the same command continues"
        )
    return notes


def interrupted_retry_message(tally: RetryTally, run_dir: Path) -> str:
    """The line Ctrl-C during a retry prints: how many failed episodes were re-run, and that the rest are kept."""
    done = f"re-ran {tally.re_ran} of the {_episodes(tally.failed, 'failed episodes')}"
    if tally.unfinished_run:
        done += f", ran {_episodes(tally.unfinished_run, 'unfinished episodes')}"
    return (
        f"interrupted: {done}; every other episode keeps its earlier record in {run_dir}; "
        "run the same command to finish the retry"
    )
