"""Uncertainty of benchmark numbers: percentile bootstrap intervals, paired bootstrap, exact McNemar.

The unit of resampling is the episode. Intervals are in the units of `mapgpt_cli.eval.summary`
(rates in percent, NE and TL in metres). Bootstraps are vectorised: each chunk of resamples draws
an index matrix (resamples x episodes), turns it into per-episode counts with one bincount, and
multiplies the counts by the per-episode values, so 10,000 resamples of 2,349 episodes take a
fraction of a second.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.metrics import EpisodeMetrics
from mapgpt_cli.eval.summary import GROUNDING_KEYS, MEAN_FIELDS, PERCENT_KEYS, grounded

CI_KEYS = ("sr", "osr", "spl", "ne", "ndtw", "sdtw", "cls", "tl")  # the metrics that get an interval


def ci_keys(*sides: Sequence[EpisodeMetrics]) -> tuple[str, ...]:
    """The metrics with an interval for these episodes: CI_KEYS, and RGS / RGSPL when every side grounded."""
    return CI_KEYS + GROUNDING_KEYS if sides and all(grounded(side) for side in sides) else CI_KEYS


DEFAULT_RESAMPLES = 10_000
DEFAULT_SEED = 0
CONFIDENCE = 0.95
_CHUNK_CELLS = 1 << 16  # index-matrix cells per chunk: small enough for the counts to stay in cache (4x faster than 4M)

Interval = tuple[float, float]


@dataclass(frozen=True)
class Bootstrap:
    """How intervals are drawn: `resamples` resamples of the episodes from `seed` (95 % percentile intervals)."""

    resamples: int = DEFAULT_RESAMPLES
    seed: int = DEFAULT_SEED

    def __post_init__(self) -> None:
        if self.resamples < 1:
            raise ConfigError(f"--resamples must be at least 1, got {self.resamples}")


DEFAULT_BOOTSTRAP = Bootstrap()


@dataclass(frozen=True)
class Contingency:
    """Paired success outcomes of two runs on the same episodes, and the exact McNemar p-value."""

    both: int
    baseline_only: int
    run_only: int
    neither: int
    mcnemar_p: float


def episode_values(metrics: Sequence[EpisodeMetrics], keys: Sequence[str] = CI_KEYS) -> np.ndarray:
    """An (episodes x keys) array of per-episode values in summary units (percent rates, metres)."""
    unknown = [k for k in keys if k not in MEAN_FIELDS]
    if unknown:
        raise ConfigError(f"no per-episode value for summary key(s) {', '.join(unknown)}")
    values = np.array([[float(getattr(m, MEAN_FIELDS[k])) for k in keys] for m in metrics], dtype=float)
    values = values.reshape(len(metrics), len(keys))
    scale = np.array([100.0 if k in PERCENT_KEYS else 1.0 for k in keys])
    scaled: np.ndarray = values * scale
    return scaled


def _check(resamples: int, n: int) -> None:
    if resamples < 1:
        raise ConfigError(f"--resamples must be at least 1, got {resamples}")
    if n < 1:
        raise ConfigError("cannot bootstrap an empty set of episodes")


def bootstrap_means(values: np.ndarray, resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED) -> np.ndarray:
    """Means of `resamples` bootstrap resamples of the rows of `values` (n x k) -> (resamples x k).

    Resample r is the rows `rng.integers(0, n, n)` of the r-th draw of `np.random.default_rng(seed)`
    (drawn chunk by chunk, which gives the same stream as one draw per resample).
    """
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    n = values.shape[0]
    _check(resamples, n)
    rng = np.random.default_rng(seed)
    chunk = max(1, _CHUNK_CELLS // n)
    out = np.empty((resamples, values.shape[1]))
    for start in range(0, resamples, chunk):
        rows = min(chunk, resamples - start)
        idx = rng.integers(0, n, size=(rows, n))
        # counts[r, i] = how often episode i is in resample r; counts @ values = the resample sums.
        counts = np.bincount((idx + n * np.arange(rows)[:, None]).ravel(), minlength=rows * n).reshape(rows, n)
        with np.errstate(invalid="ignore"):  # an unreachable goal (inf NE) times a zero count
            out[start : start + rows] = _weighted_sums(counts, values) / n
    return out


def _weighted_sums(counts: np.ndarray, values: np.ndarray) -> np.ndarray:
    """counts @ values, where an infinite value counts only in the resamples that draw it."""
    finite = np.isfinite(values)
    if finite.all():
        sums: np.ndarray = counts @ values
        return sums
    sums = counts @ np.where(finite, values, 0.0)
    drew_inf = counts @ (~finite).astype(float) > 0
    return np.where(drew_inf, np.inf, sums)


def percentile_interval(samples: np.ndarray, confidence: float = CONFIDENCE) -> list[Interval]:
    """Per column of bootstrap samples, the (lower, upper) percentile interval."""
    tail = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(samples, [tail, 100.0 - tail], axis=0)
    return [(float(a), float(b)) for a, b in zip(np.atleast_1d(lo), np.atleast_1d(hi), strict=True)]


def bootstrap_intervals(
    metrics: Sequence[EpisodeMetrics], bootstrap: Bootstrap = DEFAULT_BOOTSTRAP, keys: Sequence[str] | None = None
) -> dict[str, Interval]:
    """95 % percentile bootstrap interval of each summary metric (default `ci_keys`), resampling episodes."""
    keys = ci_keys(metrics) if keys is None else keys
    means = bootstrap_means(episode_values(metrics, keys), bootstrap.resamples, bootstrap.seed)
    return dict(zip(keys, percentile_interval(means), strict=True))


def paired_bootstrap_intervals(
    baseline: Sequence[EpisodeMetrics],
    run: Sequence[EpisodeMetrics],
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
    keys: Sequence[str] = CI_KEYS,
) -> dict[str, Interval]:
    """95 % interval of mean(run - baseline) per metric; episodes are paired by position (same ids, same order)."""
    if [m.instr_id for m in baseline] != [m.instr_id for m in run]:
        raise ConfigError("a paired bootstrap needs the same episodes in the same order on both sides")
    deltas = episode_values(run, keys) - episode_values(baseline, keys)
    means = bootstrap_means(deltas, bootstrap.resamples, bootstrap.seed)
    return dict(zip(keys, percentile_interval(means), strict=True))


def mcnemar_exact(baseline_only: int, run_only: int) -> float:
    """Two-sided exact McNemar test: p = min(1, 2 P(X <= min(b, c))), X ~ Bin(b + c, 1/2)."""
    if baseline_only < 0 or run_only < 0:
        raise ConfigError("discordant pair counts cannot be negative")
    n = baseline_only + run_only
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(baseline_only, run_only) + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2**n)))  # exact integers: no underflow at n in the thousands


def success_contingency(baseline: Sequence[EpisodeMetrics], run: Sequence[EpisodeMetrics]) -> Contingency:
    """Both / baseline only / run only / neither succeeded, over episodes paired by position."""
    pairs = [(bool(a.success), bool(b.success)) for a, b in zip(baseline, run, strict=True)]
    b = sum(1 for x, y in pairs if x and not y)
    c = sum(1 for x, y in pairs if y and not x)
    both = sum(1 for x, y in pairs if x and y)
    return Contingency(
        both=both, baseline_only=b, run_only=c, neither=len(pairs) - both - b - c, mcnemar_p=mcnemar_exact(b, c)
    )


def intervals_by_group(
    groups: Mapping[str, Sequence[EpisodeMetrics]], bootstrap: Bootstrap = DEFAULT_BOOTSTRAP
) -> dict[str, dict[str, Interval]]:
    """bootstrap_intervals for every group (e.g. per scan), each with the same seed."""
    return {name: bootstrap_intervals(items, bootstrap) for name, items in groups.items()}


@dataclass(frozen=True)
class MetricDelta:
    """One metric on the common episodes: both means, run - baseline, and the paired interval of that delta."""

    baseline: float
    run: float
    delta: float
    ci: Interval


@dataclass(frozen=True)
class PairedComparison:
    """A run against a baseline on the episodes both scored, paired by instruction id."""

    episodes: int  # common to both
    baseline_only_ids: tuple[str, ...]  # scored in the baseline only (not compared)
    run_only_ids: tuple[str, ...]
    metrics: dict[str, MetricDelta]
    success: Contingency
    baseline_wins: tuple[str, ...]  # common episodes the baseline solved and the run did not
    run_wins: tuple[str, ...]


def paired_comparison(
    baseline: Sequence[EpisodeMetrics],
    run: Sequence[EpisodeMetrics],
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
    keys: Sequence[str] | None = None,
) -> PairedComparison:
    """Pair two runs' episodes by instruction id (baseline order) and compare every metric and success.

    `keys` default: `ci_keys` of both sides (RGS and RGSPL when both runs grounded).
    """
    run_by_id = {m.instr_id: m for m in run}
    base_ids = {m.instr_id for m in baseline}
    left = [m for m in baseline if m.instr_id in run_by_id]
    if not left:
        raise ConfigError("the two runs have no episode in common; compare runs of the same dataset and split")
    right = [run_by_id[m.instr_id] for m in left]
    keys = ci_keys(left, right) if keys is None else keys
    base_values, run_values = episode_values(left, keys), episode_values(right, keys)
    intervals = paired_bootstrap_intervals(left, right, bootstrap, keys)
    with np.errstate(invalid="ignore"):  # inf - inf when both never reach the goal: shown as not a number
        deltas = {
            key: MetricDelta(
                baseline=float(base_values[:, k].mean()),
                run=float(run_values[:, k].mean()),
                delta=float((run_values[:, k] - base_values[:, k]).mean()),
                ci=intervals[key],
            )
            for k, key in enumerate(keys)
        }
    return PairedComparison(
        episodes=len(left),
        baseline_only_ids=tuple(m.instr_id for m in baseline if m.instr_id not in run_by_id),
        run_only_ids=tuple(m.instr_id for m in run if m.instr_id not in base_ids),
        metrics=deltas,
        success=success_contingency(left, right),
        baseline_wins=tuple(a.instr_id for a, b in zip(left, right, strict=True) if a.success and not b.success),
        run_wins=tuple(a.instr_id for a, b in zip(left, right, strict=True) if b.success and not a.success),
    )
