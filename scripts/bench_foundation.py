"""Time the foundation on the real data: ours against the obvious implementation of each task.

1. load every R2R val_unseen scan: `parse_connectivity` vs json + networkx graph (the official
   eval's load_nav_graphs);
2. build every candidate set of those scans: `candidate_sets_for_scan` vs a plain per-view loop
   (36 views x neighbours) of the same geometry;
3. score the golden random agent's 2349 val_unseen episodes: `score_trajectories` (sparse Dijkstra
   per needed source) vs networkx all-pairs Dijkstra per scan, as the official eval does.

Each task runs from cold caches; the table gives the fastest of --repeat runs, in seconds.
Usage: python scripts/bench_foundation.py [--data-dir DIR] [--golden-dir DIR] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from mapgpt_cli.data import episodes as episodes_module
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import connectivity_file
from mapgpt_cli.eval.submission import read_submission, score_trajectories
from mapgpt_cli.sim import scan as scan_module
from mapgpt_cli.sim.scan import Scan, parse_connectivity

REPO = Path(__file__).resolve().parents[1]
THRESHOLD_M = 3.0
VIEW_COUNT, HEADING_STEP_RAD, ELEVATION_STEP_RAD = 36, math.radians(30), math.radians(30)
COS_HALF_FOV = math.cos(math.radians(60) * 640 / 480 / 2)  # the simulator's visibility cone, 40 degrees


# -- the obvious implementations ------------------------------------------------------------------
def obvious_load(path: Path) -> nx.Graph:
    """The official eval's graph: json, then one networkx edge per unobstructed pair of included viewpoints."""
    with open(path) as handle:
        records = json.load(handle)
    graph = nx.Graph()
    for _i, item in enumerate(records):
        if not item["included"]:
            continue
        for j, linked in enumerate(item["unobstructed"]):
            other = records[j]
            if linked and other["included"]:
                a, b = item["pose"], other["pose"]
                length = ((a[3] - b[3]) ** 2 + (a[7] - b[7]) ** 2 + (a[11] - b[11]) ** 2) ** 0.5
                graph.add_edge(item["image_id"], other["image_id"], weight=length)
                graph.nodes[item["image_id"]]["position"] = (a[3], a[7], a[11])
    return graph


def obvious_candidates(scan: Scan) -> dict[str, list[tuple[str, int]]]:
    """Per viewpoint, (neighbour, chosen view) in the order the 36-view sweep first meets them."""
    result: dict[str, list[tuple[str, int]]] = {}
    positions = scan.positions_f32.astype(np.float64).tolist()
    for index, viewpoint in enumerate(scan.viewpoints):
        x0, y0, z0 = positions[index]
        best: dict[str, tuple[float, int]] = {}
        for view in range(VIEW_COUNT):
            heading = (view % 12) * HEADING_STEP_RAD
            elevation = (view // 12 - 1) * ELEVATION_STEP_RAD
            sin_h, cos_h = math.sin(heading), math.cos(heading)
            visible: list[tuple[float, str]] = []
            for j in scan.neighbour_ids[index]:
                x, y, z = positions[j]
                dx, dy, dz = x - x0, y - y0, z - z0
                flat = math.hypot(dx, dy)
                along = dx * sin_h + dy * cos_h
                if flat == 0.0 or along / flat < COS_HALF_FOV:
                    continue
                rel_heading = math.atan2(dx * cos_h - dy * sin_h, along)
                rel_elevation = math.atan2(dz, flat) - elevation
                visible.append((math.sqrt(rel_heading**2 + rel_elevation**2), scan.viewpoints[j]))
            # The simulator lists a view's neighbours by angular distance (stable: json order on ties).
            for angle, name in sorted(visible, key=lambda item: item[0]):
                if name not in best or angle < best[name][0]:
                    best[name] = (angle, view)
        result[viewpoint] = [(name, view) for name, (_, view) in best.items()]
    return result


def _dtw(dist: dict[str, dict[str, float]], prediction: list[str], reference: list[str]) -> float:
    table = np.full((len(prediction) + 1, len(reference) + 1), np.inf)
    table[0][0] = 0.0
    for i in range(1, len(prediction) + 1):
        for j in range(1, len(reference) + 1):
            table[i][j] = dist[prediction[i - 1]][reference[j - 1]] + min(
                table[i - 1][j], table[i][j - 1], table[i - 1][j - 1]
            )
    return float(table[len(prediction)][len(reference)])


def obvious_score(data_dir: Path, trajectories: dict[str, list[str]]) -> dict[str, float]:
    """Official-eval style: all-pairs Dijkstra per scan, then the same metrics as ours, episode by episode."""
    with open(data_dir / "R2R" / "R2R_val_unseen.json") as handle:
        paths = json.load(handle)
    graphs = {scan: obvious_load(connectivity_file(data_dir, scan)) for scan in sorted({p["scan"] for p in paths})}
    distances = {scan: dict(nx.all_pairs_dijkstra_path_length(g)) for scan, g in graphs.items()}
    rows: list[dict[str, float]] = []
    for item in paths:
        dist = distances[item["scan"]]
        reference, goal = item["path"], item["path"][-1]
        for k in range(len(item["instructions"])):
            raw = trajectories[f"{item['path_id']}_{k}"]
            walk = [v for n, v in enumerate(raw) if n == 0 or raw[n - 1] != v]
            length = sum(dist[a][b] for a, b in zip(walk, walk[1:], strict=False))
            shortest = dist[walk[0]][goal]
            nav_error = dist[walk[-1]][goal]
            success = float(nav_error < THRESHOLD_M)
            ndtw = math.exp(-_dtw(dist, walk, reference) / (THRESHOLD_M * len(reference)))
            coverage = float(np.mean([math.exp(-min(dist[r][q] for q in walk) / THRESHOLD_M) for r in reference]))
            expected = coverage * sum(dist[a][b] for a, b in zip(reference, reference[1:], strict=False))
            rows.append(
                {
                    "ne": nav_error,
                    "tl": length,
                    "sr": success,
                    "osr": float(min(dist[v][goal] for v in walk) < THRESHOLD_M),
                    "spl": success * shortest / max(length, shortest),
                    "ndtw": ndtw,
                    "sdtw": success * ndtw,
                    "cls": coverage * expected / (expected + abs(expected - length)),
                }
            )
    return {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}


# -- timing -------------------------------------------------------------------------------------------
def timed(repeat: int, prepare: Callable[[], Any], work: Callable[[Any], Any]) -> tuple[float, Any]:
    """Fastest seconds of `work(prepare())` over `repeat` runs (prepare is not timed), and the last result.

    The minimum, not the mean: on a shared machine other load only ever adds time.
    """
    seconds, result = [], None
    for _ in range(repeat):
        state = prepare()
        start = time.perf_counter()
        result = work(state)
        seconds.append(time.perf_counter() - start)
    return min(seconds), result


def clear_caches() -> None:
    scan_module._load_scan_cached.cache_clear()
    episodes_module._load_base.cache_clear()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shared = Path(os.environ.get("MAPGPT_SHARED", REPO.parent / "shared"))
    parser.add_argument("--data-dir", type=Path, default=Path(os.environ.get("MAPGPT_DATA", shared / "data")))
    parser.add_argument("--golden-dir", type=Path, default=shared / "golden")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    data_dir, repeat = args.data_dir, max(1, args.repeat)

    scans = sorted({ep.scan for ep in load_episodes(data_dir, "r2r", "val_unseen")})
    files = {scan: connectivity_file(data_dir, scan) for scan in scans}
    rows = []

    def ours_load(_: Any) -> dict[str, Scan]:
        return {s: parse_connectivity(s, json.loads(p.read_bytes()), str(p)) for s, p in files.items()}

    t_ours, loaded = timed(repeat, lambda: None, ours_load)
    t_obvious, graphs = timed(repeat, lambda: None, lambda _: {s: obvious_load(p) for s, p in files.items()})
    edges = sum(g.number_of_edges() for g in graphs.values())
    assert edges == sum(len(n) for sc in loaded.values() for n in sc.neighbour_ids) // 2
    rows.append(
        (f"load {len(scans)} scans ({sum(len(s.viewpoints) for s in loaded.values())} viewpoints)", t_ours, t_obvious)
    )

    try:
        from mapgpt_cli.sim.simulator import candidate_sets_for_scan
    except ImportError as exc:
        print(f"candidate sets skipped: {exc}")
    else:

        def ours_candidates(fresh: dict[str, Scan]) -> dict[str, dict[str, list[tuple[str, int]]]]:
            return {
                s: {
                    vp: [(c.viewpoint, c.view_index) for c in cands]
                    for vp, cands in candidate_sets_for_scan(sc).items()
                }
                for s, sc in fresh.items()
            }

        # Fresh Scan objects each run: the simulator caches candidates per scan object.
        t_ours, ours = timed(repeat, lambda: ours_load(None), ours_candidates)
        t_obvious, plain = timed(
            repeat, lambda: ours_load(None), lambda fresh: {s: obvious_candidates(sc) for s, sc in fresh.items()}
        )
        total = sum(len(c) for per_scan in ours.values() for c in per_scan.values())
        differ = sum(ours[s][vp] != plain[s][vp] for s in ours for vp in ours[s])
        rows.append((f"candidate sets ({total} candidates; {differ} viewpoints differ)", t_ours, t_obvious))

    trajectories = read_submission(args.golden_dir / "eval_reference" / "random_official.json")

    def ours_score(_: Any) -> dict[str, float]:
        summary = score_trajectories(data_dir, "r2r", "val_unseen", trajectories).summary
        return {
            k: summary[k] / (100.0 if k in ("sr", "osr", "spl", "ndtw", "sdtw", "cls") else 1.0)
            for k in ("ne", "tl", "sr", "osr", "spl", "ndtw", "sdtw", "cls")
        }

    t_ours, ours_summary = timed(repeat, clear_caches, ours_score)
    t_obvious, plain_summary = timed(repeat, lambda: None, lambda _: obvious_score(data_dir, trajectories))
    worst = max(abs(ours_summary[k] - plain_summary[k]) for k in ours_summary)
    rows.append((f"score 2349 episodes incl. loading (summaries differ by {worst:.1e})", t_ours, t_obvious))

    width = max(len(r[0]) for r in rows)
    print(f"fastest of {repeat} run(s), seconds; data: {data_dir}")
    print(f"{'task':<{width}}  {'ours':>9}  {'obvious':>9}  {'speed-up':>8}")
    for name, ours_s, obvious_s in rows:
        print(f"{name:<{width}}  {ours_s:9.4f}  {obvious_s:9.4f}  {obvious_s / ours_s:7.1f}x")


if __name__ == "__main__":
    main()
