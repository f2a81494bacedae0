"""A 3 x 3 sweep against one single run of as many episodes, side by side, at the same --max-connections.

The sweep is Table 5's grid (--map none/coordinate/topological x --planning none/action/adaptive)
over the first N episodes of R2R val_unseen (text observations, --objects annotations), so 9 N
episodes in one process; the single run is MapGPT's default configuration over the first 9 N
episodes of the same split: the same amount of work, every prompt a different one. Both talk to
the loopback scripted server of scripts/bench_concurrency.py in its own process (a fixed latency
per request, an option picked by hashing the prompt), with `--cache off`. It prints both wall
times (from the first episode's start), their ratio (the issue's bar: at most 1.2), the ratio per
model call (the two do not make exactly the same number of calls), and the server's peak number
of requests in flight, which must never exceed --max-connections.

Usage: MAPGPT_DATA=/path/to/data python scripts/bench_sweep.py [--episodes 30] [--k 8] [--latency 0.05]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from bench_concurrency import MODEL, ServerProcess  # the same server process and responder

from mapgpt_cli.config import RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.sweep.scheduling import execute_sweep
from mapgpt_cli.sweep.sweep_spec import build_spec

GRID = ["map=none,coordinate,topological", "planning=none,action,adaptive"]


def _fixed(base_url: str, data_dir: Path, k: int) -> dict[str, object]:
    return {
        "llm": MODEL,
        "base_url": base_url,
        "cache_mode": "off",
        "split": "val_unseen",
        "data_dir": str(data_dir),
        "observations": "text",
        "objects": "annotations",
        "max_concurrency": k,
    }


def bench_sweep(episodes: int, k: int, latency_s: float, data_dir: Path, work: Path) -> tuple[float, dict[str, int]]:
    with ServerProcess(latency_s, nodelay=True) as server:
        spec = build_spec(
            None, {**_fixed(server.base_url, data_dir, k), "limit": episodes, "out": str(work / "sweep")}, GRID
        )
        started: list[float] = []
        result = execute_sweep(spec, on_start=lambda cells, counters: started.append(time.perf_counter()))
        wall_s = time.perf_counter() - started[0]
        stats = server.stats()
    errors = sum(c.summary["run"]["api_errors"] for c in result.cells)
    done = sum(c.summary["run"]["episodes_finished"] for c in result.cells)
    if errors or done != 9 * episodes:
        raise SystemExit(f"error: the sweep finished {done} episodes with {errors} API errors; not a clean benchmark")
    return wall_s, stats


def bench_run(episodes: int, k: int, latency_s: float, data_dir: Path, work: Path) -> tuple[float, dict[str, int]]:
    with ServerProcess(latency_s, nodelay=True) as server:
        flags = {**_fixed(server.base_url, data_dir, k), "limit": 9 * episodes, "out": str(work / "run")}
        started: list[float] = []
        result = execute_run(RunConfig.from_flags(flags), on_start=lambda p, d: started.append(time.perf_counter()))
        wall_s = time.perf_counter() - started[0]
        stats = server.stats()
    if result.summary["run"]["api_errors"] or result.summary["run"]["episodes_finished"] != 9 * episodes:
        raise SystemExit("error: the single run did not finish cleanly; not a clean benchmark")
    return wall_s, stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30, help="episodes per cell (default 30: 270 in all)")
    parser.add_argument("--k", type=int, default=8, help="--max-connections of both (default 8)")
    parser.add_argument("--latency", type=float, default=0.05, help="server seconds per request (default 0.05)")
    parser.add_argument("--data-dir", type=Path, default=None, help="data folder (default: $MAPGPT_DATA)")
    args = parser.parse_args(argv)
    data_dir = args.data_dir or (Path(os.environ["MAPGPT_DATA"]) if os.environ.get("MAPGPT_DATA") else None)
    if data_dir is None:
        parser.error("give --data-dir or set $MAPGPT_DATA (R2R val_unseen and REVERIE's object annotations)")
    if args.episodes < 1 or args.k < 1 or args.latency < 0:
        parser.error("--episodes and --k must be positive, --latency 0 or more")
    total = 9 * args.episodes
    print(f"R2R val_unseen, {total} episodes each way, --max-connections {args.k}, latency {args.latency * 1000:g} ms")
    with tempfile.TemporaryDirectory(prefix="mapgpt-bench-sweep-") as tmp:
        run_s, run_stats = bench_run(args.episodes, args.k, args.latency, data_dir, Path(tmp))
        print(f"  one run of {total} episodes: {run_s:.2f} s", flush=True)
        sweep_s, sweep_stats = bench_sweep(args.episodes, args.k, args.latency, data_dir, Path(tmp))
        print(f"  3 x 3 sweep of {args.episodes} episodes: {sweep_s:.2f} s", flush=True)
    print()
    print(f"{'':<22}{'wall s':>8}{'calls':>8}{'ms/call':>9}{'peak in flight':>16}")
    for name, wall, stats in (("single run", run_s, run_stats), ("sweep (9 cells)", sweep_s, sweep_stats)):
        per_call = 1000 * wall / max(1, stats["requests"])
        print(f"{name:<22}{wall:>8.2f}{stats['requests']:>8}{per_call:>9.2f}{stats['max_in_flight']:>16}")
    ratio = sweep_s / run_s
    per_call_ratio = (sweep_s / max(1, sweep_stats["requests"])) / (run_s / max(1, run_stats["requests"]))
    print(f"sweep / run wall time: {ratio:.2f} (bar: <= 1.2); per call: {per_call_ratio:.2f}")
    peak = max(run_stats["max_in_flight"], sweep_stats["max_in_flight"])
    print(f"peak requests in flight: {peak} (--max-connections {args.k})")
    return 0 if peak <= args.k else 1


if __name__ == "__main__":
    sys.exit(main())
