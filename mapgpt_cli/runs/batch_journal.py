"""The run directory's record of Batch API rounds: an append-only `batches.jsonl`.

Three events per batch: `creating` (the input file is uploaded, the create is about to be sent),
`created` (the server's batch id) and `finished` (its final status, once its replies are in the
response cache). A restarted run first finishes every batch that was created but not finished,
instead of creating it again; a `creating` without its `created` means the process died in
between, so the server's batch list is searched for it. Each event is one write of one line, then fsync; a line torn by
a crash is ignored.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from mapgpt_cli.llm.batch import BatchInfo

JOURNAL = "batches.jsonl"


def batch_run_id(run_dir: Path) -> str:
    """The run's name in its batches' metadata: stable for one run directory, whatever the process."""
    return hashlib.sha256(str(Path(run_dir).resolve()).encode()).hexdigest()[:16]


class BatchJournal:
    """The batches of one run directory; it implements mapgpt_cli.llm.batching.RoundJournal."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / JOURNAL
        self.events: list[dict[str, Any]] = self._read()

    def _read(self) -> list[dict[str, Any]]:
        if not self.path.is_file():
            return []
        events: list[dict[str, Any]] = []
        for text in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                event = json.loads(text)
            except json.JSONDecodeError:
                continue  # the torn last line of a killed process
            if isinstance(event, dict) and isinstance(event.get("event"), str):
                events.append(event)
        return events

    def _append(self, event: dict[str, Any]) -> None:
        event = {**event, "at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(event, ensure_ascii=False, separators=(",", ":")) + "\n").encode("utf-8")
        with open(self.path, "ab", buffering=0) as handle:
            handle.write(line)
            os.fsync(handle.fileno())
        self.events.append(event)

    # -- questions a restarted run asks
    def last_round(self) -> int:
        """The highest round number recorded (0 before the first)."""
        return max((int(e.get("round", 0)) for e in self.events), default=0)

    def open_batches(self) -> list[tuple[str, int]]:
        """(batch id, round) of every batch created but not finished, oldest first."""
        finished = {e.get("batch_id") for e in self.events if e["event"] == "finished"}
        return [
            (str(e["batch_id"]), int(e.get("round", 0)))
            for e in self.events
            if e["event"] == "created" and e.get("batch_id") not in finished
        ]

    def unconfirmed_creates(self) -> list[tuple[str, int]]:
        """(digest, round) of each create sent after the last finished batch and never confirmed.

        Only the tail counts: a process that went on to finish a batch after a `creating` would
        have recorded that create had it succeeded.
        """
        last_finished = max((i for i, e in enumerate(self.events) if e["event"] == "finished"), default=-1)
        tail = self.events[last_finished + 1 :]
        confirmed = {(e.get("digest"), e.get("round")) for e in tail if e["event"] == "created"}
        return [
            (str(e["digest"]), int(e.get("round", 0)))
            for e in tail
            if e["event"] == "creating" and (e.get("digest"), e.get("round")) not in confirmed
        ]

    def known_batch_ids(self) -> set[str]:
        return {str(e["batch_id"]) for e in self.events if e.get("batch_id")}

    # -- records
    def record_creating(self, round_no: int, digest: str, input_file_id: str, custom_ids: Sequence[str]) -> None:
        self._append(
            {
                "event": "creating",
                "round": round_no,
                "digest": digest,
                "input_file_id": input_file_id,
                "custom_ids": list(custom_ids),
            }
        )

    def record_created(self, round_no: int, digest: str, batch: BatchInfo) -> None:
        self._append(
            {
                "event": "created",
                "round": round_no,
                "digest": digest,
                "batch_id": batch.id,
                "input_file_id": batch.input_file_id,
                "status": batch.status,
            }
        )

    def record_finished(self, round_no: int, batch: BatchInfo) -> None:
        self._append(
            {
                "event": "finished",
                "round": round_no,
                "batch_id": batch.id,
                "status": batch.status,
                "output_file_id": batch.output_file_id,
                "error_file_id": batch.error_file_id,
                "completed": batch.counts.completed,
                "failed": batch.counts.failed,
            }
        )
