"""Parity with the compiled Matterport3D Simulator and MapGPT's candidate builder (golden files)."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import NavigableLocation, Simulator, direction_phrase, panorama_candidates


def _lines(path: Path) -> list[dict]:
    with gzip.open(path, "rt") as handle:
        return [json.loads(line) for line in handle]


@pytest.fixture(scope="module")
def navigable_lines(golden_dir: Path) -> list[dict]:
    return _lines(golden_dir / "navigable_sample.jsonl.gz")


@pytest.fixture(scope="module")
def candidate_lines(golden_dir: Path) -> list[dict]:
    return _lines(golden_dir / "candidates_sample.jsonl.gz")


def _ulp32(value: float) -> float:
    return float(np.spacing(np.float32(abs(value))))


def _navigable_mismatches(where: str, mine: list[NavigableLocation], gold: list[dict]) -> list[str]:
    """Ids and order exact; rel_elevation, rel_distance, positions bit-exact; rel_heading within 1 float32 ulp."""
    ids, gold_ids = [m.viewpoint for m in mine], [g["viewpointId"] for g in gold]
    if ids != gold_ids:
        return [f"{where}: navigable {ids} != {gold_ids}"]
    problems = []
    for m, g in zip(mine, gold, strict=False):
        if abs(m.rel_heading_rad - g["rel_heading"]) > _ulp32(g["rel_heading"]):
            problems.append(f"{where} {m.viewpoint}: rel_heading {m.rel_heading_rad!r} != {g['rel_heading']!r}")
        if (m.rel_elevation_rad, m.rel_distance, list(m.position)) != (
            g["rel_elevation"],
            g["rel_distance"],
            g["position"],
        ):
            problems.append(f"{where} {m.viewpoint}: elevation/distance/position {m} != {g}")
    return problems


def _same_state(sim: Simulator, gold: dict) -> bool:
    state = sim.state
    mine = (state.heading_rad, state.elevation_rad, state.view_index)
    want = (gold["heading"], gold["elevation"], gold["viewIndex"])
    # == treats -0.0 and 0.0 alike; the simulator keeps the sign in continuous mode, so compare it too.
    return mine == want and math.copysign(1, mine[0]) == math.copysign(1, want[0])


def test_golden_files_cover_both_modes_and_edge_poses(navigable_lines: list[dict]) -> None:
    kinds = {(r["kind"], r.get("pose_kind"), r["discretized"]) for r in navigable_lines}
    assert ("state", "edge", True) in kinds and ("state", "edge", False) in kinds
    assert ("actions", None, True) in kinds and ("actions", None, False) in kinds
    assert len(navigable_lines) == 815


def test_new_episode_state_and_navigable_locations(data_dir: Path, navigable_lines: list[dict]) -> None:
    problems: list[str] = []
    checked = 0
    for rec in (r for r in navigable_lines if r["kind"] == "state"):
        scan = load_scan(data_dir, rec["scan"])
        sim = Simulator(scan, rec["viewpoint"], rec["heading"], rec["elevation"], discretized=rec["discretized"])
        where = f"line {rec['id']} ({rec['pose_kind']}, h={rec['heading']!r}, e={rec['elevation']!r}, disc={rec['discretized']})"
        if not _same_state(sim, rec["state"]):
            problems.append(f"{where}: state {sim.state} != {rec['state']}")
        problems += _navigable_mismatches(where, sim.navigable, rec["navigable"])
        checked += len(rec["navigable"]) - 1
    assert not problems, f"{len(problems)} mismatches, first: " + "; ".join(problems[:5])
    assert checked > 500  # the sample really exercises neighbours, not only lone viewpoints


def test_make_action_sequences(data_dir: Path, navigable_lines: list[dict]) -> None:
    problems: list[str] = []
    moves = 0
    for rec in (r for r in navigable_lines if r["kind"] == "actions"):
        scan = load_scan(data_dir, rec["scan"])
        sim = Simulator(scan, rec["viewpoint"], rec["heading"], rec["elevation"], discretized=rec["discretized"])
        problems += _navigable_mismatches(f"line {rec['id']} initial", sim.navigable, rec["initial"]["navigable"])
        for t, step in enumerate(rec["steps"]):
            action, want = step["action"], step["state"]
            where = f"line {rec['id']} step {t} {action}"
            state = sim.make_action(action["index"], action["heading"], action["elevation"])
            moves += action["index"] > 0
            if (
                state.viewpoint != want["viewpoint"]
                or state.viewpoint != action["target"]
                or not _same_state(sim, want)
            ):
                problems.append(
                    f"{where}: {state} != {want['viewpoint']} {want['heading']} {want['elevation']} {want['viewIndex']}"
                )
            problems += _navigable_mismatches(where, sim.navigable, want["navigable"])
        assert len(sim.trajectory) == len(rec["steps"]) + 1
    assert not problems, f"{len(problems)} mismatches, first: " + "; ".join(problems[:5])
    assert moves > 50  # actions that change viewpoint, not only turns


def test_panorama_candidates_match_mapgpt(data_dir: Path, candidate_lines: list[dict]) -> None:
    problems: list[str] = []
    total = 0
    for rec in candidate_lines:
        scan = load_scan(data_dir, rec["scan"])
        mine, gold = panorama_candidates(scan, rec["viewpoint"]), rec["candidates"]
        where = f"{rec['scan']}/{rec['viewpoint']}"
        if [c.viewpoint for c in mine] != [g["viewpointId"] for g in gold]:
            problems.append(f"{where}: order {[c.viewpoint for c in mine]} != {[g['viewpointId'] for g in gold]}")
            continue
        for c, g in zip(mine, gold, strict=False):
            total += 1
            exact = (c.view_index, c.heading_rad, c.elevation_rad, c.rel_elevation_rad, list(c.position))
            want = (
                g["pointId"],
                g["absolute_heading"],
                g["absolute_elevation"],
                g["normalized_elevation"],
                g["position"],
            )
            if exact != want:
                problems.append(f"{where} {c.viewpoint}: {exact} != {want}")
            # rel heading is an atan2f result: allow one float32 ulp of the relative part.
            ulp = _ulp32(g["normalized_heading"] - g["absolute_heading"])
            if abs(c.rel_heading_rad - g["normalized_heading"]) > ulp + 1e-15:
                problems.append(
                    f"{where} {c.viewpoint}: normalized_heading {c.rel_heading_rad!r} != {g['normalized_heading']!r}"
                )
            if abs(c.angular_distance_rad - g["distance"]) > ulp + 1e-15:
                problems.append(f"{where} {c.viewpoint}: distance {c.angular_distance_rad!r} != {g['distance']!r}")
            # Relative to the agent's view 12, "heading" / "elevation" are the normalised values.
            if (
                abs(g["heading"] - g["normalized_heading"]) > 1e-12
                or abs(g["elevation"] - g["normalized_elevation"]) > 1e-12
            ):
                problems.append(f"{where}: golden heading/elevation are not relative to view 12")
            phrase = direction_phrase(c.heading_rad, 0.0, c.elevation_rad)
            if phrase != g["action_concept_prev_heading0"] + " to":
                problems.append(f"{where} {c.viewpoint}: phrase {phrase!r} != {g['action_concept_prev_heading0']!r}")
            if not math.isclose(
                c.distance_m, scan.edge_length(rec["viewpoint"], c.viewpoint), rel_tol=0, abs_tol=1e-12
            ):
                problems.append(f"{where} {c.viewpoint}: distance_m {c.distance_m} is not the edge length")
    assert not problems, f"{len(problems)} mismatches, first: " + "; ".join(problems[:5])
    assert total == sum(len(r["candidates"]) for r in candidate_lines) > 300


def test_candidate_view_lists_the_neighbour_at_the_golden_position(data_dir: Path, candidate_lines: list[dict]) -> None:
    """`idx` is the neighbour's place in the chosen view's navigable list: our list agrees."""
    for rec in candidate_lines:
        scan = load_scan(data_dir, rec["scan"])
        for c, g in zip(panorama_candidates(scan, rec["viewpoint"]), rec["candidates"], strict=False):
            in_view = Simulator(scan, rec["viewpoint"], c.heading_rad, c.elevation_rad).navigable
            assert in_view[g["idx"]].viewpoint == c.viewpoint, (rec["viewpoint"], c.viewpoint)


def _official_concept(rel_heading: float, rel_elevation: float) -> str:
    """MapGPT's get_action_concept, comparisons as the official code writes them (no tolerance)."""
    if rel_elevation != 0:
        return "go up" if rel_elevation > 0 else "go down"
    if rel_heading == 0:
        return "go forward"
    half, three_halves = math.pi / 2, math.pi * 3 / 2
    if rel_heading > 0:
        return "turn right" if rel_heading <= half else "turn around" if rel_heading < three_halves else "turn left"
    return "turn left" if rel_heading >= -half else "turn around" if rel_heading > -three_halves else "turn right"


def _simulator_heading_doubles(navigable_lines: list[dict]) -> dict[int, float]:
    """Heading step -> the double the simulator reports in discretised mode (newEpisode and makeAction)."""
    seen: dict[int, set[float]] = {}
    for rec in navigable_lines:
        if not rec["discretized"]:
            continue
        states = [rec["state"]] if rec["kind"] == "state" else [rec["initial"]] + [s["state"] for s in rec["steps"]]
        for state in states:
            seen.setdefault(state["viewIndex"] % 12, set()).add(state["heading"])
    assert sorted(seen) == list(range(12)) and all(len(values) == 1 for values in seen.values())
    return {step: values.pop() for step, values in seen.items()}


def test_direction_phrases_match_the_official_formula_at_all_12_agent_headings(
    data_dir: Path, navigable_lines: list[dict], candidate_lines: list[dict]
) -> None:
    """The official phrase from the golden view headings and the simulator's own heading doubles."""
    headings = _simulator_heading_doubles(navigable_lines)
    problems, quirks, total = [], 0, 0
    for rec in candidate_lines:
        scan = load_scan(data_dir, rec["scan"])
        for step, agent_heading in headings.items():
            sim = Simulator(scan, rec["viewpoint"], agent_heading)
            assert sim.state.heading_rad == agent_heading  # mapgpt's agent holds the simulator's double
            mine = {c.viewpoint: c for c in sim.candidates()}
            for g in rec["candidates"]:
                total += 1
                want = _official_concept(g["absolute_heading"] - agent_heading, g["absolute_elevation"] - 0) + " to"
                if step == 0 and want != g["action_concept_prev_heading0"] + " to":
                    problems.append(f"{rec['viewpoint']}: the formula gives {want!r} at heading 0, golden differs")
                c = mine[g["viewpointId"]]
                got = direction_phrase(c.heading_rad, sim.state.heading_rad, c.elevation_rad)
                if got != want:
                    problems.append(f"{rec['viewpoint']} step {step} -> {g['viewpointId']}: {got!r} != {want!r}")
                exact_quarter = abs(abs(g["absolute_heading"] - agent_heading) - 3 * math.pi / 2) < 1e-9
                quirks += int(exact_quarter and want == "turn around to" and g["absolute_elevation"] == 0)
    assert not problems, f"{len(problems)} of {total} phrases differ, first: " + "; ".join(problems[:5])
    assert total == 12 * sum(len(r["candidates"]) for r in candidate_lines)
    assert quirks > 0  # the sample holds the float quirk: exact 90-degree turns read "turn around"
