"""Fetch the public connectivity graphs and R2R / REVERIE annotations into a data folder.

Every file is checked against the sha256 manifest shipped in the package (data/checksums.py).
Transfers stream into `<file>.part` and continue with an HTTP Range request after an
interruption; verified files are renamed into place atomically and skipped on the next run.
Where the files come from is data/sources.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterable, Mapping
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import httpx

from mapgpt_cli import __version__
from mapgpt_cli.data.checksums import PART_SUFFIX, FileChecksum, file_matches, load_manifest, sha256_file
from mapgpt_cli.data.sources import (
    DataFile,
    bbox_viewpoint_location,
    plan_download,
    resolve_mirror,
    source_url,
    upstream_location,
)
from mapgpt_cli.data.transfer import FileFailure, ProgressCallback, ProgressEvent, Transfer
from mapgpt_cli.errors import DataError

# -- progress and results ------------------------------------------------------------


@dataclass(frozen=True)
class FileOutcome:
    rel_path: str
    status: Literal["skipped", "downloaded", "resumed", "failed"]
    bytes_fetched: int = 0
    message: str | None = None


@dataclass(frozen=True)
class DownloadReport:
    dest: Path
    mirror: str | None
    outcomes: tuple[FileOutcome, ...]

    def with_status(self, *statuses: str) -> tuple[FileOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status in statuses)

    @property
    def failed(self) -> tuple[FileOutcome, ...]:
        return self.with_status("failed")

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def bytes_fetched(self) -> int:
        return sum(o.bytes_fetched for o in self.outcomes)

    def failure_message(self) -> str:
        """One line naming the first failed file and how many others failed."""
        failed = self.failed
        if not failed:
            return ""
        first = failed[0]
        more = f" (and {len(failed) - 1} more file(s))" if len(failed) > 1 else ""
        return f"{first.rel_path}: {first.message}{more}"


# -- per-file jobs -------------------------------------------------------------------


def _replace_atomically(data: bytes, final: Path) -> None:
    tmp = final.with_name(final.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, final)


def _mismatch(expected: FileChecksum, actual_sha: str, actual_size: int) -> str:
    return (
        f"checksum mismatch after a second download (got {actual_size} bytes, sha256 {actual_sha[:12]}..., "
        f"expected {expected.size_bytes} bytes, sha256 {expected.sha256[:12]}...); the source serves "
        "different content than the published release, nothing was kept"
    )


def _included_viewpoints(dest: Path, scan: str) -> list[str]:
    graph_path = dest / "connectivity" / f"{scan}_connectivity.json"
    try:
        records = json.loads(graph_path.read_bytes())
        return [str(r["image_id"]) for r in records if r["included"]]
    except FileNotFoundError:
        raise FileFailure(f"needs {graph_path.relative_to(dest)}, which is missing (it failed to download)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FileFailure(
            f"cannot read the viewpoints of scan {scan} from {graph_path} ({type(exc).__name__})"
        ) from None


def _viewpoint_objects(raw: bytes, scan: str, viewpoint: str) -> dict[str, Any]:
    """The objects of one per-viewpoint file `{viewpoint: {objId: {...}}}`."""
    content = json.loads(raw)
    if not isinstance(content, dict) or len(content) != 1:
        raise ValueError("expected one viewpoint key")
    ((key, objects),) = content.items()
    if key not in (viewpoint, f"{scan}_{viewpoint}") or not isinstance(objects, dict):
        raise ValueError(f"unexpected key {key!r}")
    return objects


def merge_bbox(per_viewpoint: Mapping[str, dict[str, Any]]) -> bytes:
    """The merged per-scan object file, serialised exactly as the reference data folder has it."""
    return json.dumps(dict(per_viewpoint), sort_keys=True, separators=(",", ":")).encode("utf-8")


class _Downloader:
    def __init__(
        self, dest: Path, transfer: Transfer, mirror: str | None, emit: ProgressCallback, workers: int
    ) -> None:
        self.dest = dest
        self.transfer = transfer
        self.mirror = mirror
        self.emit = emit
        self.workers = max(1, workers)

    def run(self, item: DataFile) -> FileOutcome:
        final = self.dest / item.rel_path
        unit = "viewpoints" if item.group == "bbox" else "B"
        if file_matches(final, item.expected):
            self.emit(ProgressEvent(item.rel_path, "finish", 0, None, unit, "skipped"))
            return FileOutcome(item.rel_path, "skipped")
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            outcome = self._merge_bbox(item, final) if item.group == "bbox" else self._fetch_file(item, final)
        except FileFailure as exc:
            outcome = FileOutcome(item.rel_path, "failed", message=str(exc))
        self.emit(ProgressEvent(item.rel_path, "finish", 0, None, unit, outcome.status))
        return outcome

    def _fetch_file(self, item: DataFile, final: Path) -> FileOutcome:
        url = source_url(*upstream_location(item.rel_path), self.mirror)
        part = final.with_name(final.name + PART_SUFFIX)
        start = part.stat().st_size if part.is_file() else 0
        self.emit(ProgressEvent(item.rel_path, "start", start, item.expected.size_bytes, "B"))
        total_received, resumed_any = 0, False
        for _ in range(2):  # a checksum mismatch earns one fresh download
            received, resumed = self.transfer.fetch(url, part, item.rel_path, item.expected.size_bytes)
            total_received += received
            resumed_any = resumed_any or resumed or (start > 0 and received == 0)
            if file_matches(part, item.expected):
                os.replace(part, final)
                return FileOutcome(item.rel_path, "resumed" if resumed_any else "downloaded", total_received)
            actual_sha, actual_size = sha256_file(part), part.stat().st_size
            part.unlink()
            self.emit(ProgressEvent(item.rel_path, "restart", 0, item.expected.size_bytes, "B"))
        raise FileFailure(f"{url}: " + _mismatch(item.expected, actual_sha, actual_size))

    def _merge_bbox(self, item: DataFile, final: Path) -> FileOutcome:
        assert item.scan is not None
        viewpoints = _included_viewpoints(self.dest, item.scan)
        staging = final.with_name(final.name + PART_SUFFIX)  # a folder of per-viewpoint files
        received_total = 0
        for _ in range(2):  # a checksum mismatch earns one fresh download of every viewpoint
            staging.mkdir(parents=True, exist_ok=True)
            have = {p.stem for p in staging.glob("*.json")}
            resumed = bool(have & set(viewpoints))
            self.emit(ProgressEvent(item.rel_path, "start", len(have), len(viewpoints), "viewpoints"))
            received_total += self._fetch_viewpoints(item, staging, [vp for vp in viewpoints if vp not in have])
            try:
                merged = merge_bbox(
                    {vp: _viewpoint_objects((staging / f"{vp}.json").read_bytes(), item.scan, vp) for vp in viewpoints}
                )
            except (OSError, ValueError) as exc:
                merged = f"unreadable per-viewpoint file ({exc})".encode()
            actual_sha = hashlib.sha256(merged).hexdigest()
            if actual_sha == item.expected.sha256 and len(merged) == item.expected.size_bytes:
                _replace_atomically(merged, final)
                shutil.rmtree(staging, ignore_errors=True)
                return FileOutcome(item.rel_path, "resumed" if resumed else "downloaded", received_total)
            shutil.rmtree(staging, ignore_errors=True)
            self.emit(ProgressEvent(item.rel_path, "restart", 0, len(viewpoints), "viewpoints"))
        where = source_url(*bbox_viewpoint_location(item.scan, "<viewpoint>"), self.mirror)
        raise FileFailure(f"merged from {where}: " + _mismatch(item.expected, actual_sha, len(merged)))

    def _fetch_viewpoints(self, item: DataFile, staging: Path, todo: list[str]) -> int:
        """Fetch per-viewpoint files into the staging folder in parallel; each lands whole or not at all."""
        assert item.scan is not None
        done = len(list(staging.glob("*.json")))
        total = done + len(todo)
        received = 0

        scan = item.scan

        def one(viewpoint: str) -> int:
            url = source_url(*bbox_viewpoint_location(scan, viewpoint), self.mirror)
            data = self.transfer.get_bytes(url)
            _replace_atomically(data, staging / f"{viewpoint}.json")
            return len(data)

        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            pending = {pool.submit(one, vp) for vp in todo}
            while pending:
                finished, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for future in finished:
                    if future.exception() is not None:
                        for other in pending:
                            other.cancel()
                        raise future.exception()  # type: ignore[misc]
                    received += future.result()
                    done += 1
                    self.emit(ProgressEvent(item.rel_path, "advance", done, total, "viewpoints"))
        return received


def _no_progress(event: ProgressEvent) -> None:
    return None


def download_data(
    dest: Path,
    *,
    only: Iterable[str] | None = None,
    scans: Iterable[str] | None = None,
    mirror: str | None = None,
    progress: ProgressCallback | None = None,
    retries: int = 2,
    workers: int = 8,
    timeout_s: float = 60.0,
    manifest: Mapping[str, FileChecksum] | None = None,
) -> DownloadReport:
    """Fetch (or resume, or skip when verified) the selected files into `dest`."""
    mirror = resolve_mirror(mirror)
    manifest = load_manifest() if manifest is None else manifest
    plan = plan_download(manifest, only, scans)
    dest = Path(dest).expanduser()
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(
            f"cannot create the data folder {dest} ({exc.strerror or exc}); choose another --dest"
        ) from None
    emit = progress or _no_progress
    client = httpx.Client(
        follow_redirects=True,
        timeout=httpx.Timeout(timeout_s, connect=min(timeout_s, 20.0)),
        # Identity encoding keeps byte ranges and sizes those of the published file.
        headers={"Accept-Encoding": "identity", "User-Agent": f"mapgpt-cli/{__version__}"},
        limits=httpx.Limits(max_connections=max(4, workers), max_keepalive_connections=max(4, workers)),
    )
    outcomes: list[FileOutcome] = []
    with client:
        downloader = _Downloader(dest, Transfer(client, emit, retries), mirror, emit, workers)
        for item in plan:
            try:
                outcomes.append(downloader.run(item))
            except OSError as exc:
                raise DataError(
                    f"cannot write {dest / item.rel_path} ({exc.strerror or exc}); check the space and permissions of {dest}"
                ) from None
    return DownloadReport(dest=dest, mirror=mirror, outcomes=tuple(outcomes))
