"""--grounding with the calibration agents on real REVERIE val_unseen: predObjId logged, exported, scored.

RGS / RGSPL are checked against an independent computation: the annotation files and the
connectivity graphs read here with json alone, and the official rule (REVERIE's eval_release.py:
RGS = str(predObjId) == str(objId); RGSPL = RGS * L / max(length walked, L), L the annotated path's length).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mapgpt_cli.config import AgentConfig, Dataset, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.dry_run import estimate_run
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.export import export_run
from mapgpt_cli.runs.scoring import ScoreOptions, score_path

LIMIT = 40


def _run(tmp_path: Path, data_dir: Path, name: str, **agent: object) -> Path:
    config = RunConfig(
        dataset=Dataset.REVERIE,
        split="val_unseen",
        limit=LIMIT,
        data_dir=data_dir,
        out=tmp_path / name,
        agent=AgentConfig(**agent),  # type: ignore[arg-type]
    )
    execute_run(config)
    return tmp_path / name


def _lines(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]


def _episodes(data_dir: Path) -> dict[str, dict]:
    out = {}
    for item in json.loads((data_dir / "REVERIE" / "REVERIE_val_unseen.json").read_text()):
        for k in range(len(item["instructions"])):
            out[f"{item['id']}_{k}"] = item
    return out


def _positions(data_dir: Path, scan: str) -> dict[str, tuple[float, float, float]]:
    nodes = json.loads((data_dir / "connectivity" / f"{scan}_connectivity.json").read_text())
    return {n["image_id"]: (n["pose"][3], n["pose"][7], n["pose"][11]) for n in nodes}


def _length(path: list[str], positions: dict[str, tuple[float, float, float]]) -> float:
    # Consecutive entries are graph neighbours, so each leg is one edge: its Euclidean length.
    return sum(math.dist(positions[a], positions[b]) for a, b in zip(path, path[1:], strict=False) if a != b)


def _visible(data_dir: Path, scan: str, viewpoint: str) -> set[str]:
    bbox = json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text())
    return {obj for obj, record in bbox.get(viewpoint, {}).items() if record["visible_pos"]}


def test_oracle_grounds_the_target_so_rgs_equals_sr(tmp_path: Path, data_dir: Path) -> None:
    run = _run(tmp_path, data_dir, "oracle", agent="oracle", grounding=True)
    lines = _lines(run)
    assert len(lines) == LIMIT
    episodes = _episodes(data_dir)
    for line in lines:
        assert line["pred_obj_id"] == int(episodes[line["instr_id"]]["objId"])
        assert line["steps"][-1]["action"] == "ground" and line["steps"][-2]["action"] == "stop"
    summary = score_path(run).summary
    assert summary["rgs"] == summary["sr"] == 100.0 and summary["rgspl"] == summary["spl"]
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["config"]["grounding"] is True


def test_random_names_a_visible_object_and_scores_by_the_official_rule(tmp_path: Path, data_dir: Path) -> None:
    run = _run(tmp_path, data_dir, "random", agent="random", seed=5, grounding=True)
    plain = _run(tmp_path, data_dir, "plain", agent="random", seed=5)
    episodes = _episodes(data_dir)
    rgs, rgspl, named = [], [], 0
    plain_walks = {line["instr_id"]: line["trajectory"] for line in _lines(plain)}
    for line in _lines(run):
        item = episodes[line["instr_id"]]
        walk = [entry[0] for entry in line["trajectory"]]
        assert line["trajectory"] == plain_walks[line["instr_id"]]  # grounding leaves the walk as it was
        visible = _visible(data_dir, item["scan"], walk[-1])
        pred = line["pred_obj_id"]
        assert (pred is None) == (not visible)
        if pred is not None:
            named += 1
            assert str(pred) in visible
        positions = _positions(data_dir, item["scan"])
        reference = _length(item["path"], positions)
        hit = int(str(pred) == str(item["objId"]))
        rgs.append(hit)
        rgspl.append(hit * reference / max(_length(walk, positions), reference))
    assert named > LIMIT // 2  # most stops see some object: the check above is not vacuous
    summary = score_path(run).summary
    assert summary["rgs"] == pytest.approx(100.0 * sum(rgs) / len(rgs))
    assert summary["rgspl"] == pytest.approx(100.0 * sum(rgspl) / len(rgspl))
    assert "rgs" not in score_path(plain).summary and "pred_obj_id" not in _lines(plain)[0]

    # The export holds predObjId, and scoring the file gives the run's numbers back.
    out = export_run(run, tmp_path / "random.json", data_dir=data_dir)
    assert out.grounded
    entries = json.loads(out.path.read_text())
    assert {e["instr_id"]: e["predObjId"] for e in entries} == {
        line["instr_id"]: line["pred_obj_id"] for line in _lines(run)
    }
    options = ScoreOptions(dataset="reverie", split="val_unseen", data_dir=data_dir, allow_partial=True)
    assert score_path(out.path, options).summary == pytest.approx(score_path(run).summary)
    navigation = export_run(plain, tmp_path / "plain.json", data_dir=data_dir)
    assert not navigation.grounded and "predObjId" not in json.loads(navigation.path.read_text())[0]


def test_stop_names_nothing(tmp_path: Path, data_dir: Path) -> None:
    run = _run(tmp_path, data_dir, "stop", agent="stop", grounding=True)
    assert {line["pred_obj_id"] for line in _lines(run)} == {None}
    assert score_path(run).summary["rgs"] == 0.0


def test_grounding_is_refused_where_it_cannot_work(data_dir: Path) -> None:
    with pytest.raises(ConfigError, match="agent heuristic has no grounding step"):
        AgentConfig(agent="heuristic", grounding=True)
    with pytest.raises(ConfigError, match="--grounding needs --dataset reverie"):
        RunConfig(split="val_unseen", agent=AgentConfig(agent="oracle", grounding=True))
    plain = RunConfig(dataset=Dataset.REVERIE, split="val_unseen", agent=AgentConfig(agent="oracle"))
    assert "grounding" not in plain.identity()  # runs made before the flag keep their identity and folder


def test_the_dry_run_counts_one_grounding_request_per_episode(data_dir: Path) -> None:
    def estimate(grounding: bool):
        agent = AgentConfig(agent="mapgpt", llm="gpt-4o", observations="text", grounding=grounding)  # type: ignore[arg-type]
        config = RunConfig(dataset=Dataset.REVERIE, split="val_unseen", limit=3, data_dir=data_dir, agent=agent)
        return estimate_run(config)

    without, with_ = estimate(False), estimate(True)
    assert with_.calls.expected == without.calls.expected + 3
    assert with_.calls.low == without.calls.low + 3 and with_.calls.high == without.calls.high + 3
    assert with_.input_tokens.expected > without.input_tokens.expected
    assert any("grounding" in note for note in with_.notes)
