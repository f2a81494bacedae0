"""Merge response caches: the caches of sharded runs (one per machine) into one file.

SQLite over a network file system is not safe to share between running processes, so each shard
keeps its own cache and the caches are merged once the shards are done.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.llm.cache import ResponseCache

CACHE_FILE = "responses.sqlite"
_COLUMNS = "key, model, base_url, response_format_used, request_json, response_json, created_at"
_BATCH_ROWS = 1000


@dataclass(frozen=True)
class MergeReport:
    """What a merge did: rows read, new rows, rows already present, and keys answered differently."""

    sources: int
    rows_read: int
    added: int
    already_present: int
    conflicting: int  # same request, another reply (not just another id or timestamp): the destination's is kept


def cache_file(path: Path) -> Path:
    """A cache file (an existing file or a name ending in .sqlite), else the responses.sqlite of a --cache-dir folder."""
    path = Path(path).expanduser()
    return path if path.is_file() or path.suffix == ".sqlite" else path / CACHE_FILE


def _open_source(path: Path) -> sqlite3.Connection:
    if not path.is_file():
        raise DataError(f"no response cache at {path}; give a cache file or a --cache-dir folder holding {CACHE_FILE}")
    try:
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        conn.execute("SELECT key FROM responses LIMIT 1")
    except sqlite3.DatabaseError as exc:
        raise DataError(f"{path} is not a mapgpt response cache ({exc})") from None
    return conn


def _same_reply(a_json: str, b_json: str) -> bool:
    # Two calls with one request differ in id, timestamp and usage; the reply is what counts.
    if a_json == b_json:
        return True
    try:
        return bool(json.loads(a_json).get("choices") == json.loads(b_json).get("choices"))
    except (json.JSONDecodeError, AttributeError):
        return False


def merge_caches(sources: Sequence[Path], into: Path) -> MergeReport:
    """Copy every response of `sources` into the cache `into` (created if missing); never overwrite one."""
    if not sources:
        raise ConfigError("cache merge needs at least one source cache")
    target = cache_file(into)
    files = [cache_file(s) for s in sources]
    for path in files:
        if path.exists() and target.exists() and path.resolve() == target.resolve():
            raise ConfigError(f"{path} is both a source and the destination; merge into another file")
    connections = [_open_source(f) for f in files]  # every source checked before the target is touched
    rows_read = added = present = conflicting = 0
    ResponseCache(target).close()  # creates the file and its schema when missing, checks it otherwise
    conn = sqlite3.connect(str(target), timeout=30.0, isolation_level=None)
    try:
        for source in connections:
            cursor = source.execute(f"SELECT {_COLUMNS} FROM responses ORDER BY key")
            while rows := cursor.fetchmany(_BATCH_ROWS):
                rows_read += len(rows)
                conn.execute("BEGIN IMMEDIATE")
                for row in rows:
                    existing = conn.execute("SELECT response_json FROM responses WHERE key = ?", (row[0],)).fetchone()
                    if existing is None:
                        conn.execute(f"INSERT INTO responses ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?)", row)
                        added += 1
                    elif _same_reply(existing[0], row[5]):
                        present += 1
                    else:
                        conflicting += 1
                conn.execute("COMMIT")
    finally:
        conn.close()
        for source in connections:
            source.close()
    return MergeReport(
        sources=len(files), rows_read=rows_read, added=added, already_present=present, conflicting=conflicting
    )
