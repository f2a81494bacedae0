"""Where each data file comes from: groups, upstream repositories and URLs, mirrors, the download plan.

Upstream sources (default) and the layout a mirror must have (`--mirror BASE` or
$MAPGPT_DOWNLOAD_BASE): a mirror holds the two upstream repositories side by side,
`BASE/Matterport3DSimulator/<path>` and `BASE/REVERIE/<path>`, where R2R's files sit in
`Matterport3DSimulator/tasks/R2R/data/` as that repository's download script leaves them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from mapgpt_cli.data.checksums import FileChecksum
from mapgpt_cli.errors import ConfigError, DataError

MIRROR_ENV = "MAPGPT_DOWNLOAD_BASE"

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
_SCAN_GRAPH = re.compile(r"^connectivity/(?P<scan>[A-Za-z0-9]+)_connectivity\.json$")
_BBOX = re.compile(r"^REVERIE/bbox/(?P<scan>[A-Za-z0-9]+)\.json$")
_R2R = re.compile(r"^R2R/(?P<name>R2R_[a-z_]+\.json)$")
_REVERIE = re.compile(r"^REVERIE/(?P<name>REVERIE_[a-z_]+\.json)$")
_REVERIE_V2 = re.compile(r"^REVERIE/v2/(?P<name>REVERIE_[a-z_]+\.json)$")
_CONNECTIVITY_EXTRAS = ("connectivity/scans.txt", "connectivity/README.md")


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
