"""episodes.jsonl read line by line: which record of an episode counts, unreadable lines, atomic rewrites.

A record is replaced by appending its successor, never by editing the file in place, so at any
moment of a crash every episode has its old record or its new one. When an episode has several
readable records, the last one in the file counts. A line that is not an episode record (garbled by
an editor or a full disk) is unreadable: it is reported with its line number and, when the text
still shows it, its episode id. A garbled last line is a write cut short by a crash (torn).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from mapgpt_cli.errors import DataError
from mapgpt_cli.records import EpisodeRecord, unreadable_version

UNREADABLE = "episodes.unreadable.jsonl"  # where a resuming run keeps the lines it could not read

# The id of an episode can often still be read off a line that no longer parses.
_INSTR_ID = re.compile(rb'"instr_id"\s*:\s*("(?:[^"\\\n]|\\.)*")')


@dataclass(frozen=True)
class UnreadableLine:
    """A line of episodes.jsonl that is not an episode record: where it is, whose it was, its bytes."""

    number: int
    instr_id: str | None
    raw: bytes

    def label(self) -> str:
        """`line 11 (episode 1021_2)`, or `line 11` when the id cannot be read."""
        return f"line {self.number}" + (f" (episode {self.instr_id})" if self.instr_id else "")


@dataclass(frozen=True)
class EpisodeLines:
    """episodes.jsonl read back: the record that counts for each episode, and what could not be used."""

    records: dict[str, EpisodeRecord]  # instr_id -> its last record, in the file order of those records
    raw: dict[str, bytes]  # instr_id -> that record's line as written (no newline)
    unreadable: tuple[UnreadableLine, ...] = ()
    torn: bool = False  # the last line was cut short by a crash
    good_end: int = 0  # bytes before the torn last line
    superseded: int = 0  # older records of an episode that a later one replaces

    @property
    def needs_rewrite(self) -> bool:
        """Whether a compacted file would differ by more than a torn tail."""
        return bool(self.unreadable or self.superseded)


def _readable_id(raw: bytes) -> str | None:
    match = _INSTR_ID.search(raw)
    if match is None:
        return None
    try:
        value = json.loads(match.group(1))
    except ValueError:
        return None
    return value if isinstance(value, str) and value else None


def _record(raw: bytes) -> EpisodeRecord | None:
    """The episode record on a line, or None when the line is not one."""
    try:
        value = json.loads(raw)
    except (ValueError, RecursionError):  # ValueError covers bad JSON and bad UTF-8
        return None
    if not isinstance(value, dict) or not isinstance(value.get("instr_id"), str):
        return None
    return cast(EpisodeRecord, value)


def read_episode_lines(path: Path) -> EpisodeLines:
    """Parse episodes.jsonl without changing it; an absent file holds no records.

    A record of a schema version this release cannot read is a DataError: it is no damaged line
    that a resume may move aside and run again.
    """
    if not path.exists():
        return EpisodeLines(records={}, raw={})
    lines = path.read_bytes().split(b"\n")
    tail = lines.pop()  # bytes after the last newline: empty unless a write was cut short
    records: dict[str, EpisodeRecord] = {}
    raws: dict[str, bytes] = {}
    unreadable: list[UnreadableLine] = []
    good_end, torn, superseded = 0, bool(tail.strip()), 0
    for number, raw in enumerate(lines, start=1):
        if raw.strip():
            record = _record(raw)
            if record is None and number == len(lines) and not _is_json(raw):
                torn = True  # a crash can leave a garbled last line even with its newline
                break
            if record is None:
                unreadable.append(UnreadableLine(number=number, instr_id=_readable_id(raw), raw=raw))
            else:
                why = unreadable_version(record)
                if why is not None:
                    raise DataError(f"{path} line {number}: {why}")
                iid = record["instr_id"]
                if iid in records:
                    superseded += 1
                    del records[iid], raws[iid]  # the later record counts, at its own place in the file
                records[iid], raws[iid] = record, raw
        good_end += len(raw) + 1
    return EpisodeLines(
        records=records,
        raw=raws,
        unreadable=tuple(unreadable),
        torn=torn,
        good_end=good_end,
        superseded=superseded,
    )


def _is_json(raw: bytes) -> bool:
    try:
        json.loads(raw)
    except (ValueError, RecursionError):
        return False
    return True


def encode_record(record: EpisodeRecord) -> bytes:
    """One record as its line in episodes.jsonl (compact JSON, UTF-8, no newline)."""
    return json.dumps(record, ensure_ascii=False, separators=(",", ":")).encode("utf-8")


def fsync_dir(path: Path) -> None:
    """Make a rename in `path` durable (a no-op where directories cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a directory; the rename itself is still atomic
    finally:
        os.close(fd)


def replace_lines(path: Path, lines: Iterable[bytes]) -> None:
    """Make `path` hold exactly `lines`: a temporary file written and fsynced, then renamed over it."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        for raw in lines:
            handle.write(raw + b"\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)  # a reader or a crash sees the old file or the new one, never a mix
    fsync_dir(path.parent)


def keep_aside(path: Path, unreadable: Iterable[UnreadableLine]) -> None:
    """Append unreadable lines to the side file `path` (once each, fsynced) before they leave episodes.jsonl."""
    present = set(path.read_bytes().split(b"\n")) if path.exists() else set()
    new = [line.raw for line in unreadable if line.raw not in present]  # a crash may have kept it already
    if not new:
        return
    with open(path, "ab") as handle:
        for raw in new:
            handle.write(raw + b"\n")
        handle.flush()
        os.fsync(handle.fileno())
    fsync_dir(path.parent)


def describe_unreadable(path: Path, unreadable: tuple[UnreadableLine, ...]) -> str:
    """`RUN/episodes.jsonl line 11 (episode 1021_2)` or `... lines 11 (episode 1021_2), 14`."""
    labels = [line.label() for line in unreadable]
    if len(labels) == 1:
        return f"{path} {labels[0]}"
    return f"{path} lines " + ", ".join(label.removeprefix("line ") for label in labels)
