"""How much of what an agent can be shown a captions file describes, counted before a text run sends anything.

The views counted are those `mapgpt views caption --views needed` captions: at every included
viewpoint of the given scans, each distinct view (of the 36) through which a navigable candidate
is seen. A view counts as described when the file holds its `<scan>_<viewpoint>_<view_index>`
key, or a `<scan>_<viewpoint>` place caption for every candidate seen through it, which is the
order in which agent/observations.py looks a caption up. NavGPT counts directions instead
(`direction_coverage`): each of a viewpoint's 8 is described by a caption of one of its own views
(`--views navgpt`) or of a horizon view whose heading falls in it.
"""

from __future__ import annotations

from collections.abc import Container, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.captions import place_key, view_key
from mapgpt_cli.sim.geometry import ELEVATION_COUNT, HEADING_COUNT, NAVGPT_DIRECTION_COUNT, NAVGPT_VIEW_BASE
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import candidate_sets_for_scan


@dataclass(frozen=True)
class CaptionCoverage:
    """Of the views an agent can be shown on some scans, how many a captions file describes."""

    scans: int
    views: int  # (scan, viewpoint, view index) of every candidate view
    covered: int

    @property
    def missing(self) -> int:
        return self.views - self.covered

    @property
    def percent(self) -> float:
        return 100.0 * self.covered / self.views if self.views else 100.0

    def to_json(self) -> dict[str, Any]:
        return {"scans": self.scans, "views": self.views, "covered": self.covered}


def caption_coverage(data_dir: Path, scans: Iterable[str], captions: Container[str]) -> CaptionCoverage:
    """Count the candidate views of every viewpoint of `scans` and those `captions` (its keys) describes."""
    names = sorted(set(scans))
    views = covered = 0
    for scan in names:
        for viewpoint, candidates in candidate_sets_for_scan(load_scan(data_dir, scan)).items():
            shown: dict[int, list[str]] = {}
            for candidate in candidates:
                shown.setdefault(candidate.view_index, []).append(candidate.viewpoint)
            for view_index, places in shown.items():
                views += 1
                if view_key(scan, viewpoint, view_index) in captions or all(
                    place_key(scan, place) in captions for place in places
                ):
                    covered += 1
    return CaptionCoverage(scans=len(names), views=views, covered=covered)


def _direction_views(direction: int) -> list[int]:
    """NavGPT's views of a direction (36..59) and the horizon views (12..23) whose heading falls in it."""
    own = [NAVGPT_VIEW_BASE + row * NAVGPT_DIRECTION_COUNT + direction for row in range(ELEVATION_COUNT)]
    # The official binning of a heading h: int((h - 22.5) // 45) + 1 (agent/navgpt/observation.py).
    horizon = [
        HEADING_COUNT + s
        for s in range(HEADING_COUNT)
        if int((s * 360.0 / HEADING_COUNT - 22.5) // 45.0) + 1 == direction
    ]
    return own + horizon


def direction_coverage(data_dir: Path, scans: Iterable[str], captions: Container[str]) -> CaptionCoverage:
    """NavGPT's count: the 8 directions of every viewpoint, each described by one of its views' captions."""
    names = sorted(set(scans))
    views = covered = 0
    for scan in names:
        for viewpoint in load_scan(data_dir, scan).viewpoints:
            for direction in range(NAVGPT_DIRECTION_COUNT):
                views += 1
                covered += any(view_key(scan, viewpoint, ix) in captions for ix in _direction_views(direction))
    return CaptionCoverage(scans=len(names), views=views, covered=covered)
