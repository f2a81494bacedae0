"""batches.jsonl: what a restarted run learns from it, and a torn last line."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.llm.batch import BatchInfo, RequestCounts
from mapgpt_cli.runs.batch_journal import JOURNAL, BatchJournal


def _batch(batch_id: str, status: str = "in_progress") -> BatchInfo:
    return BatchInfo(id=batch_id, status=status, input_file_id="file-1", counts=RequestCounts(2, 2, 0))


def test_a_created_batch_stays_open_until_finished(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    assert journal.last_round() == 0 and journal.open_batch("d1") is None
    journal.record_creating(1, "d1", "file-1", ["a", "b"])
    assert journal.unconfirmed_create("d1") and journal.open_batch("d1") is None
    journal.record_created(1, "d1", _batch("batch-1"))
    assert not journal.unconfirmed_create("d1")
    # A new process reads the same answers from the file.
    again = BatchJournal(tmp_path)
    assert again.open_batch("d1") == ("batch-1", 1) and again.open_batch("d2") is None
    again.record_finished(1, _batch("batch-1", "completed"))
    assert BatchJournal(tmp_path).open_batch("d1") is None
    assert BatchJournal(tmp_path).known_batch_ids() == {"batch-1"}
    events = [json.loads(line) for line in (tmp_path / JOURNAL).read_text().splitlines()]
    assert [e["event"] for e in events] == ["creating", "created", "finished"]
    assert events[0]["custom_ids"] == ["a", "b"] and events[2]["completed"] == 2 and events[2]["status"] == "completed"


def test_the_same_request_set_in_a_later_round_is_a_new_batch(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    for round_no, batch_id in ((1, "batch-1"), (2, "batch-2")):
        journal.record_creating(round_no, "same", "file-1", ["a"])
        journal.record_created(round_no, "same", _batch(batch_id))
    journal.record_finished(1, _batch("batch-1", "completed"))
    assert journal.open_batch("same") == ("batch-2", 2) and journal.last_round() == 2
    journal.record_creating(3, "same", "file-2", ["a"])
    assert journal.unconfirmed_create("same")


def test_a_torn_last_line_is_ignored(tmp_path: Path):
    journal = BatchJournal(tmp_path)
    journal.record_creating(1, "d1", "file-1", ["a"])
    journal.record_created(1, "d1", _batch("batch-1"))
    with open(tmp_path / JOURNAL, "ab") as handle:
        handle.write(b'{"event":"finished","round":1,"batch_id":"bat')
    assert BatchJournal(tmp_path).open_batch("d1") == ("batch-1", 1)
