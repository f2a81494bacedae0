"""MapGPT's online topological map: the places an agent has observed, numbered as it saw them.

Place 0 is the start; at each step the candidates not seen before get the next ids in
candidate order. A visited place keeps the candidate list it had on its first visit (its
observed edges). Pure data: callers pass in positions and observations, nothing is read here.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

Position = tuple[float, float, float]


@dataclass(frozen=True)
class Sighting:
    """One candidate seen from the current place: where it is and what it looked like."""

    viewpoint: str
    position: Position
    observation: Any = None  # whatever the caller stores per place (agent.observations.PlaceObservation)


@dataclass(frozen=True)
class PlaceCoordinates:
    """A place's position in metres in the start frame: x to the right of the start heading, y ahead, z up."""

    place_id: int
    x_m: float
    y_m: float
    z_m: float


class TopologicalMap:
    """Places in order of first observation, observed edges, trajectory and visited set."""

    def __init__(self, start_viewpoint: str, start_position: Position, start_heading_rad: float = 0.0) -> None:
        self._viewpoints: list[str] = []
        self._ids: dict[str, int] = {}
        self._positions: list[Position] = []
        self._observations: list[Any] = []
        self._last_seen_step: list[int] = []
        self._adjacency: dict[str, list[str]] = {}  # visited viewpoint -> candidates at first visit
        self._trajectory: list[str] = []
        self._current_candidates: list[str] = []
        self._step = -1
        self._start_heading_rad = float(start_heading_rad)
        self._add_place(start_viewpoint, start_position, None)
        self._start = start_viewpoint

    # -- building -----------------------------------------------------------------
    def _add_place(self, viewpoint: str, position: Position, observation: Any) -> int:
        place_id = len(self._viewpoints)
        self._viewpoints.append(viewpoint)
        self._ids[viewpoint] = place_id
        self._positions.append(tuple(float(v) for v in position))  # type: ignore[arg-type]
        self._observations.append(observation)
        self._last_seen_step.append(self._step)
        return place_id

    def observe_step(self, viewpoint: str, sightings: Sequence[Sighting]) -> None:
        """Record standing at `viewpoint` (appended to the trajectory) and seeing `sightings`.

        `viewpoint` must already be a place (the start, or a candidate seen earlier).
        """
        if viewpoint not in self._ids:
            raise ValueError(f"viewpoint {viewpoint} was never observed, so the agent cannot stand there")
        self._step += 1
        self._trajectory.append(viewpoint)
        for sighting in sightings:
            if sighting.viewpoint in self._ids:
                place_id = self._ids[sighting.viewpoint]
                # The latest view of a place replaces the older one, as the official prompt manager does.
                if sighting.observation is not None:
                    self._observations[place_id] = sighting.observation
                self._last_seen_step[place_id] = self._step
            else:
                self._add_place(sighting.viewpoint, sighting.position, sighting.observation)
        self._current_candidates = [s.viewpoint for s in sightings]
        self._adjacency.setdefault(viewpoint, list(self._current_candidates))

    # -- lookups ------------------------------------------------------------------
    @property
    def start_viewpoint(self) -> str:
        return self._start

    @property
    def current_viewpoint(self) -> str:
        return self._trajectory[-1] if self._trajectory else self._start

    @property
    def viewpoints(self) -> list[str]:
        """Viewpoint of every place, indexed by place id."""
        return list(self._viewpoints)

    def __len__(self) -> int:
        return len(self._viewpoints)

    def __contains__(self, viewpoint: object) -> bool:
        return viewpoint in self._ids

    def place_id(self, viewpoint: str) -> int:
        try:
            return self._ids[viewpoint]
        except KeyError:
            raise KeyError(f"viewpoint {viewpoint} is not on the map") from None

    def viewpoint_of(self, place_id: int) -> str:
        return self._viewpoints[place_id]

    def position(self, place_id: int) -> Position:
        return self._positions[place_id]

    def observation(self, place_id: int) -> Any:
        """The latest observation stored for a place (None for the start until it is seen as a candidate)."""
        return self._observations[place_id]

    def last_seen_step(self, place_id: int) -> int:
        """The last step at which the place was a candidate (-1 for a start never seen since)."""
        return self._last_seen_step[place_id]

    @property
    def trajectory(self) -> list[str]:
        return list(self._trajectory)

    @property
    def trajectory_ids(self) -> list[int]:
        return [self._ids[vp] for vp in self._trajectory]

    @property
    def visited(self) -> set[str]:
        return set(self._trajectory)

    @property
    def current_candidates(self) -> list[str]:
        return list(self._current_candidates)

    def observed_neighbours(self, viewpoint: str) -> list[str]:
        """Candidates seen from a visited place on its first visit, in candidate order."""
        return list(self._adjacency.get(viewpoint, ()))

    @property
    def edges(self) -> set[frozenset[str]]:
        """Observed edges, undirected: one visited endpoint at least."""
        return {frozenset((a, b)) for a, nbrs in self._adjacency.items() for b in nbrs}

    def explored_ids(self) -> list[int]:
        """Visited places, each once, in order of first visit."""
        seen: dict[int, None] = {}
        for vp in self._trajectory:
            seen.setdefault(self._ids[vp], None)
        return list(seen)

    def supplementary_ids(self) -> list[int]:
        """Places observed but neither visited nor among the current candidates, by place id."""
        excluded = set(self._trajectory) | set(self._current_candidates)
        return [i for i, vp in enumerate(self._viewpoints) if vp not in excluded]

    # -- text forms ---------------------------------------------------------------
    def trajectory_text(self) -> str:
        """'Place 0 3 5': the ids of the places stood on, in order."""
        return "Place " + " ".join(str(i) for i in self.trajectory_ids)

    def connectivity_lines(self) -> list[str]:
        """One line per explored place: 'Place i is connected with Places j, k, l'."""
        lines = []
        for place_id in self.explored_ids():
            nbrs = self._adjacency.get(self._viewpoints[place_id], [])
            if nbrs:
                ids = ", ".join(str(self._ids[vp]) for vp in nbrs)
                lines.append(f"Place {place_id} is connected with Places {ids}")
        return lines

    def coordinates(self) -> list[PlaceCoordinates]:
        """Every place in the start frame (x right of the start heading, y ahead, z up), by place id."""
        origin = self._positions[0]
        # Headings turn clockwise from +y, so "ahead" is (sin h, cos h) and "right" is (cos h, -sin h).
        sin_h, cos_h = math.sin(self._start_heading_rad), math.cos(self._start_heading_rad)
        out = []
        for place_id, (x, y, z) in enumerate(self._positions):
            dx, dy, dz = x - origin[0], y - origin[1], z - origin[2]
            out.append(PlaceCoordinates(place_id, dx * cos_h - dy * sin_h, dx * sin_h + dy * cos_h, dz))
        return out

    def coordinate_lines(self) -> list[str]:
        """'Place i is at x=.., y=.., z=.. m' for every observed place."""

        def metres(value: float) -> str:
            return f"{round(value, 1) + 0.0:.1f}"  # + 0.0 turns -0.0 into 0.0

        return [
            f"Place {c.place_id} is at x={metres(c.x_m)}, y={metres(c.y_m)}, z={metres(c.z_m)}"
            for c in self.coordinates()
        ]

    # -- planning -----------------------------------------------------------------
    def shortest_known_path(self, source: str, target: str) -> list[str] | None:
        """Shortest walk in metres over observed edges from source to target (both included); None if unknown."""
        if source not in self._ids or target not in self._ids:
            return None
        graph: dict[str, set[str]] = {}
        for a, nbrs in self._adjacency.items():
            for b in nbrs:
                graph.setdefault(a, set()).add(b)
                graph.setdefault(b, set()).add(a)
        best = {source: 0.0}
        previous: dict[str, str] = {}
        frontier = [(0.0, self._ids[source], source)]
        while frontier:
            dist, _, vp = heapq.heappop(frontier)
            if vp == target:
                break
            if dist > best[vp]:
                continue
            # Sorted so equal-length routes resolve the same way on every run.
            for nxt in sorted(graph.get(vp, ()), key=self._ids.__getitem__):
                step = math.dist(self._positions[self._ids[vp]], self._positions[self._ids[nxt]])
                if dist + step < best.get(nxt, math.inf):
                    best[nxt] = dist + step
                    previous[nxt] = vp
                    heapq.heappush(frontier, (dist + step, self._ids[nxt], nxt))
        if target not in best:
            return None
        path = [target]
        while path[-1] != source:
            path.append(previous[path[-1]])
        return path[::-1]
