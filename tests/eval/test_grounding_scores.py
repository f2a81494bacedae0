"""RGS / RGSPL of one episode and of a submission: the official rule (REVERIE eval_release.py, DUET _eval_item)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.errors import DataError
from mapgpt_cli.eval.metrics import score_episode
from mapgpt_cli.eval.submission import parse_submission, score_trajectories
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.sim.scan import load_scan


@pytest.fixture(scope="module")
def reverie(data_dir: Path):
    episodes = load_episodes(data_dir, "reverie", "val_unseen")[:6]
    return data_dir, episodes


def test_rgs_is_the_target_id_compared_as_text_and_not_gated_on_success(reverie) -> None:
    data_dir, episodes = reverie
    ep = episodes[0]
    scan = load_scan(data_dir, ep.scan)
    stay = [ep.start_viewpoint]  # stops at the start: navigation fails
    named = score_episode(scan, ep, stay, grounding=True, pred_obj_id=int(ep.target_obj_id))
    assert named.success == 0 and named.rgs == 1  # the official scripts do not gate RGS on SR
    # Not moving is never longer than the reference: full weight, as SPL would give a success there.
    assert named.shortest_path_length > 0 and named.rgspl == pytest.approx(1.0)
    assert score_episode(scan, ep, stay, grounding=True, pred_obj_id=str(ep.target_obj_id)).rgs == 1
    assert score_episode(scan, ep, stay, grounding=True, pred_obj_id=None).rgs == 0
    assert score_episode(scan, ep, stay, grounding=True, pred_obj_id=int(ep.target_obj_id) + 1).rgs == 0
    plain = score_episode(scan, ep, stay)
    assert plain.rgs is None and plain.rgspl is None


def test_rgspl_weights_by_the_same_length_as_spl(reverie) -> None:
    data_dir, episodes = reverie
    ep = episodes[1]
    scan = load_scan(data_dir, ep.scan)
    detour = [*ep.gt_path, ep.gt_path[-2], ep.gt_path[-1]]  # reaches the goal the long way
    for mode in ("annotated", "shortest"):
        m = score_episode(scan, ep, detour, reverie_spl=mode, grounding=True, pred_obj_id=ep.target_obj_id)
        assert m.success == 1 and m.rgs == 1
        assert m.rgspl == pytest.approx(m.spl) and m.rgspl < 1.0
        assert m.rgspl == pytest.approx(m.shortest_path_length / max(m.trajectory_length, m.shortest_path_length))


def test_the_summary_has_grounding_keys_only_when_every_episode_grounded(reverie) -> None:
    data_dir, episodes = reverie
    scored = []
    for k, ep in enumerate(episodes):
        scan = load_scan(data_dir, ep.scan)
        pred = ep.target_obj_id if k % 2 == 0 else None
        scored.append(score_episode(scan, ep, list(ep.gt_path), grounding=True, pred_obj_id=pred))
    summary = summarize(scored)
    assert summary["rgs"] == pytest.approx(50.0) and summary["rgspl"] == pytest.approx(50.0)
    assert list(summary)[-2:] == ["rgs", "rgspl"]
    plain = [score_episode(load_scan(data_dir, ep.scan), ep, list(ep.gt_path)) for ep in episodes]
    assert "rgs" not in summarize(plain) and "rgs" not in summarize([*plain[:1], *scored[1:]])


def _write(path: Path, entries: list[dict]) -> Path:
    path.write_text(json.dumps(entries), encoding="utf-8")
    return path


def test_a_submission_with_pred_obj_id_is_scored_for_grounding(reverie, tmp_path: Path) -> None:
    data_dir, episodes = reverie
    entries = [{"instr_id": ep.instr_id, "trajectory": [[vp, 0.0, 0.0] for vp in ep.gt_path]} for ep in episodes]
    entries[0]["predObjId"] = int(episodes[0].target_obj_id)
    entries[1]["predObjId"] = str(episodes[1].target_obj_id)  # the official script compares text
    entries[2]["predObjId"] = None
    submission = parse_submission(_write(tmp_path / "s.json", entries))
    assert submission.pred_obj_ids is not None and submission.pred_obj_ids[episodes[3].instr_id] is None
    ids = [ep.instr_id for ep in episodes]
    report = score_trajectories(
        data_dir,
        "reverie",
        "val_unseen",
        submission.trajectories,
        selected_ids=ids,
        pred_obj_ids=submission.pred_obj_ids,
    )
    assert [m.rgs for m in report.metrics] == [1, 1, 0, 0, 0, 0]
    assert report.summary["rgs"] == pytest.approx(100.0 * 2 / 6) and report.summary["sr"] == 100.0
    navigation = parse_submission(_write(tmp_path / "n.json", entries[3:]))
    assert navigation.pred_obj_ids is None  # no entry carries predObjId: navigation only


@pytest.mark.parametrize("value", ["kitchen", 1.5, True, [3]])
def test_a_malformed_pred_obj_id_is_one_line(reverie, tmp_path: Path, value: object) -> None:
    _, episodes = reverie
    entry = {"instr_id": episodes[0].instr_id, "trajectory": [episodes[0].start_viewpoint], "predObjId": value}
    with pytest.raises(DataError, match="predObjId is .*expected an object id"):
        parse_submission(_write(tmp_path / "bad.json", [entry]))
