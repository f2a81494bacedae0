"""Fetch the public connectivity graphs and R2R / REVERIE annotations into a data folder.

Every file is checked against the sha256 manifest shipped in the package (checksums.json).
Transfers stream into `<file>.part` and continue with an HTTP Range request after an
interruption; verified files are renamed into place atomically and skipped on the next run.

Upstream sources (default) and the layout a mirror must have (`--mirror BASE` or
$MAPGPT_DOWNLOAD_BASE): a mirror holds the two upstream repositories side by side,
`BASE/Matterport3DSimulator/<path>` and `BASE/REVERIE/<path>`, where R2R's files sit in
`Matterport3DSimulator/tasks/R2R/data/` as that repository's download script leaves them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import httpx

from mapgpt_cli import __version__
from mapgpt_cli.errors import ConfigError, DataError

MIRROR_ENV = "MAPGPT_DOWNLOAD_BASE"
MANIFEST_NAME = "checksums.json"

MATTERPORT_REPO = "Matterport3DSimulator"
REVERIE_REPO = "REVERIE"
UPSTREAM_BASES = {
    MATTERPORT_REPO: "https://raw.githubusercontent.com/peteanderson80/Matterport3DSimulator/master",
    REVERIE_REPO: "https://raw.githubusercontent.com/YuankaiQi/REVERIE/master",
}
# The R2R release is not in the repository: its download script fetches these links.
R2R_RELEASE_URLS = {
    "R2R_train.json": "https://www.dropbox.com/s/hh5qec8o5urcztn/R2R_train.json?dl=1",
    "R2R_val_seen.json": "https://www.dropbox.com/s/8ye4gqce7v8yzdm/R2R_val_seen.json?dl=1",
    "R2R_val_unseen.json": "https://www.dropbox.com/s/p6hlckr70a07wka/R2R_val_unseen.json?dl=1",
    "R2R_test.json": "https://www.dropbox.com/s/w4pnbwqamwzdwd1/R2R_test.json?dl=1",
}
R2R_UPSTREAM_DIR = "tasks/R2R/data"
REVERIE_UPSTREAM_DIR = "tasks/REVERIE/data"
REVERIE_V2_UPSTREAM_DIR = "tasks/REVERIE/data_v2"
BBOX_UPSTREAM_DIR = "tasks/REVERIE/data/BBox"

GROUPS = ("connectivity", "r2r", "reverie", "reverie-v2", "bbox")
# Selecting a group also fetches what it cannot be used without: REVERIE scoring needs the
# object annotations, and merging those per scan needs the scan's viewpoints from its graph.
GROUP_NEEDS = {
    "connectivity": ("connectivity",),
    "r2r": ("r2r",),
    "reverie": ("reverie", "bbox", "connectivity"),
    "reverie-v2": ("reverie-v2", "bbox", "connectivity"),
    "bbox": ("bbox", "connectivity"),
}
PART_SUFFIX = ".part"

_SCAN_GRAPH = re.compile(r"^connectivity/(?P<scan>[A-Za-z0-9]+)_connectivity\.json$")
_BBOX = re.compile(r"^REVERIE/bbox/(?P<scan>[A-Za-z0-9]+)\.json$")
_R2R = re.compile(r"^R2R/(?P<name>R2R_[a-z_]+\.json)$")
_REVERIE = re.compile(r"^REVERIE/(?P<name>REVERIE_[a-z_]+\.json)$")
_REVERIE_V2 = re.compile(r"^REVERIE/v2/(?P<name>REVERIE_[a-z_]+\.json)$")
_CONNECTIVITY_EXTRAS = ("connectivity/scans.txt", "connectivity/README.md")


# -- manifest ------------------------------------------------------------------------


@dataclass(frozen=True)
class FileChecksum:
    """Expected content of one data file."""

    sha256: str
    size_bytes: int


def load_manifest(path: Path | None = None) -> dict[str, FileChecksum]:
    """Relative path -> expected checksum, from the packaged checksums.json (or `path`)."""
    try:
        if path is None:
            text = resources.files("mapgpt_cli.data").joinpath(MANIFEST_NAME).read_text(encoding="utf-8")
        else:
            text = Path(path).read_text(encoding="utf-8")
        files = json.loads(text)["files"]
        return {rel: FileChecksum(str(e["sha256"]), int(e["size"])) for rel, e in files.items()}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        where = path or f"mapgpt_cli/data/{MANIFEST_NAME}"
        raise DataError(
            f"checksum manifest {where} cannot be read ({type(exc).__name__}: {exc}); reinstall mapgpt-cli"
        ) from None


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_matches(path: Path, expected: FileChecksum) -> bool:
    """True when the file exists with the expected size and sha256."""
    try:
        if not path.is_file() or path.stat().st_size != expected.size_bytes:
            return False
        return sha256_file(path) == expected.sha256
    except OSError:
        return False


# -- where each file comes from ------------------------------------------------------


@dataclass(frozen=True)
class DataFile:
    """One file of the data folder: its group, its scan (if per scan) and its checksum."""

    rel_path: str
    group: str
    scan: str | None
    expected: FileChecksum


def classify(rel_path: str) -> tuple[str, str | None]:
    """(group, scan) of a relative path of the data layout; DataError if no source provides it."""
    if rel_path in _CONNECTIVITY_EXTRAS:
        return "connectivity", None
    for pattern, group in ((_SCAN_GRAPH, "connectivity"), (_BBOX, "bbox")):
        match = pattern.match(rel_path)
        if match:
            return group, match["scan"]
    for pattern, group in ((_R2R, "r2r"), (_REVERIE, "reverie"), (_REVERIE_V2, "reverie-v2")):
        if pattern.match(rel_path):
            return group, None
    raise DataError(f"{rel_path} is not a file of the R2R / REVERIE data layout; no download source is known for it")


def upstream_location(rel_path: str) -> tuple[str, str]:
    """(repository, path in it) of a downloaded file; merged bbox files have none."""
    group, _ = classify(rel_path)
    name = rel_path.rsplit("/", 1)[-1]
    if group == "connectivity":
        return MATTERPORT_REPO, rel_path
    if group == "r2r":
        return MATTERPORT_REPO, f"{R2R_UPSTREAM_DIR}/{name}"
    if group == "reverie":
        return REVERIE_REPO, f"{REVERIE_UPSTREAM_DIR}/{name}"
    if group == "reverie-v2":
        return REVERIE_REPO, f"{REVERIE_V2_UPSTREAM_DIR}/{name}"
    raise DataError(f"{rel_path} is merged from per-viewpoint files, not downloaded as one file")


def source_url(repo: str, path: str, mirror: str | None = None) -> str:
    """URL of a file of an upstream repository, at the mirror when one is given."""
    if mirror:
        return f"{mirror.rstrip('/')}/{repo}/{path}"
    if repo == MATTERPORT_REPO and path.startswith(R2R_UPSTREAM_DIR + "/"):
        return R2R_RELEASE_URLS[path.rsplit("/", 1)[-1]]
    return f"{UPSTREAM_BASES[repo]}/{path}"


def bbox_viewpoint_location(scan: str, viewpoint: str) -> tuple[str, str]:
    """Where REVERIE publishes the objects seen from one viewpoint."""
    return REVERIE_REPO, f"{BBOX_UPSTREAM_DIR}/{scan}_{viewpoint}.json"


def resolve_mirror(mirror: str | None) -> str | None:
    """The mirror base URL from the flag, else $MAPGPT_DOWNLOAD_BASE, else None (upstream)."""
    value = mirror if mirror is not None else os.environ.get(MIRROR_ENV) or None
    if value is None:
        return None
    if not re.match(r"^https?://[^/]+", value):
        source = "--mirror" if mirror is not None else f"${MIRROR_ENV}"
        raise ConfigError(f"{source} must be an http:// or https:// base URL, got {value!r}")
    return value.rstrip("/")


def parse_selection(text: str | None) -> tuple[str, ...] | None:
    """Split a comma-separated flag value; None or empty means no restriction."""
    if text is None:
        return None
    items = tuple(part.strip() for part in text.split(",") if part.strip())
    return items or None


def plan_download(
    manifest: Mapping[str, FileChecksum],
    only: Iterable[str] | None = None,
    scans: Iterable[str] | None = None,
) -> list[DataFile]:
    """The files to fetch for the selected groups and scans, graphs first (bbox merging reads them)."""
    selected: set[str] = set(GROUPS)
    if only is not None:
        only = tuple(only)
        unknown = [g for g in only if g not in GROUP_NEEDS]
        if unknown:
            raise ConfigError(f"unknown --only entry {unknown[0]!r}; choose from {', '.join(GROUPS)}")
        selected = {need for g in only for need in GROUP_NEEDS[g]}
    files = [DataFile(rel, *classify(rel), expected) for rel, expected in manifest.items()]
    if scans is not None:
        wanted = set(scans)
        known = {f.scan for f in files if f.scan}
        unknown_scans = sorted(wanted - known)
        if unknown_scans:
            raise ConfigError(
                f"unknown scan {unknown_scans[0]!r} in --scans; connectivity/scans.txt lists the 90 scans"
            )
        files = [f for f in files if f.scan is None or f.scan in wanted]
    order = {g: i for i, g in enumerate(GROUPS)}
    return sorted((f for f in files if f.group in selected), key=lambda f: (order[f.group], f.rel_path))


# -- progress and results ------------------------------------------------------------


@dataclass(frozen=True)
class ProgressEvent:
    """A step of one file's download, for a progress display; `unit` is "B" or "viewpoints"."""

    rel_path: str
    kind: Literal["start", "advance", "restart", "finish"]
    completed: int
    total: int | None
    unit: str
    status: str | None = None  # set on "finish": skipped, downloaded, resumed or failed


ProgressCallback = Callable[[ProgressEvent], None]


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


class _FileFailure(Exception):
    """This file cannot be fetched now; the others can still be tried."""


class _Interrupted(_FileFailure):
    """The transfer broke off after the retries; the partial file is kept for the next run."""


# -- transfer ------------------------------------------------------------------------

_RETRY_STATUS = {408, 425, 429, 500, 502, 503, 504}


def _network_error(url: str, exc: Exception) -> DataError:
    return DataError(
        f"cannot connect for {url} ({type(exc).__name__}: {exc}); check the network connection, "
        f"or pass --mirror URL (or set ${MIRROR_ENV}) to a reachable copy of the upstream files"
    )


def _http_failure(url: str, response: httpx.Response) -> _FileFailure:
    hint = (
        "the file may have moved upstream; pass --mirror URL (or set "
        f"${MIRROR_ENV}) to a copy laid out as BASE/{MATTERPORT_REPO}/... and BASE/{REVERIE_REPO}/..."
        if response.status_code in (403, 404, 410)
        else "the server failed; try again later"
    )
    return _FileFailure(f"{url} answered HTTP {response.status_code} {response.reason_phrase}; {hint}")


def _pause_before_retry(response: httpx.Response, attempt: int) -> None:
    """Honour a numeric Retry-After (capped), else wait a little longer after each refusal."""
    retry_after = response.headers.get("retry-after", "")
    time.sleep(min(float(retry_after), 30.0) if retry_after.isdigit() else min(attempt, 5))


def _content_range_start(response: httpx.Response) -> int | None:
    match = re.match(r"^\s*bytes\s+(\d+)-", response.headers.get("content-range", ""))
    return int(match.group(1)) if match else None


class _Transfer:
    """Streams URLs into files over one HTTP client, resuming `.part` files with Range."""

    def __init__(self, client: httpx.Client, emit: ProgressCallback, retries: int) -> None:
        self.client = client
        self.emit = emit
        self.retries = retries

    def fetch(self, url: str, part: Path, rel_path: str, size_bytes: int) -> tuple[int, bool]:
        """Complete `part` from `url`; returns (bytes received, whether it continued a partial file)."""
        received, resumed, attempts = 0, False, 0
        while True:
            offset = part.stat().st_size if part.is_file() else 0
            if offset > size_bytes:  # longer than the published file: it cannot be a prefix of it
                part.unlink()
                offset = 0
            if offset == size_bytes and size_bytes > 0:
                return received, resumed  # complete already; the checksum decides
            headers = {"Range": f"bytes={offset}-"} if offset else {}
            try:
                with self.client.stream("GET", url, headers=headers) as response:
                    if response.status_code == 416 and offset:
                        part.unlink()  # the server disowns our prefix: start over
                        self.emit(ProgressEvent(rel_path, "restart", 0, size_bytes, "B"))
                        continue
                    if response.status_code in _RETRY_STATUS and attempts < self.retries:
                        attempts += 1
                        _pause_before_retry(response, attempts)
                        continue
                    if response.status_code >= 400:
                        raise _http_failure(url, response)
                    appending = offset > 0 and response.status_code == 206 and _content_range_start(response) == offset
                    if offset and not appending:
                        # The server ignored the Range request: the body is the whole file again.
                        offset = 0
                        self.emit(ProgressEvent(rel_path, "restart", 0, size_bytes, "B"))
                    resumed = resumed or appending
                    with open(part, "ab" if appending else "wb") as handle:
                        for chunk in response.iter_bytes():  # unchunked: every received byte reaches the file
                            handle.write(chunk)
                            received += len(chunk)
                            offset += len(chunk)
                            self.emit(ProgressEvent(rel_path, "advance", offset, size_bytes, "B"))
                return received, resumed
            except (httpx.ConnectError, httpx.ConnectTimeout, httpx.UnsupportedProtocol) as exc:
                raise _network_error(url, exc) from None
            except httpx.TransportError as exc:
                attempts += 1
                if attempts > self.retries:
                    have = part.stat().st_size if part.is_file() else 0
                    raise _Interrupted(
                        f"transfer from {url} broke off after {have} of {size_bytes} bytes "
                        f"({type(exc).__name__}: {exc}); the partial file is kept: run the same command again to resume"
                    ) from None

    def get_bytes(self, url: str) -> bytes:
        """A small file in one piece, retrying transient failures."""
        attempts = 0
        while True:
            try:
                response = self.client.get(url)
                if response.status_code in _RETRY_STATUS and attempts < self.retries:
                    attempts += 1
                    _pause_before_retry(response, attempts)
                    continue
                if response.status_code >= 400:
                    raise _http_failure(url, response)
                return response.content
            except (httpx.ConnectError, httpx.ConnectTimeout, httpx.UnsupportedProtocol) as exc:
                raise _network_error(url, exc) from None
            except httpx.TransportError as exc:
                attempts += 1
                if attempts > self.retries:
                    raise _Interrupted(f"transfer from {url} failed ({type(exc).__name__}: {exc})") from None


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
        raise _FileFailure(f"needs {graph_path.relative_to(dest)}, which is missing (it failed to download)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _FileFailure(
            f"cannot read the viewpoints of scan {scan} from {graph_path} ({type(exc).__name__})"
        ) from None


def _viewpoint_objects(raw: bytes, scan: str, viewpoint: str) -> dict:
    """The objects of one per-viewpoint file `{viewpoint: {objId: {...}}}`."""
    content = json.loads(raw)
    if not isinstance(content, dict) or len(content) != 1:
        raise ValueError("expected one viewpoint key")
    ((key, objects),) = content.items()
    if key not in (viewpoint, f"{scan}_{viewpoint}") or not isinstance(objects, dict):
        raise ValueError(f"unexpected key {key!r}")
    return objects


def merge_bbox(per_viewpoint: Mapping[str, dict]) -> bytes:
    """The merged per-scan object file, serialised exactly as the reference data folder has it."""
    return json.dumps(dict(per_viewpoint), sort_keys=True, separators=(",", ":")).encode("utf-8")


class _Downloader:
    def __init__(
        self, dest: Path, transfer: _Transfer, mirror: str | None, emit: ProgressCallback, workers: int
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
        except _FileFailure as exc:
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
        raise _FileFailure(f"{url}: " + _mismatch(item.expected, actual_sha, actual_size))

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
        raise _FileFailure(f"merged from {where}: " + _mismatch(item.expected, actual_sha, len(merged)))

    def _fetch_viewpoints(self, item: DataFile, staging: Path, todo: list[str]) -> int:
        """Fetch per-viewpoint files into the staging folder in parallel; each lands whole or not at all."""
        assert item.scan is not None
        done = len(list(staging.glob("*.json")))
        total = done + len(todo)
        received = 0

        def one(viewpoint: str) -> int:
            url = source_url(*bbox_viewpoint_location(item.scan, viewpoint), self.mirror)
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
        downloader = _Downloader(dest, _Transfer(client, emit, retries), mirror, emit, workers)
        for item in plan:
            try:
                outcomes.append(downloader.run(item))
            except OSError as exc:
                raise DataError(
                    f"cannot write {dest / item.rel_path} ({exc.strerror or exc}); check the space and permissions of {dest}"
                ) from None
    return DownloadReport(dest=dest, mirror=mirror, outcomes=tuple(outcomes))
