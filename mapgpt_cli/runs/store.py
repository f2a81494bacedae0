"""The run directory: manifest.json, episodes.jsonl (append-only, resumable) and summary.json.

This module is the only writer of a run directory. Every episode is one JSON line written with a
single append, flushed and fsynced, so a crash loses at most the episode in flight; a torn last
line left by a crash is detected and dropped when the run is opened again. A record is replaced
(`--retry-failed`) by appending its successor: the last record of an episode counts (episode_lines.py),
and the file is compacted only by an atomic rename of a complete, fsynced copy.
"""

from __future__ import annotations

import json
import os
import threading
import warnings
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from mapgpt_cli.errors import ConfigError, DataError, cannot_write
from mapgpt_cli.records import (
    SCHEMA_VERSION,
    EpisodeRecord,
    Manifest,
    RunSummary,
    Selection,
    unreadable_version,
)
from mapgpt_cli.runs.episode_lines import (
    UNREADABLE,
    EpisodeLines,
    UnreadableLine,
    describe_unreadable,
    encode_record,
    keep_aside,
    read_episode_lines,
    replace_lines,
)

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; one run per directory is then the user's care
    fcntl = None  # type: ignore[assignment]

MANIFEST = "manifest.json"
EPISODES = "episodes.jsonl"
SUMMARY = "summary.json"


# What a crash during the very first atomic write can leave in an otherwise new run directory.
LOCK = ".lock"
_LEFTOVERS = frozenset(name + ".tmp" for name in (MANIFEST, EPISODES, SUMMARY)) | {LOCK}


class RunFileWarning(UserWarning):
    """Something in episodes.jsonl could not be used; the message says what and what happens to it."""


class TornLineWarning(RunFileWarning):
    """The last line of episodes.jsonl was cut short by a crash and has been dropped."""


class UnreadableLineWarning(RunFileWarning):
    """A line of episodes.jsonl is not an episode record; its episode is left out (or re-run by a resume)."""


@dataclass
class LoadedRun:
    """A run directory read back: its manifest and the episodes finished so far."""

    path: Path
    manifest: Manifest
    episodes: list[EpisodeRecord]
    dropped_torn_line: bool = False
    unreadable: tuple[UnreadableLine, ...] = ()  # lines left out because they are not episode records


def atomic_write_json(path: Path, payload: Any) -> None:
    """Write JSON to a temporary file, fsync it, then rename it into place."""
    # A name of its own per writer, so two writers never rename each other's file away.
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        handle = open(tmp, "w", encoding="utf-8")  # noqa: SIM115 (closed by the with below)
    except OSError as exc:
        raise cannot_write(path, exc) from None
    try:
        with handle:
            json.dump(payload, handle, indent=2, sort_keys=True)
            handle.write("\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _read_episode_lines(path: Path, *, repair: bool) -> EpisodeLines:
    """Parse episodes.jsonl, warning of a torn last line and of unreadable lines.

    With `repair` (a run resuming), a torn tail is cut off, and unreadable lines are moved to the
    side file and older records of an episode dropped, by one atomic rewrite.
    """
    read = read_episode_lines(path)
    if read.unreadable:
        what = describe_unreadable(path, read.unreadable)
        side = path.with_name(UNREADABLE)
        one = len(read.unreadable) == 1
        if repair:
            keep_aside(side, read.unreadable)  # kept first, so a crash between the two steps loses nothing
            message = f"{what} could not be read; moved to {side}, and " + (
                "its episode counts as unfinished and runs again" if one else "their episodes run again"
            )
        else:
            message = (
                f"{what} cannot be read and {'is' if one else 'are'} left out; `mapgpt run` resuming "
                f"{path.parent} moves {'it' if one else 'them'} to {side.name} and runs the episode{'' if one else 's'} again"
            )
        warnings.warn(message, UnreadableLineWarning, stacklevel=3)
    if repair and read.needs_rewrite:
        replace_lines(path, read.raw.values())
    elif repair and read.torn:
        with open(path, "r+b") as handle:
            handle.truncate(read.good_end)
            handle.flush()
            os.fsync(handle.fileno())
    if read.torn:
        warnings.warn(f"{path}: dropped a torn last line left by an interrupted run", TornLineWarning, stacklevel=3)
    return read


def read_manifest(run_dir: Path | str) -> Manifest:
    """The manifest of a run directory; DataError when it is missing or unreadable."""
    path = Path(run_dir)
    manifest_path = path / MANIFEST
    if not manifest_path.exists():
        raise DataError(f"{path} is not a run directory: {MANIFEST} is missing; give a folder that `mapgpt run` wrote")
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{manifest_path} cannot be read ({exc})") from None
    if not isinstance(manifest, dict):
        raise DataError(f"{manifest_path} is not a mapgpt manifest (not a JSON object)")
    _check_version(manifest_path, manifest)
    return cast(Manifest, manifest)


def _check_version(path: Path, record: dict[str, Any]) -> None:
    why = unreadable_version(record)
    if why is not None:
        raise DataError(f"{path}: {why}")


def load_run(run_dir: Path | str) -> LoadedRun:
    """Read a run directory without changing it (for `score` and `replay`)."""
    path = Path(run_dir)
    manifest = read_manifest(path)
    read = _read_episode_lines(path / EPISODES, repair=False)
    return LoadedRun(
        path=path,
        manifest=manifest,
        episodes=list(read.records.values()),
        dropped_torn_line=read.torn,
        unreadable=read.unreadable,
    )


def read_summary(run_dir: Path | str) -> RunSummary | None:
    """summary.json of a run directory; None while the run has not written one (or it cannot be read).

    A summary of a schema version this release cannot read is a DataError, not a missing one.
    """
    path = Path(run_dir) / SUMMARY
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(summary, dict):
        return None
    _check_version(path, summary)
    return cast(RunSummary, summary)


def has_saved_episodes(run_dir: Path | str) -> bool:
    """Whether a run directory holds at least one finished episode (what an interrupted run can say it kept)."""
    path = Path(run_dir) / EPISODES
    return path.is_file() and path.stat().st_size > 0


@dataclass
class RunStore:
    """An open run directory that a runner appends finished episodes to."""

    path: Path
    manifest: Manifest
    finished: dict[str, EpisodeRecord] = field(default_factory=dict)  # the record that counts, per episode
    rerun: set[str] = field(default_factory=set)  # finished episodes whose record this session replaces
    _raw: dict[str, bytes] = field(default_factory=dict, repr=False)  # each counted record's line as written
    _superseded: int = field(default=0, repr=False)  # lines in the file an appended record replaced
    _handle: Any = field(default=None, repr=False)
    _lock: Any = field(default=None, repr=False)
    created: bool = False  # this open made the directory's manifest
    previous_selection: Selection | None = None  # what the manifest selected before this open

    @classmethod
    def open(cls, run_dir: Path | str, manifest: Manifest, *, selected_ids: Collection[str] | None = None) -> RunStore:
        """Create a run directory, or reopen one made with the same configuration to resume it.

        With `selected_ids`, a directory holding finished episodes outside them is refused: its
        scores and this run's would disagree. A wider selection extends the run.
        """
        path = Path(run_dir)
        if path.exists() and not path.is_dir():
            raise ConfigError(f"--out {path} is a file, not a folder; give the path of a run directory")
        manifest_path = path / MANIFEST
        if not manifest_path.exists() and path.exists() and any(not _is_leftover(p.name) for p in path.iterdir()):
            raise ConfigError(f"{path} exists and is not a mapgpt run directory; choose another --out")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise cannot_write(path, exc) from None
        lock = _lock_run_dir(path)
        try:
            store = cls._open_locked(path, manifest, lock)
            if selected_ids is not None:
                store._check_selection(selected_ids)
            atomic_write_json(path / MANIFEST, store.manifest)
            return store
        except BaseException:
            lock.close()
            raise

    @classmethod
    def _open_locked(cls, path: Path, manifest: Manifest, lock: Any) -> RunStore:
        manifest_path = path / MANIFEST
        if manifest_path.exists():
            try:
                existing = json.loads(manifest_path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise DataError(f"{manifest_path} cannot be read ({exc}); move the run directory away") from None
            if not isinstance(existing, dict):
                raise DataError(
                    f"{manifest_path} is not a mapgpt manifest (not a JSON object); move the run directory away"
                )
            _check_version(manifest_path, existing)
            if existing.get("config") != manifest.get("config"):
                raise ConfigError(
                    f"{path} holds a run with a different configuration (differs in: "
                    f"{config_differences(existing.get('config') or {}, manifest.get('config') or {})}); "
                    "use another --out or the original flags"
                )
            # Keep the original start time; record that the run was resumed.
            merged = cast(Manifest, dict(existing))
            merged["schema_version"] = SCHEMA_VERSION  # rewritten by this release: its fields are version 2's
            merged["resumed_at"] = existing.get("resumed_at", []) + [manifest.get("started_at")]
            merged["selection"] = manifest.get("selection", existing.get("selection"))
            if "server" in manifest:  # the server the run was last resumed on is what a retry reconnects to
                merged["server"] = manifest["server"]
            merged.pop("finished_at", None)
            manifest = merged
        created = not manifest_path.exists()
        previous_selection = None if created else existing.get("selection")
        read = _read_episode_lines(path / EPISODES, repair=True)
        store = cls(
            path=path,
            manifest=manifest,
            finished=dict(read.records),
            _raw=dict(read.raw),
            _lock=lock,
            created=created,
            previous_selection=previous_selection,
        )
        return store

    def _check_selection(self, selected_ids: Collection[str]) -> None:
        outside = [iid for iid in self.finished if iid not in selected_ids]
        if outside:
            raise ConfigError(
                f"{self.path} already holds {len(outside)} finished episodes this selection leaves out "
                f"(e.g. {outside[0]}; the run was made with {_describe(self.previous_selection)}); "
                "use another --out, or a selection that includes them"
            )

    def discard_if_new_and_empty(self) -> None:
        """Remove a run directory this run created and never finished an episode in."""
        if (
            not self.created
            or self.finished
            or (self.path / EPISODES).exists()
            and (self.path / EPISODES).stat().st_size
        ):
            return
        for name in (MANIFEST, EPISODES, SUMMARY, LOCK):
            (self.path / name).unlink(missing_ok=True)
        try:
            self.path.rmdir()
        except OSError:
            pass  # something else was put there meanwhile: leave it

    def needs_run(self, instr_id: str) -> bool:
        """Whether this session still has to run the episode: not finished, or finished but to be replaced."""
        return instr_id not in self.finished or instr_id in self.rerun

    def replace_records(self, instr_ids: Collection[str]) -> None:
        """Mark finished episodes to be run again; each old record stays in the file until its successor is written."""
        self.rerun |= {iid for iid in instr_ids if iid in self.finished}

    def append(self, episode: EpisodeRecord) -> None:
        """Durably append one finished episode (one write of one line, then fsync).

        An episode already finished is written again only when marked by `replace_records`: the
        new record is appended after the old one, which from then on no longer counts.
        """
        iid = episode["instr_id"]
        if not self.needs_run(iid):
            return
        if self._handle is None:
            self._handle = open(self.path / EPISODES, "ab", buffering=0)
        line = encode_record(episode)
        self._handle.write(line + b"\n")
        os.fsync(self._handle.fileno())
        if iid in self.finished:
            self._superseded += 1
            del self.finished[iid], self._raw[iid]  # the record counts at its new place, as a reader sees it
        self.finished[iid], self._raw[iid] = episode, line
        self.rerun.discard(iid)

    def compact(self) -> None:
        """Drop the records later ones replaced: an atomic rename of a complete copy, so a crash changes nothing."""
        if not self._superseded:
            return
        self._close_file()  # the append handle would go on writing to the replaced file
        replace_lines(self.path / EPISODES, self._raw.values())
        self._superseded = 0

    def finish(self, summary: RunSummary, finished_at: str | None) -> None:
        """Compact episodes.jsonl, write summary.json and stamp the manifest with the end time (None: interrupted)."""
        self.compact()
        self._close_file()
        atomic_write_json(self.path / SUMMARY, summary)
        if finished_at is not None:
            self.manifest["finished_at"] = finished_at
            atomic_write_json(self.path / MANIFEST, self.manifest)

    def _close_file(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def close(self) -> None:
        """Close episodes.jsonl and let other processes open the run directory."""
        self._close_file()
        if self._lock is not None:
            self._lock.close()  # closing the descriptor releases the flock
            self._lock = None


_ABSENT = object()


def config_differences(recorded: Mapping[str, Any], asked: Mapping[str, Any]) -> str:
    """`max_steps 15 -> 9, objects (default) -> none`: only what differs, the run's value first.

    Another kind of agent (a baseline instead of a model) records other fields altogether; those
    follow from `llm` and are left out, so the line names what the user changed.
    """
    keys = [k for k in sorted(set(recorded) | set(asked)) if recorded.get(k, _ABSENT) != asked.get(k, _ABSENT)]
    if recorded.get("llm") != asked.get("llm"):
        keys = [k for k in keys if k in recorded and k in asked]

    def shown(key: str, value: Any) -> str:
        if value is _ABSENT:
            return "(default)"
        if key.endswith("_sha256") and isinstance(value, str):
            return value[:12]  # enough to tell two files apart on one line
        return json.dumps(value, ensure_ascii=False)

    return ", ".join(f"{k} {shown(k, recorded.get(k, _ABSENT))} -> {shown(k, asked.get(k, _ABSENT))}" for k in keys)


def _describe(selection: Selection | None) -> str:
    parts = []
    if selection is None:
        return "the whole split"
    if selection.get("limit") is not None:
        parts.append(f"--limit {selection['limit']}")
    if selection.get("episodes"):
        parts.append(f"--episodes ({len(selection['episodes'])} ids)")
    if selection.get("shard"):
        parts.append(f"--shard {selection['shard']}")
    return " ".join(parts) or "the whole split"


def _is_leftover(name: str) -> bool:
    return name in _LEFTOVERS or name.endswith(".tmp")


def _lock_run_dir(path: Path) -> Any:
    """An exclusive lock on the run directory for this process, so two runs never append to one file."""
    handle = open(path / LOCK, "a+")
    if fcntl is None:
        return handle
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise ConfigError(
            f"{path} is in use by another mapgpt run; wait for it to finish, or choose another --out"
        ) from None
    return handle
