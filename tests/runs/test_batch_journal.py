"""batches.jsonl: what a restarted run learns from it, and a torn last line."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.llm.batch import BatchInfo, RequestCounts
from mapgpt_cli.runs.batch_journal import JOURNAL, BatchJournal, batch_run_id


def _batch(batch_id: str, status: str = "in_progress") -> BatchInfo:
    return BatchInfo(id=batch_id, status=status, input_file_id="file-1", counts=RequestCounts(2, 2, 0))


def test_a_created_batch_stays_open_until_finished(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    assert journal.last_round() == 0 and journal.open_batches() == [] and journal.unconfirmed_creates() == []
    journal.record_creating(1, "d1", "file-1", ["a", "b"])
    assert journal.unconfirmed_creates() == [("d1", 1)] and journal.open_batches() == []
    journal.record_created(1, "d1", _batch("batch-1"))
    assert journal.unconfirmed_creates() == []
    # A new process reads the same answers from the file.
    again = BatchJournal(tmp_path)
    assert again.open_batches() == [("batch-1", 1)] and again.last_round() == 1
    again.record_finished(1, _batch("batch-1", "completed"))
    assert BatchJournal(tmp_path).open_batches() == []
    assert BatchJournal(tmp_path).known_batch_ids() == {"batch-1"}
    events = [json.loads(line) for line in (tmp_path / JOURNAL).read_text().splitlines()]
    assert [e["event"] for e in events] == ["creating", "created", "finished"]
    assert events[0]["custom_ids"] == ["a", "b"] and events[2]["completed"] == 2 and events[2]["status"] == "completed"


def test_a_create_that_a_later_round_outlived_is_not_looked_for(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    journal.record_creating(1, "d1", "file-1", ["a"])  # its create failed; the run went on
    journal.record_creating(1, "d2", "file-2", ["a"])
    journal.record_created(1, "d2", _batch("batch-2"))
    assert journal.unconfirmed_creates() == [("d1", 1)]
    journal.record_finished(1, _batch("batch-2", "completed"))
    assert journal.unconfirmed_creates() == []
    # The same request set again in a later round is a batch of its own.
    journal.record_creating(2, "d2", "file-3", ["a"])
    assert journal.unconfirmed_creates() == [("d2", 2)]


def test_a_torn_last_line_is_ignored(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    journal.record_creating(1, "d1", "file-1", ["a"])
    journal.record_created(1, "d1", _batch("batch-1"))
    with open(tmp_path / JOURNAL, "ab") as handle:
        handle.write(b'{"event":"finished","round":1,"batch_id":"bat')
    assert BatchJournal(tmp_path).open_batches() == [("batch-1", 1)]


def test_the_run_id_names_the_directory_not_the_process(tmp_path: Path):
    assert batch_run_id(tmp_path / "run") == batch_run_id(tmp_path / "x" / ".." / "run")
    assert batch_run_id(tmp_path / "run") != batch_run_id(tmp_path / "other")
