"""Parity with the unmodified official R2R evaluation on val_unseen (golden eval_reference)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.eval.submission import read_submission, score_trajectories

AGENTS = ("stop", "shortest", "random_official")
PER_EPISODE_KEYS = ("nav_error", "oracle_error", "trajectory_length", "shortest_path_length")
# official summary key (a fraction) -> our summary key (metres, or percent)
SUMMARY_KEYS = {
    "length": ("tl", 1.0),
    "nav_error": ("ne", 1.0),
    "oracle success_rate": ("osr", 100.0),
    "success_rate": ("sr", 100.0),
    "spl": ("spl", 100.0),
}


@pytest.fixture(scope="module", params=AGENTS)
def scored(request, data_dir: Path, golden_dir: Path):
    folder = golden_dir / "eval_reference"
    trajectories = read_submission(folder / f"{request.param}.json")
    report = score_trajectories(data_dir, "r2r", "val_unseen", trajectories)
    golden = json.loads((folder / f"{request.param}.scores.json").read_text())
    return request.param, report, golden


def test_every_episode_matches_the_official_scores(scored) -> None:
    _, report, golden = scored
    ours = {m.instr_id: m for m in report.metrics}
    assert len(ours) == len(golden["per_episode"]) == 2349
    worst = {key: 0.0 for key in PER_EPISODE_KEYS}
    for reference in golden["per_episode"]:
        mine = ours[reference["instr_id"]]
        for key in PER_EPISODE_KEYS:
            worst[key] = max(worst[key], abs(getattr(mine, key) - reference[key]))
    assert max(worst.values()) < 1e-6, worst


def test_summary_matches_the_official_summary(scored) -> None:
    _, report, golden = scored
    for official_key, (our_key, scale) in SUMMARY_KEYS.items():
        assert report.summary[our_key] == pytest.approx(golden["summary"][official_key] * scale, abs=1e-9), official_key


def test_success_follows_the_official_rule_per_episode(scored) -> None:
    _, report, golden = scored
    official = {r["instr_id"]: r for r in golden["per_episode"]}
    for m in report.metrics:
        ref = official[m.instr_id]
        assert m.success == int(ref["nav_error"] < 3.0)
        assert m.oracle_success == int(ref["oracle_error"] < 3.0)
        expected_spl = (
            m.success * ref["shortest_path_length"] / max(ref["trajectory_length"], ref["shortest_path_length"])
        )
        assert m.spl == pytest.approx(expected_spl, abs=1e-9)


def test_known_figures_of_the_reference_agents(scored) -> None:
    name, report, _ = scored
    s = report.summary
    if name == "stop":
        assert (s["tl"], s["sr"], s["steps"], s["backtrack_ratio"]) == (0.0, 0.0, 0.0, 0.0)
        assert s["backtrack_corrected_ratio"] is None
    elif name == "shortest":
        assert (s["sr"], s["osr"]) == (100.0, 100.0) and s["spl"] == pytest.approx(100.0)
        assert s["backtrack_ratio"] == 0.0
        # 8 R2R val_unseen paths (24 instructions) are not the shortest path, so nDTW stays below 100
        below = [m for m in report.metrics if m.ndtw < 1.0 - 1e-12]
        assert len(below) == 24 and s["ndtw"] < 100.0
    else:
        assert s["sr"] == pytest.approx(16.01, abs=0.005) and s["spl"] == pytest.approx(14.01, abs=0.005)
        assert 0.0 < s["backtrack_ratio"] < 100.0 and 0.0 < s["backtrack_corrected_ratio"] < 100.0
