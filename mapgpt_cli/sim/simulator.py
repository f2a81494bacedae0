"""A pure-Python stand-in for the Matterport3D Simulator in its restricted, rendering-free use.

`navigable_locations` is the simulator's navigableLocations for one pose; `panorama_candidates`
is MapGPT's / DUET's `make_candidate` (the 36-view sweep that picks, per neighbour, the view
closest to it); `Simulator` walks one agent along the graph. Results are cached per scan and
viewpoint; the sweep over 36 views is a handful of numpy array operations per viewpoint.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mapgpt_cli.data.objects import objects_in_view
from mapgpt_cli.errors import TrajectoryError
from mapgpt_cli.sim.geometry import (
    ELEVATION_COUNT,
    ELEVATION_INCREMENT_RAD,
    HEADING_COUNT,
    VIEW_COUNT,
    VIEW_DIR_X,
    VIEW_DIR_Y,
    EdgeGeometry,
    Pose,
    angular_distance,
    camera_horizon_dirs,
    direction_phrase,
    edge_geometry,
    relative_headings,
    set_pose,
    turned_pose,
    view_elevation,
    view_heading,
)
from mapgpt_cli.sim.scan import Scan

__all__ = [
    "AgentState",
    "Candidate",
    "CandidateRow",
    "NavigableLocation",
    "Simulator",
    "candidate_rows",
    "candidate_sets_for_scan",
    "clear_caches",
    "direction_phrase",
    "navigable_locations",
    "panorama_candidates",
]

ROW_ELEVATIONS_RAD = np.array([(row - 1) * ELEVATION_INCREMENT_RAD for row in range(ELEVATION_COUNT)])


@dataclass(frozen=True)
class NavigableLocation:
    """One entry of the simulator's navigableLocations (entry 0 is the agent's own viewpoint)."""

    viewpoint: str
    rel_heading_rad: float
    rel_elevation_rad: float
    rel_distance: float  # metres, float32 as the simulator computes it
    position: tuple[float, float, float]  # float32 camera position, as the simulator reports it


@dataclass(frozen=True)
class Candidate:
    """One panoramic candidate: a neighbour and the view (of 36) that looks most directly at it."""

    viewpoint: str
    view_index: int  # 0..35, chosen view
    heading_rad: float  # absolute heading of the chosen VIEW (multiple of pi/6)
    elevation_rad: float  # absolute elevation of the chosen view (-pi/6, 0, pi/6)
    rel_heading_rad: float  # neighbour's heading seen from here ("normalized_heading")
    rel_elevation_rad: float  # neighbour's elevation seen from here ("normalized_elevation")
    angular_distance_rad: float  # angle between the chosen view's centre and the neighbour
    distance_m: float  # euclidean metres to the neighbour (float64 positions)
    position: tuple[float, float, float]  # float32 camera position, as the simulator reports it


@dataclass(frozen=True)
class AgentState:
    scan: str
    viewpoint: str
    heading_rad: float
    elevation_rad: float
    view_index: int


# -- per-scan caches ------------------------------------------------------------------------
@dataclass
class _ScanCache:
    geometry: dict[int, EdgeGeometry] = field(default_factory=dict)
    candidates: dict[int, list[Candidate]] = field(default_factory=dict)
    complete: bool = False  # every viewpoint's candidates are in `candidates`


_CACHES: dict[int, _ScanCache] = {}


def _cache(scan: Scan) -> _ScanCache:
    # Scan is an unhashable (mutable) dataclass, so key on identity and drop the entry with the scan.
    key = id(scan)
    cache = _CACHES.get(key)
    if cache is None:
        cache = _CACHES[key] = _ScanCache()
        weakref.finalize(scan, _CACHES.pop, key, None)
    return cache


def clear_caches() -> None:
    """Forget every cached sweep (benchmarks use it to time cold builds)."""
    _CACHES.clear()


def _geometry(scan: Scan, index: int) -> EdgeGeometry:
    cache = _cache(scan)
    geom = cache.geometry.get(index)
    if geom is None:
        neighbours = scan.neighbour_ids[index]
        origins = np.repeat(scan.positions_f32[index : index + 1], len(neighbours), axis=0)
        geom = cache.geometry[index] = edge_geometry(origins, scan.positions_f32[neighbours])
    return geom


def _position_f32(scan: Scan, index: int) -> tuple[float, float, float]:
    x, y, z = scan.positions_f32[index]
    return (float(x), float(y), float(z))


# -- the simulator's navigableLocations -------------------------------------------------------
def navigable_locations(
    scan: Scan, viewpoint: str, heading_rad: float, elevation_rad: float
) -> list[NavigableLocation]:
    """What the simulator lists for a camera pose (already normalised): self first, then visible
    neighbours sorted by angular distance from the view centre."""
    index = scan.idx(viewpoint)
    here = NavigableLocation(viewpoint, 0.0, 0.0, 0.0, _position_f32(scan, index))
    neighbours = scan.neighbour_ids[index]
    if not neighbours:
        return [here]
    geom = _geometry(scan, index)
    dir_x, dir_y = camera_horizon_dirs([heading_rad])
    visible, rel_heading = relative_headings(geom, dir_x, dir_y)
    visible, rel_heading = visible[0], rel_heading[0]
    rel_elevation = geom.base_elevation_rad - elevation_rad
    keys = angular_distance(rel_heading, rel_elevation)
    shown = np.flatnonzero(visible)
    # Stable sort: ties keep connectivity order, as the simulator's insertion sort does.
    shown = shown[np.argsort(keys[shown], kind="stable")]
    result = [here]
    for j in shown.tolist():
        target = neighbours[j]
        result.append(
            NavigableLocation(
                viewpoint=scan.viewpoints[target],
                rel_heading_rad=float(rel_heading[j]),
                rel_elevation_rad=float(rel_elevation[j]),
                rel_distance=float(geom.distance[j]),
                position=_position_f32(scan, target),
            )
        )
    return result


# -- the 36-view panorama sweep ----------------------------------------------------------------
@dataclass(frozen=True)
class _Sweep:
    """Per edge: the view nearest to the neighbour and the view where the sweep first meets it."""

    rel_heading: np.ndarray  # (12, edges)
    rel_elevation: np.ndarray  # (3, edges), relative to each row's elevation
    distance: np.ndarray  # (36, edges) angular distance, inf where not visible
    best_view: np.ndarray  # (edges,) -1 when no view sees the neighbour
    first_view: np.ndarray  # (edges,)


def _sweep(geom: EdgeGeometry) -> _Sweep:
    visible, rel_heading = relative_headings(geom, VIEW_DIR_X, VIEW_DIR_Y)
    rel_elevation = geom.base_elevation_rad[None, :] - ROW_ELEVATIONS_RAD[:, None]
    # view = 12 * row + step: stack rows so axis 0 runs over view indices 0..35.
    dist = angular_distance(rel_heading[None, :, :], rel_elevation[:, None, :]).reshape(VIEW_COUNT, -1)
    seen = np.tile(visible, (ELEVATION_COUNT, 1))
    dist = np.where(seen, dist, np.inf)
    # argmin keeps the first of equal minima, as MapGPT replaces only on a strictly smaller distance.
    best = np.argmin(dist, axis=0)
    ever = seen.any(axis=0)
    best = np.where(ever, best, -1)
    first = np.argmax(seen, axis=0)
    return _Sweep(rel_heading, rel_elevation, dist, best, first)


def _candidates_from_sweep(scan: Scan, index: int, sweep: _Sweep, cols: np.ndarray) -> list[Candidate]:
    """Candidates of one viewpoint from the sweep columns of its edges (connectivity order)."""
    neighbours = scan.neighbour_ids[index]
    origin = scan.positions[index]
    order = []
    for j, col in enumerate(cols.tolist()):
        if sweep.best_view[col] < 0:
            continue  # never inside any view's field of view (straight above): the sweep cannot meet it
        first = int(sweep.first_view[col])
        order.append((first, float(sweep.distance[first, col]), j, col))
    # MapGPT's dict keeps the order in which the sweep first meets each neighbour; within one
    # view the simulator lists neighbours by angular distance.
    order.sort()
    result = []
    for _, _, j, col in order:
        view = int(sweep.best_view[col])
        step, row = view % HEADING_COUNT, view // HEADING_COUNT
        heading, elevation = view_heading(view), view_elevation(view)
        target = neighbours[j]
        result.append(
            Candidate(
                viewpoint=scan.viewpoints[target],
                view_index=view,
                heading_rad=heading,
                elevation_rad=elevation,
                rel_heading_rad=heading + float(sweep.rel_heading[step, col]),
                rel_elevation_rad=elevation + float(sweep.rel_elevation[row, col]),
                angular_distance_rad=float(sweep.distance[view, col]),
                distance_m=float(np.linalg.norm(scan.positions[target] - origin)),
                position=_position_f32(scan, target),
            )
        )
    return result


def panorama_candidates(scan: Scan, viewpoint: str) -> list[Candidate]:
    """MapGPT's candidates at a viewpoint (independent of the agent's heading); cached."""
    index = scan.idx(viewpoint)
    cache = _cache(scan)
    found = cache.candidates.get(index)
    if found is None:
        geom = _geometry(scan, index)
        found = cache.candidates[index] = _candidates_from_sweep(
            scan, index, _sweep(geom), np.arange(len(scan.neighbour_ids[index]))
        )
    return list(found)


def candidate_sets_for_scan(scan: Scan) -> dict[str, list[Candidate]]:
    """Candidates of every included viewpoint of a scan, from one sweep over all its edges."""
    cache = _cache(scan)
    if not cache.complete:
        sources = [i for i, nbrs in enumerate(scan.neighbour_ids) for _ in nbrs]
        targets = [j for nbrs in scan.neighbour_ids for j in nbrs]
        sweep = _sweep(edge_geometry(scan.positions_f32[sources], scan.positions_f32[targets])) if targets else None
        start = 0
        for index, nbrs in enumerate(scan.neighbour_ids):
            cols = np.arange(start, start + len(nbrs))
            start += len(nbrs)
            if index not in cache.candidates:
                cache.candidates[index] = _candidates_from_sweep(scan, index, sweep, cols) if sweep is not None else []
        cache.complete = True
    return {scan.viewpoints[i]: list(cache.candidates[i]) for i in range(len(scan.viewpoints))}


# -- one agent --------------------------------------------------------------------------------
class Simulator:
    """One episode's agent on one scan (discretised views by default, as MapGPT runs it)."""

    def __init__(
        self, scan: Scan, viewpoint: str, heading_rad: float, elevation_rad: float = 0.0, *, discretized: bool = True
    ) -> None:
        scan.idx(viewpoint)  # unknown viewpoint -> DataError
        self._scan = scan
        self._discretized = discretized
        self._viewpoint = viewpoint
        self._pose = set_pose(heading_rad, elevation_rad, discretized)
        self._navigable: list[NavigableLocation] | None = None
        self._trajectory: list[tuple[str, float, float]] = [self._entry()]

    def _entry(self) -> tuple[str, float, float]:
        return (self._viewpoint, self._pose.heading_rad, self._pose.elevation_rad)

    def _go(self, viewpoint: str, pose: Pose) -> None:
        self._viewpoint, self._pose, self._navigable = viewpoint, pose, None
        self._trajectory.append(self._entry())

    @property
    def scan(self) -> Scan:
        return self._scan

    @property
    def state(self) -> AgentState:
        pose = self._pose
        return AgentState(self._scan.scan_id, self._viewpoint, pose.heading_rad, pose.elevation_rad, pose.view_index)

    @property
    def navigable(self) -> list[NavigableLocation]:
        """The simulator's navigableLocations for the current pose (index 0 = here)."""
        if self._navigable is None:
            self._navigable = navigable_locations(
                self._scan, self._viewpoint, self._pose.heading_rad, self._pose.elevation_rad
            )
        return list(self._navigable)

    @property
    def trajectory(self) -> list[tuple[str, float, float]]:
        """(viewpoint, heading, elevation) from the start: one entry per move_to / make_action."""
        return list(self._trajectory)

    def candidates(self) -> list[Candidate]:
        return panorama_candidates(self._scan, self._viewpoint)

    def move_to(self, viewpoint: str) -> None:
        """Walk to an adjacent candidate; the agent then faces that candidate's view at the horizon."""
        for cand in self.candidates():
            if cand.viewpoint == viewpoint:
                self._go(viewpoint, set_pose(cand.heading_rad, 0.0, self._discretized))
                return
        raise TrajectoryError(
            f"viewpoint {viewpoint} is not a navigable candidate of viewpoint {self._viewpoint} "
            f"in scan {self._scan.scan_id}"
        )

    def make_action(self, index: int, heading_delta: float, elevation_delta: float) -> AgentState:
        """The simulator's makeAction: move to navigable[index], then turn from the previous pose."""
        navigable = self.navigable
        if not 0 <= index < len(navigable):
            raise TrajectoryError(
                f"action index {index} is out of range: viewpoint {self._viewpoint} lists "
                f"{len(navigable)} navigable locations in its current view"
            )
        self._go(navigable[index].viewpoint, turned_pose(self._pose, heading_delta, elevation_delta, self._discretized))
        return self.state


# -- what `mapgpt graph candidates` prints ----------------------------------------------------
@dataclass(frozen=True)
class CandidateRow:
    """A candidate as an agent facing a given heading is told about it."""

    candidate: Candidate
    direction: str  # MapGPT's action concept, e.g. "turn left" (without the trailing " to")
    objects: tuple[str, ...]  # REVERIE objects annotated in that view, most salient first


def candidate_rows(
    scan: Scan, viewpoint: str, heading_rad: float = 0.0, data_dir: Path | str | None = None
) -> list[CandidateRow]:
    """Candidates seen from a viewpoint by an agent facing `heading_rad` (discretised)."""
    agent = set_pose(heading_rad, 0.0, discretized=True)
    rows = []
    for cand in panorama_candidates(scan, viewpoint):
        phrase = direction_phrase(cand.heading_rad, agent.heading_rad, cand.elevation_rad)
        objects = objects_in_view(data_dir, scan.scan_id, viewpoint, cand.view_index) if data_dir is not None else []
        rows.append(CandidateRow(cand, phrase.removesuffix(" to"), tuple(objects)))
    return rows
