"""One Matterport3D connectivity graph: positions, navigable neighbours, shortest paths.

Shortest paths use scipy's sparse Dijkstra from one source at a time, cached per source,
so a scan never pays for all-pairs distances that no episode asks for.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.errors import DataError

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix


@dataclass
class Scan:
    """A navigation graph over the included viewpoints of one scan."""

    scan_id: str
    viewpoints: list[str]  # included viewpoints, in connectivity-json order
    positions: np.ndarray  # (n, 3) float64 x, y, z from the pose (metric evaluation)
    positions_f32: np.ndarray  # (n, 3) float32, as the simulator reads poses
    neighbour_ids: list[list[int]]  # per viewpoint, navigable neighbours in json order
    index: dict[str, int] = field(init=False)
    _graph: csr_matrix = field(init=False, repr=False)
    _edge_lengths: dict[tuple[int, int], float] = field(init=False, repr=False)
    _dist_rows: dict[int, np.ndarray] = field(init=False, repr=False, default_factory=dict)
    _pred_rows: dict[int, np.ndarray] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        # scipy loads with the first scan, not with the package: a command that fails on its
        # arguments, or never walks a graph, does not pay its ~0.3 s import.
        from scipy.sparse import csr_matrix

        self.index = {vp: i for i, vp in enumerate(self.viewpoints)}
        # Undirected, as the official evaluation's networkx graph is: an edge listed by either
        # end counts both ways. Lengths are computed in one vectorised pass.
        pairs = {(i, j) if i < j else (j, i) for i, nbrs in enumerate(self.neighbour_ids) for j in nbrs}
        n = len(self.viewpoints)
        if pairs:
            src, dst = np.array(sorted(pairs)).T
            lengths = np.sqrt(((self.positions[src] - self.positions[dst]) ** 2).sum(axis=1))
            rows, cols = np.concatenate([src, dst]), np.concatenate([dst, src])
            weights = np.concatenate([lengths, lengths])
        else:
            rows = cols = np.zeros(0, dtype=int)
            weights = np.zeros(0)
        self._graph = csr_matrix((weights, (rows, cols)), shape=(n, n))
        self._edge_lengths = dict(zip(zip(rows.tolist(), cols.tolist(), strict=False), weights.tolist(), strict=False))

    # -- lookups -------------------------------------------------------------------
    def idx(self, viewpoint: str) -> int:
        """Index of a viewpoint; an unknown or excluded one raises DataError."""
        try:
            return self.index[viewpoint]
        except KeyError:
            raise DataError(
                f"viewpoint {viewpoint} is not an included viewpoint of scan {self.scan_id}; "
                f"check the id against connectivity/{self.scan_id}_connectivity.json"
            ) from None

    def __contains__(self, viewpoint: object) -> bool:
        return viewpoint in self.index

    def position(self, viewpoint: str) -> np.ndarray:
        position: np.ndarray = self.positions[self.idx(viewpoint)]
        return position

    def neighbours(self, viewpoint: str) -> list[str]:
        """Navigable neighbours of a viewpoint, in connectivity-json order."""
        return [self.viewpoints[j] for j in self.neighbour_ids[self.idx(viewpoint)]]

    def is_edge(self, a: str, b: str) -> bool:
        return (self.idx(a), self.idx(b)) in self._edge_lengths

    def edge_length(self, a: str, b: str) -> float:
        """Euclidean length in metres; the graph's own weight when a and b are joined by an edge."""
        key = (self.idx(a), self.idx(b))
        if key in self._edge_lengths:
            return self._edge_lengths[key]
        return float(np.linalg.norm(self.position(a) - self.position(b)))

    # -- shortest paths --------------------------------------------------------------
    def _solve(self, source: int) -> None:
        if source not in self._dist_rows:
            from scipy.sparse.csgraph import dijkstra

            dist, pred = dijkstra(self._graph, directed=True, indices=source, return_predecessors=True)
            self._dist_rows[source] = dist
            self._pred_rows[source] = pred

    def distances_from(self, viewpoint: str) -> np.ndarray:
        """Shortest-path distances in metres from a viewpoint to every viewpoint (inf if unreachable)."""
        source = self.idx(viewpoint)
        self._solve(source)
        distances: np.ndarray = self._dist_rows[source]
        return distances

    def distance(self, a: str, b: str) -> float:
        """Shortest-path distance in metres between two viewpoints."""
        return float(self.distances_from(a)[self.idx(b)])

    def shortest_path(self, a: str, b: str) -> list[str]:
        """Viewpoints of a shortest path from a to b, both included."""
        source, target = self.idx(a), self.idx(b)
        self._solve(source)
        pred = self._pred_rows[source]
        if target != source and pred[target] < 0:
            raise DataError(f"viewpoint {b} cannot be reached from {a} in scan {self.scan_id}")
        path = [target]
        while path[-1] != source:
            path.append(int(pred[path[-1]]))
        return [self.viewpoints[i] for i in reversed(path)]

    def path_length(self, viewpoints: list[str]) -> float:
        """Length in metres of a walk along graph edges."""
        return float(sum(self.edge_length(a, b) for a, b in zip(viewpoints, viewpoints[1:], strict=False)))


def parse_connectivity(scan_id: str, records: list[dict[str, Any]], source: str = "connectivity data") -> Scan:
    """Build a Scan from the records of a connectivity json file."""
    if not isinstance(records, list) or not records:
        raise DataError(f"{source} for scan {scan_id} holds no viewpoints")
    try:
        all_ids = [r["image_id"] for r in records]
        included = [bool(r["included"]) for r in records]
        keep = [i for i, inc in enumerate(included) if inc]
        remap = {old: new for new, old in enumerate(keep)}
        poses = np.array([records[i]["pose"] for i in keep], dtype=np.float64)
        neighbour_ids: list[list[int]] = []
        for i in keep:
            unobstructed = records[i]["unobstructed"]
            if len(unobstructed) != len(records):
                raise DataError(
                    f"{source} for scan {scan_id}: viewpoint {all_ids[i]} has {len(unobstructed)} "
                    f"'unobstructed' flags for {len(records)} viewpoints (a dangling reference)"
                )
            neighbour_ids.append([remap[j] for j, ok in enumerate(unobstructed) if ok and included[j] and j != i])
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise DataError(f"{source} for scan {scan_id} is malformed ({type(exc).__name__}: {exc})") from None
    if poses.ndim != 2 or poses.shape[1] != 16:
        raise DataError(f"{source} for scan {scan_id}: every pose must have 16 numbers")
    positions = poses[:, [3, 7, 11]].copy()
    return Scan(
        scan_id=scan_id,
        viewpoints=[all_ids[i] for i in keep],
        positions=positions,
        positions_f32=positions.astype(np.float32),
        neighbour_ids=neighbour_ids,
    )


@lru_cache(maxsize=128)
def _load_scan_cached(data_dir: str, scan_id: str) -> Scan:
    path = connectivity_file(Path(data_dir), scan_id)
    if not path.exists():
        raise DataError(
            f"scan {scan_id} is unknown: {path} does not exist; `mapgpt data check` lists the scans present"
        )
    return parse_connectivity(scan_id, read_json(path, "connectivity file"), str(path))


def load_scan(data_dir: Path | str, scan_id: str) -> Scan:
    """Load (once per process) the connectivity graph of a scan from the data folder."""
    return _load_scan_cached(str(data_dir), scan_id)
