"""Bootstrap intervals, the paired bootstrap and the exact McNemar test against plain re-computations."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.metrics import EpisodeMetrics
from mapgpt_cli.eval.stats import (
    CI_KEYS,
    Bootstrap,
    bootstrap_intervals,
    bootstrap_means,
    episode_values,
    mcnemar_exact,
    paired_bootstrap_intervals,
    success_contingency,
)
from mapgpt_cli.eval.submission import read_submission, score_trajectories
from mapgpt_cli.eval.summary import summarize


@pytest.fixture(scope="module")
def random_run(data_dir, golden_dir):
    """The official random agent's 2349 val_unseen trajectories, scored."""
    trajectories = read_submission(golden_dir / "eval_reference" / "random_official.json")
    return score_trajectories(data_dir, "r2r", "val_unseen", trajectories).metrics


@pytest.fixture(scope="module")
def stop_run(data_dir, golden_dir):
    trajectories = read_submission(golden_dir / "eval_reference" / "stop.json")
    return score_trajectories(data_dir, "r2r", "val_unseen", trajectories).metrics


def _percentile(sorted_values: list[float], q: float) -> float:
    """numpy's default (linear) percentile, written out."""
    pos = (len(sorted_values) - 1) * q / 100.0
    lo, hi = math.floor(pos), math.ceil(pos)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


def _loop_interval(values: list[float], resamples: int, seed: int) -> tuple[float, float]:
    """The same bootstrap as a plain loop: one index draw per resample, a Python mean, sorted percentiles."""
    rng = np.random.default_rng(seed)
    n = len(values)
    means = sorted(sum(values[i] for i in rng.integers(0, n, size=n).tolist()) / n for _ in range(resamples))
    return _percentile(means, 2.5), _percentile(means, 97.5)


def test_intervals_equal_a_plain_loop_with_the_same_seed(random_run):
    intervals = bootstrap_intervals(random_run, Bootstrap(300, 7))
    summary = summarize(random_run)
    for key in CI_KEYS:
        values = [float(v) for v in episode_values(random_run, [key])[:, 0]]
        lo, hi = _loop_interval(values, 300, 7)
        assert intervals[key] == pytest.approx((lo, hi), abs=1e-9), key
        assert lo < summary[key] < hi


def test_intervals_agree_with_an_independent_generator_within_a_point(random_run):
    """Python's own random module, another seed: the interval ends agree within sampling noise (< 1 point)."""
    intervals = bootstrap_intervals(random_run, Bootstrap(10_000, 0))
    rnd = random.Random(12345)
    success = [100.0 * m.success for m in random_run]
    n = len(success)
    means = sorted(sum(rnd.choices(success, k=n)) / n for _ in range(1000))
    lo, hi = _percentile(means, 2.5), _percentile(means, 97.5)
    assert abs(intervals["sr"][0] - lo) < 1.0 and abs(intervals["sr"][1] - hi) < 1.0
    # And the normal approximation of a proportion: SR 16.0 % on 2349 episodes is +-1.5 points.
    p = sum(m.success for m in random_run) / n
    half = 196.0 * math.sqrt(p * (1 - p) / n)
    assert intervals["sr"][1] - intervals["sr"][0] == pytest.approx(2 * half, abs=0.3)


def test_same_seed_same_interval_other_seed_other_draws(random_run):
    a = bootstrap_intervals(random_run, Bootstrap(2000, 1))
    assert bootstrap_intervals(random_run, Bootstrap(2000, 1)) == a
    assert bootstrap_intervals(random_run, Bootstrap(2000, 2)) != a


def test_chunked_draws_equal_one_draw_per_resample():
    values = np.arange(10.0)
    means = bootstrap_means(values, resamples=5, seed=3)
    rng = np.random.default_rng(3)
    expected = [values[rng.integers(0, 10, size=10)].mean() for _ in range(5)]
    assert means[:, 0] == pytest.approx(expected)


def test_a_constant_metric_has_a_zero_width_interval(stop_run):
    intervals = bootstrap_intervals(stop_run, Bootstrap(500))
    assert intervals["sr"] == (0.0, 0.0)
    assert intervals["osr"] == (0.0, 0.0)
    assert intervals["ne"][0] < summarize(stop_run)["ne"] < intervals["ne"][1]


def test_paired_interval_is_the_bootstrap_of_the_differences(random_run, stop_run):
    paired = paired_bootstrap_intervals(stop_run, random_run, Bootstrap(300, 4))
    deltas = [100.0 * (a.success - b.success) for a, b in zip(random_run, stop_run, strict=True)]
    assert paired["sr"] == pytest.approx(_loop_interval(deltas, 300, 4), abs=1e-9)
    # Stop never succeeds: the paired SR delta is the random run's own SR interval.
    assert paired["sr"] == pytest.approx(bootstrap_intervals(random_run, Bootstrap(300, 4))["sr"])


def test_paired_bootstrap_refuses_unpaired_episodes(random_run, stop_run):
    with pytest.raises(ConfigError, match="same episodes"):
        paired_bootstrap_intervals(stop_run[:10], random_run[1:11])


def _binomial_p(b: int, c: int) -> float:
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(Fraction(math.comb(n, i), 2**n) for i in range(min(b, c) + 1))
    return float(min(Fraction(1), 2 * tail))


@pytest.mark.parametrize("b, c", [(0, 0), (0, 1), (0, 5), (3, 3), (10, 2), (2, 10), (17, 30), (1, 200), (600, 640)])
def test_mcnemar_is_the_exact_binomial_formula(b, c):
    assert mcnemar_exact(b, c) == pytest.approx(_binomial_p(b, c), rel=1e-12, abs=1e-300)
    assert mcnemar_exact(b, c) == mcnemar_exact(c, b)


def test_mcnemar_known_values():
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(4, 4) == 1.0
    assert mcnemar_exact(0, 1000) == 2.0**-999  # exact integers: no underflow on the way (1e-301)


def test_contingency_counts(random_run, stop_run):
    table = success_contingency(stop_run, random_run)
    wins = sum(m.success for m in random_run)
    assert (table.both, table.baseline_only, table.run_only) == (0, 0, wins)
    assert table.neither == len(random_run) - wins
    assert table.mcnemar_p == pytest.approx(_binomial_p(0, wins))
    flipped = [replace(m, success=1 - m.success) for m in random_run]
    assert success_contingency(random_run, flipped).both == 0


def test_empty_and_bad_arguments(random_run):
    with pytest.raises(ConfigError, match="empty"):
        bootstrap_intervals([])
    with pytest.raises(ConfigError, match="resamples"):
        bootstrap_intervals(random_run[:5], Bootstrap(0))
    with pytest.raises(ConfigError, match="negative"):
        mcnemar_exact(-1, 2)


def test_an_unreachable_goal_makes_ne_infinite_only_where_drawn():
    base = EpisodeMetrics(
        instr_id="a", scan="s", dataset="r2r", nav_error=1.0, oracle_error=1.0, success=1, oracle_success=1,
        spl=1.0, trajectory_length=1.0, shortest_path_length=1.0, steps=1, ndtw=1.0, sdtw=1.0, cls=1.0,
        backtracked=False, backtrack_corrected=None, final_viewpoint="v",
    )  # fmt: skip
    metrics = [replace(base, instr_id=str(i)) for i in range(40)] + [replace(base, instr_id="x", nav_error=math.inf)]
    means = bootstrap_means(episode_values(metrics, ["ne"]), resamples=200, seed=0)[:, 0]
    assert np.isinf(means).any() and (means[np.isfinite(means)] == 1.0).all()
