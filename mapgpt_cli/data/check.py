"""What a data folder holds: annotation files per dataset and split, graphs and object files per scan.

`check_data` parses every file once (well under a second on the full data) so a corrupt or
truncated file is named here instead of failing a run half-way.

A folder is OK when nothing it holds is broken: every annotation file present parses, the
scans it references have a connectivity graph (and, for REVERIE, an object file), and at
least one annotation file is present. Absent splits are listed but are not problems, since
`mapgpt data download --only ...` may fetch a subset; `strict=True` also requires every file
of the published layout and its published checksum.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.checksums import PART_SUFFIX, FileChecksum, load_manifest
from mapgpt_cli.data.episodes import BASE_SPLITS, DATASETS, split_file
from mapgpt_cli.data.paths import bbox_file, connectivity_file
from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.scan import parse_connectivity

# The splits of the published layout (the original REVERIE release has no train file).
# Other splits (such as the packaged demo house's `demo`) are listed only when present.
PUBLISHED_SPLITS = {
    "r2r": ("train", "val_seen", "val_unseen", "test"),
    "reverie": ("val_seen", "val_unseen", "test"),
    "reverie-v2": ("train", "val_seen", "val_unseen", "test"),
}


@dataclass(frozen=True)
class Finding:
    """A problem or warning about one file (path relative to the data folder)."""

    path: str
    message: str


@dataclass(frozen=True)
class SplitReport:
    dataset: str
    split: str
    path: str
    present: bool
    paths: int = 0  # annotated trajectories (records of the file)
    instructions: int = 0
    scans: tuple[str, ...] = ()
    missing_graphs: tuple[str, ...] = ()  # referenced scans without a connectivity file
    missing_bbox: tuple[str, ...] = ()  # REVERIE: referenced scans without an object file
    readable: bool = True


@dataclass(frozen=True)
class ScanReport:
    listed: tuple[str, ...]  # connectivity/scans.txt (empty when absent)
    graphs: tuple[str, ...]  # scans with a readable connectivity graph
    bbox: tuple[str, ...]  # scans with a readable REVERIE object file
    missing_graphs: tuple[str, ...]  # listed in scans.txt, no graph file
    missing_bbox: tuple[str, ...]  # listed in scans.txt, no object file


@dataclass(frozen=True)
class DataReport:
    data_dir: Path
    splits: tuple[SplitReport, ...]
    scans: ScanReport
    problems: tuple[Finding, ...]
    warnings: tuple[Finding, ...]
    strict: bool = False

    @property
    def ok(self) -> bool:
        return not self.problems

    def split(self, dataset: str, split: str) -> SplitReport:
        for report in self.splits:
            if (report.dataset, report.split) == (dataset, split):
                return report
        raise KeyError((dataset, split))

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["data_dir"] = str(self.data_dir)
        data["ok"] = self.ok
        return data


class _Reader:
    """Reads each file once, remembering problems and, for the manifest check, its sha256."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir
        self.problems: list[Finding] = []
        self.digests: dict[str, tuple[str, int]] = {}

    def rel(self, path: Path) -> str:
        return path.relative_to(self.data_dir).as_posix()

    def json(self, path: Path) -> Any | None:
        """Parsed content, or None (with a problem recorded) when unreadable or corrupt."""
        rel = self.rel(path)
        try:
            raw = path.read_bytes()
        except OSError as exc:
            self.problems.append(Finding(rel, f"cannot be read ({exc.strerror or exc})"))
            return None
        self.digests[rel] = (hashlib.sha256(raw).hexdigest(), len(raw))
        try:
            return json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            where = (
                f" (line {exc.lineno}, column {exc.colno}: {exc.msg})" if isinstance(exc, json.JSONDecodeError) else ""
            )
            self.problems.append(
                Finding(rel, f"is not valid JSON{where}; it may be truncated: run `mapgpt data download` to replace it")
            )
            return None

    def text(self, path: Path) -> str | None:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            self.problems.append(Finding(self.rel(path), f"cannot be read ({exc.strerror or exc})"))
            return None
        self.digests[self.rel(path)] = (hashlib.sha256(raw).hexdigest(), len(raw))
        return raw.decode("utf-8", errors="replace")


def _scans_on_disk(data_dir: Path) -> tuple[list[str], list[str]]:
    graphs = sorted(
        p.name[: -len("_connectivity.json")] for p in (data_dir / "connectivity").glob("*_connectivity.json")
    )
    boxes = sorted(p.stem for p in (data_dir / "REVERIE" / "bbox").glob("*.json"))
    return graphs, boxes


def _check_graph(scan: str, records: Any, source: str) -> None:
    if not isinstance(records, list) or not records:
        raise DataError("must hold a non-empty JSON list of viewpoints")
    parse_connectivity(scan, records, source=source)


def _check_bbox(scan: str, content: Any, source: str) -> None:
    if not isinstance(content, dict) or not all(isinstance(v, dict) for v in content.values()):
        raise DataError("must map each viewpoint to a JSON object of objects")


def _readable_scans(
    reader: _Reader, scans: list[str], path_of: Callable[[str], Path], check: Callable[[str, Any, str], None]
) -> list[str]:
    """The scans whose file parses and passes `check` (which raises DataError); the others become problems."""
    readable = []
    for scan in scans:
        path = path_of(scan)
        content = reader.json(path)
        if content is None:
            continue
        try:
            check(scan, content, reader.rel(path))
        except DataError as exc:
            reader.problems.append(Finding(reader.rel(path), str(exc)))
            continue
        readable.append(scan)
    return readable


def _some_scans(scans: Sequence[str], which: str) -> str:
    """How many scans `which` (e.g. "listed in scans.txt") and the first five (`...` when there are more)."""
    more = " ..." if len(scans) > 5 else ""
    return f"{len(scans)} scan(s) {which}: {', '.join(scans[:5])}{more}"


def _check_split(
    reader: _Reader, data_dir: Path, dataset: str, split: str, graphs: set[str], boxes: set[str]
) -> SplitReport | None:
    path = split_file(data_dir, dataset, split)
    rel = reader.rel(path)
    if not path.is_file():
        published = split in PUBLISHED_SPLITS.get(dataset, ())
        return SplitReport(dataset, split, rel, present=False) if published else None
    records = reader.json(path)
    if records is None:
        return SplitReport(dataset, split, rel, present=True, readable=False)
    try:
        if not isinstance(records, list):
            raise TypeError("the file must hold a JSON list of episodes")
        scans = {str(r["scan"]) for r in records}
        instructions = sum(len(r["instructions"]) for r in records)
    except (KeyError, TypeError) as exc:
        detail = f"a record lacks {exc}" if isinstance(exc, KeyError) else str(exc)
        reader.problems.append(Finding(rel, f"is not an episode file ({detail})"))
        return SplitReport(dataset, split, rel, present=True, readable=False)
    missing_graphs = tuple(sorted(scans - graphs))
    missing_bbox = tuple(sorted(scans - boxes)) if dataset != "r2r" else ()
    if missing_graphs:
        what = _some_scans(missing_graphs, "without a readable connectivity graph")
        reader.problems.append(Finding(rel, f"references {what}"))
    if missing_bbox:
        what = _some_scans(missing_bbox, "without a readable object file in REVERIE/bbox/")
        reader.problems.append(Finding(rel, f"references {what}"))
    return SplitReport(
        dataset,
        split,
        rel,
        present=True,
        paths=len(records),
        instructions=instructions,
        scans=tuple(sorted(scans)),
        missing_graphs=missing_graphs,
        missing_bbox=missing_bbox,
    )


def _manifest_findings(
    reader: _Reader, data_dir: Path, manifest: dict[str, FileChecksum], strict: bool
) -> tuple[list[Finding], list[Finding]]:
    problems: list[Finding] = []
    warnings: list[Finding] = []
    for rel, expected in sorted(manifest.items()):
        seen = reader.digests.get(rel)
        if seen is None and (data_dir / rel).is_file():
            raw = (data_dir / rel).read_bytes()
            seen = (hashlib.sha256(raw).hexdigest(), len(raw))
        if seen is None:
            if strict:
                problems.append(Finding(rel, "is missing; run `mapgpt data download` to fetch it"))
            continue
        if seen != (expected.sha256, expected.size_bytes):
            finding = Finding(rel, f"differs from the published release (sha256 {seen[0][:12]}..., {seen[1]} bytes)")
            (problems if strict else warnings).append(finding)
    return problems, warnings


def check_data(data_dir: Path, *, strict: bool = False, manifest: dict[str, FileChecksum] | None = None) -> DataReport:
    """Inventory and integrity of a data folder (see the module docstring for what counts as a problem)."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DataError(f"data folder {data_dir} does not exist; run `mapgpt data download` or point --data-dir at it")
    reader = _Reader(data_dir)
    warnings: list[Finding] = []

    graph_files, bbox_files = _scans_on_disk(data_dir)
    graphs = _readable_scans(reader, graph_files, lambda scan: connectivity_file(data_dir, scan), _check_graph)
    boxes = _readable_scans(reader, bbox_files, lambda scan: bbox_file(data_dir, scan), _check_bbox)
    listed: list[str] = []
    scans_txt = data_dir / "connectivity" / "scans.txt"
    if scans_txt.is_file():
        text = reader.text(scans_txt)
        listed = [line.strip() for line in (text or "").splitlines() if line.strip()]
    else:
        warnings.append(Finding("connectivity/scans.txt", "is missing (the list of the 90 scans)"))
    if not graph_files:
        reader.problems.append(
            Finding(
                "connectivity",
                "holds no <scan>_connectivity.json graph; run `mapgpt data download --only connectivity`",
            )
        )
    missing_graphs = tuple(s for s in listed if s not in set(graph_files))
    missing_bbox = tuple(s for s in listed if s not in set(bbox_files))
    if missing_graphs:
        # Only the scans that present splits reference are needed (checked per split below).
        what = _some_scans(missing_graphs, "listed in scans.txt")
        warnings.append(Finding("connectivity", f"lacks the graphs of {what}"))

    splits: list[SplitReport] = []
    for dataset in DATASETS:
        for split in BASE_SPLITS:
            report = _check_split(reader, data_dir, dataset, split, set(graphs), set(boxes))
            if report is not None:
                splits.append(report)
    if not any(s.present for s in splits):
        reader.problems.append(Finding(".", "holds no R2R or REVERIE annotation file; run `mapgpt data download`"))

    for part in sorted(data_dir.rglob(f"*{PART_SUFFIX}")):
        warnings.append(
            Finding(reader.rel(part), "is an interrupted download; run `mapgpt data download` to finish it")
        )
    manifest_problems, manifest_warnings = _manifest_findings(
        reader, data_dir, load_manifest() if manifest is None else manifest, strict
    )

    return DataReport(
        data_dir=data_dir,
        splits=tuple(splits),
        scans=ScanReport(tuple(listed), tuple(graphs), tuple(boxes), missing_graphs, missing_bbox),
        problems=tuple(reader.problems + manifest_problems),
        warnings=tuple(warnings + manifest_warnings),
        strict=strict,
    )
