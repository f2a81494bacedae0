"""Which views to render: the viewpoints of the chosen scans, their pose rotations, and per
viewpoint either the views an agent can be shown (its MapGPT candidates' views), all 36, or
NavGPT's 24 (8 directions at 45 degree steps, 3 elevations; indices 36..59, sim/geometry.py)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.sim.geometry import NAVGPT_VIEW_BASE, NAVGPT_VIEW_COUNT, VIEW_COUNT
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import candidate_sets_for_scan

VIEWS_NEEDED = "needed"
VIEWS_ALL = "all"
VIEWS_NAVGPT = "navgpt"
VIEW_MODES = (VIEWS_NEEDED, VIEWS_ALL, VIEWS_NAVGPT)
NAVGPT_VIEWS = tuple(range(NAVGPT_VIEW_BASE, NAVGPT_VIEW_BASE + NAVGPT_VIEW_COUNT))


@dataclass(frozen=True)
class ViewpointViews:
    """One viewpoint to render: its pose rotation (3x3, rows) and the view indices wanted."""

    scan: str
    viewpoint: str
    rotation: tuple[tuple[float, float, float], ...]
    view_indices: tuple[int, ...]

    def rotation_matrix(self) -> np.ndarray:
        return np.array(self.rotation, dtype=np.float64)


def scans_of_split(data_dir: Path, dataset: str, split: str) -> list[str]:
    """The scans of a split's episodes, in sorted order."""
    return sorted({episode.scan for episode in load_episodes(data_dir, dataset, split)})


def pose_rotations(data_dir: Path, scan: str) -> dict[str, tuple[tuple[float, float, float], ...]]:
    """Upper-left 3x3 of every included viewpoint's pose, read as float32 as the simulator does."""
    path = connectivity_file(data_dir, scan)
    records = read_json(path, "connectivity file")
    rotations = {}
    try:
        for record in records:
            if record["included"]:
                pose = np.asarray(record["pose"], dtype=np.float32).astype(np.float64).reshape(4, 4)
                rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in pose[:3, :3])
                rotations[str(record["image_id"])] = rows
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"connectivity file {path} is malformed ({type(exc).__name__}: {exc})") from None
    return rotations


def needed_views(data_dir: Path, scan: str) -> dict[str, tuple[int, ...]]:
    """Per included viewpoint, the sorted distinct views of its panoramic candidates (what an agent is shown)."""
    candidates = candidate_sets_for_scan(load_scan(data_dir, scan))
    return {vp: tuple(sorted({c.view_index for c in cands})) for vp, cands in candidates.items()}


def select_views(
    data_dir: Path, scans: Sequence[str], mode: str = VIEWS_NEEDED, viewpoints: Sequence[str] | None = None
) -> list[ViewpointViews]:
    """The viewpoints to render in the given scans (optionally only `viewpoints`), each with its views."""
    if mode not in VIEW_MODES:
        raise ConfigError(f"unknown --views {mode!r}; choose one of {', '.join(VIEW_MODES)}")
    wanted = set(viewpoints) if viewpoints else None
    result = []
    found: set[str] = set()
    for scan in scans:
        scan_graph = load_scan(data_dir, scan)  # unknown scan: one line naming the connectivity file
        rotations = pose_rotations(data_dir, scan)
        views = needed_views(data_dir, scan) if mode == VIEWS_NEEDED else None
        for vp in scan_graph.viewpoints:
            if wanted is not None and vp not in wanted:
                continue
            found.add(vp)
            if views is not None:
                indices = views[vp]
            else:
                indices = NAVGPT_VIEWS if mode == VIEWS_NAVGPT else tuple(range(VIEW_COUNT))
            if indices:
                result.append(ViewpointViews(scan, vp, rotations[vp], indices))
    if wanted is not None and wanted - found:
        missing = sorted(wanted - found)
        raise ConfigError(
            f"--viewpoints: {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''} "
            f"is not an included viewpoint of scan(s) {', '.join(scans)}"
        )
    return result


def resolve_scans(data_dir: Path, dataset: str, split: str | None, scans: Sequence[str] | None) -> list[str]:
    """The scans to render: those named (--scans), else those of a split's episodes (--dataset/--split)."""
    if scans and split:
        raise ConfigError("give either --scans or --split, not both")
    if scans:
        return list(dict.fromkeys(scans))
    if not split:
        raise ConfigError("choose the scans: --split S (with --dataset) or --scans A,B")
    return scans_of_split(data_dir, dataset, split)
