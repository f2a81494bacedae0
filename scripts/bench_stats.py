"""Time the bootstrap intervals of `mapgpt score --ci` against the obvious per-resample loop.

The official random agent's 2349 R2R val_unseen episodes, 8 metrics, 10,000 resamples:
`bootstrap_intervals` (index matrix per chunk -> counts by one bincount -> counts @ values) vs a
Python loop that draws one resample at a time and averages it with numpy (`values[idx].mean(0)`).
Both start from the same per-episode value matrix; the table gives the fastest of --repeat runs.
Usage: python scripts/bench_stats.py [--data-dir DIR] [--golden-dir DIR] [--repeat N] [--resamples N]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from mapgpt_cli.eval.stats import CI_KEYS, bootstrap_means, episode_values, percentile_interval
from mapgpt_cli.eval.submission import read_submission, score_trajectories

REPO = Path(__file__).resolve().parents[1]


def obvious(values: np.ndarray, resamples: int, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    n = values.shape[0]
    means = np.array([values[rng.integers(0, n, size=n)].mean(axis=0) for _ in range(resamples)])
    return percentile_interval(means)


def ours(values: np.ndarray, resamples: int, seed: int) -> list[tuple[float, float]]:
    return percentile_interval(bootstrap_means(values, resamples, seed))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data-dir", type=Path, default=Path(os.environ.get("MAPGPT_DATA", REPO.parent / "shared" / "data"))
    )
    parser.add_argument("--golden-dir", type=Path, default=REPO.parent / "shared" / "golden")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--resamples", type=int, default=10_000)
    args = parser.parse_args()
    trajectories = read_submission(args.golden_dir / "eval_reference" / "random_official.json")
    metrics = score_trajectories(args.data_dir, "r2r", "val_unseen", trajectories).metrics
    values = episode_values(metrics, CI_KEYS)
    times: dict[str, float] = {}
    results = {}
    for name, fn in (("ours", ours), ("obvious", obvious)):
        best = float("inf")
        for _ in range(args.repeat):
            start = time.perf_counter()
            results[name] = fn(values, args.resamples, 0)
            best = min(best, time.perf_counter() - start)
        times[name] = best
    assert np.allclose(results["ours"], results["obvious"]), "the two bootstraps disagree"  # same draws, same means
    print(f"{len(metrics)} episodes x {len(CI_KEYS)} metrics, {args.resamples:,} resamples, fastest of {args.repeat}")
    print(f"ours    {times['ours']:.3f} s")
    print(f"obvious {times['obvious']:.3f} s  (one numpy resample per loop iteration)")
    print(f"speed-up {times['obvious'] / times['ours']:.1f}x")


if __name__ == "__main__":
    main()
