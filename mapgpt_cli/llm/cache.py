"""A SQLite cache of model responses, keyed by the request, so reruns and CI cost nothing.

One file in WAL mode with a busy timeout: many asyncio tasks share one connection behind a
lock (calls run in a worker thread), and several processes may use the same file at once.
Only successful responses are stored; headers (and so the API key) never are.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import hashlib
import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import platformdirs

from mapgpt_cli.config import CacheMode
from mapgpt_cli.errors import DataError
from mapgpt_cli.llm.types import ChatRequest

CACHE_MODES = CacheMode.values()
SCHEMA_VERSION = 1
_DATA_URI_MARK = ";base64,"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    model TEXT NOT NULL,
    base_url TEXT NOT NULL,
    response_format_used TEXT NOT NULL,
    request_json TEXT NOT NULL,
    response_json TEXT NOT NULL,
    created_at REAL NOT NULL
)
"""


def default_cache_path() -> Path:
    """The per-user response cache: <user cache dir>/mapgpt/responses.sqlite."""
    return Path(platformdirs.user_cache_dir("mapgpt", appauthor=False)) / "responses.sqlite"


def _digest_data_uri(uri: str) -> str:
    head, _, payload = uri.partition(_DATA_URI_MARK)
    try:
        data = base64.b64decode(payload, validate=False)
    except (binascii.Error, ValueError):
        data = payload.encode("utf-8")
    return f"{head};sha256={hashlib.sha256(data).hexdigest()}"


def _without_image_bytes(value: Any) -> Any:
    # Images are identified by the hash of their bytes: keys stay small and cheap to compute.
    if isinstance(value, str):
        return _digest_data_uri(value) if value.startswith("data:") and _DATA_URI_MARK in value else value
    if isinstance(value, dict):
        return {str(k): _without_image_bytes(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_without_image_bytes(v) for v in value]
    return value


def canonical_request_json(request: ChatRequest, base_url: str) -> str:
    """The request as the cache sees it: stable key order, image bytes replaced by their sha256."""
    payload = {
        "base_url": base_url.rstrip("/"),
        "model": request.model,
        "messages": _without_image_bytes(list(request.messages)),
        "temperature": float(request.temperature),
        "max_tokens": request.max_tokens,
        "response_format": request.response_format,
        "json_schema": request.json_schema,
    }
    if request.reasoning_effort is not None:  # only when set, so keys recorded before it existed stay valid
        payload["reasoning_effort"] = request.reasoning_effort
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def request_key(request: ChatRequest, base_url: str) -> str:
    """sha256 hex of the canonical request JSON."""
    return hashlib.sha256(canonical_request_json(request, base_url).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CacheEntry:
    key: str
    model: str
    response_format_used: str
    raw: dict[str, Any]  # the server's full response JSON, usage included
    created_at: float


class ResponseCache:
    """A response cache in one SQLite file; safe across asyncio tasks, threads and processes."""

    def __init__(self, path: Path | str, *, busy_timeout_s: float = 30.0, create: bool = True) -> None:
        """Open (or, with `create`, make) the cache file; pass create=False in read-only runs."""
        self.path = Path(path).expanduser()
        self._lock = threading.Lock()
        if not create and not self.path.is_file():
            raise DataError(f"no response cache at {self.path}; record one first with cache mode read-write")
        if not create:
            self._open_read_only(busy_timeout_s)
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataError(f"cannot create the response cache folder {self.path.parent}: {exc.strerror}") from None
        try:
            # Autocommit: each statement is its own short transaction, so writers never hold a
            # read lock they then try to upgrade (which SQLite answers with an immediate BUSY).
            self._conn = sqlite3.connect(
                str(self.path), timeout=busy_timeout_s, isolation_level=None, check_same_thread=False
            )
            self._conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            self._initialise(busy_timeout_s)
        except sqlite3.DatabaseError as exc:
            raise DataError(
                f"response cache {self.path} is not a usable SQLite file ({exc}); delete it or choose another cache path"
            ) from None

    def _initialise(self, busy_timeout_s: float) -> None:
        # Switching to WAL takes an exclusive lock that SQLite does not wait for with the busy
        # handler, so two processes opening a new cache at once can see "database is locked":
        # retry for up to the busy timeout. WAL is persistent, so later opens skip the switch.
        deadline = time.monotonic() + busy_timeout_s
        while True:
            try:
                if self._conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
                    self._conn.execute("PRAGMA journal_mode = WAL")
                self._conn.execute("PRAGMA synchronous = NORMAL")
                self._conn.execute(_SCHEMA)
                if self._conn.execute("PRAGMA user_version").fetchone()[0] != SCHEMA_VERSION:
                    self._conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.02)

    def _open_read_only(self, busy_timeout_s: float) -> None:
        # mode=ro leaves the file byte-identical (no WAL switch, no side files), so a cache
        # committed to a repository can be replayed in place.
        try:
            uri = f"{self.path.resolve().as_uri()}?mode=ro"
            self._conn = sqlite3.connect(
                uri, uri=True, timeout=busy_timeout_s, isolation_level=None, check_same_thread=False
            )
            self._conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            self._conn.execute("SELECT 1 FROM responses LIMIT 1")
        except sqlite3.DatabaseError as exc:
            raise DataError(
                f"response cache {self.path} is not a usable SQLite file ({exc}); delete it or choose another cache path"
            ) from None

    def get(self, key: str) -> CacheEntry | None:
        """The stored response for a key, or None."""
        with self._lock:
            row = self._conn.execute(
                "SELECT model, response_format_used, response_json, created_at FROM responses WHERE key = ?", (key,)
            ).fetchone()
        if row is None:
            return None
        try:
            raw = json.loads(row[2])
        except json.JSONDecodeError:
            return None  # a damaged row is a miss; the next successful call replaces it
        return CacheEntry(key=key, model=row[0], response_format_used=row[1], raw=raw, created_at=row[3])

    def put(
        self, key: str, *, model: str, base_url: str, response_format_used: str, request_json: str, raw: dict[str, Any]
    ) -> None:
        """Store one successful response (replacing any earlier one for the key)."""
        response_json = json.dumps(raw, ensure_ascii=False, separators=(",", ":"))
        with self._lock:
            self._conn.execute(
                "INSERT OR REPLACE INTO responses"
                " (key, model, base_url, response_format_used, request_json, response_json, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (key, model, base_url.rstrip("/"), response_format_used, request_json, response_json, time.time()),
            )

    async def aget(self, key: str) -> CacheEntry | None:
        """`get` in a worker thread, so a busy file never blocks the event loop."""
        return await asyncio.to_thread(self.get, key)

    async def aput(self, key: str, **fields: Any) -> None:
        await asyncio.to_thread(lambda: self.put(key, **fields))

    def __len__(self) -> int:
        with self._lock:
            return int(self._conn.execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def integrity_ok(self) -> bool:
        """True when SQLite's integrity check finds no damage."""
        with self._lock:
            rows = self._conn.execute("PRAGMA integrity_check").fetchall()
        return [tuple(r) for r in rows] == [("ok",)]

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    def __enter__(self) -> ResponseCache:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
