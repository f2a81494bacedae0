"""Outcome classes, tags and step numbers of hand-made episode lines on the demo house (episode 9001_0).

Its route is 057a40b2 -> 28aaca51 -> bb2313f5 -> 31f51707 (the goal). Distances to the goal:
28aaca51 4.42 m, bb2313f5 1.85 m, 1a26f889 3.98 m; 9c9011ef is 2.16 m off the route, 63771407 3.68 m.
"""

from __future__ import annotations

from typing import Any

import pytest

from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import DataError
from mapgpt_cli.eval.outcomes import classify_episode, first_difference, moves
from mapgpt_cli.sim.scan import Scan, load_scan

START, ON_ROUTE, NEAR_GOAL, GOAL = "057a40b2", "28aaca51", "bb2313f5", "31f51707"
PAST_GOAL, BESIDE_ROUTE, OFF_ROUTE = "1a26f889", "9c9011ef", "63771407"


@pytest.fixture(scope="module")
def demo() -> tuple[Scan, Episode]:
    folder = resolve_data_dir(None, split="demo")
    episode = next(ep for ep in load_episodes(folder, "r2r", "demo") if ep.instr_id == "9001_0")
    return load_scan(folder, episode.scan), episode


def full(scan: Scan, short: str) -> str:
    return next(vp for vp in scan.viewpoints if vp.startswith(short))


def line(
    scan: Scan, walks: list[list[str]], *, stop: bool = True, status: str = "ok", **step_fields: Any
) -> dict[str, Any]:
    """An episode line whose k-th step walks walks[k] (short ids), then stops (or not); step_fields[k] extras."""
    here = full(scan, START)
    trajectory, steps = [[here, 0.0, 0.0]], []
    for k, walk in enumerate(walks):
        moved = [full(scan, vp) for vp in walk]
        steps.append({"step": k, "viewpoint": here, "action": "go", "moved_to": moved, "parse_status": "ok"})
        steps[-1].update(step_fields.get(f"s{k}", {}))
        trajectory += [[vp, 0.0, 0.0] for vp in moved]
        here = moved[-1] if moved else here
    if stop:
        steps.append({"step": len(walks), "viewpoint": here, "action": "stop", "moved_to": [], "parse_status": "ok"})
        steps[-1].update(step_fields.get(f"s{len(walks)}", {}))
    return {"instr_id": "9001_0", "status": status, "trajectory": trajectory, "steps": steps, "cost_usd": 0.25}


def test_each_class_in_its_order_of_precedence(demo: tuple[Scan, Episode]) -> None:
    scan, episode = demo
    to_goal = [[ON_ROUTE], [NEAR_GOAL], [GOAL]]
    assert classify_episode(scan, episode, line(scan, to_goal)).outcome == "success"
    # An API error ends the episode: error first, even where it stands at the goal.
    assert classify_episode(scan, episode, line(scan, to_goal, status="api_error")).outcome == "error"
    assert classify_episode(scan, episode, line(scan, to_goal, status="parse_fallback")).outcome == "success"
    passed = line(scan, [[ON_ROUTE], [NEAR_GOAL], [PAST_GOAL]])
    assert classify_episode(scan, episode, passed).outcome == "passed_goal"
    # Passing the goal outranks not stopping.
    assert (
        classify_episode(scan, episode, line(scan, [[ON_ROUTE], [NEAR_GOAL], [PAST_GOAL]], stop=False)).outcome
        == "passed_goal"
    )
    assert classify_episode(scan, episode, line(scan, [[BESIDE_ROUTE], [OFF_ROUTE]], stop=False)).outcome == "no_stop"
    assert classify_episode(scan, episode, line(scan, [[ON_ROUTE]])).outcome == "stopped_early"
    assert classify_episode(scan, episode, line(scan, [[BESIDE_ROUTE]])).outcome == "stopped_early"
    assert classify_episode(scan, episode, line(scan, [[BESIDE_ROUTE], [OFF_ROUTE]])).outcome == "lost"


def test_a_stop_forced_by_the_image_limit_is_no_stop(demo: tuple[Scan, Episode]) -> None:
    scan, episode = demo
    forced = line(scan, [[BESIDE_ROUTE], [OFF_ROUTE]], s2={"parse_status": "image_limit"})
    assert classify_episode(scan, episode, forced).outcome == "no_stop"
    ended = {**line(scan, [[BESIDE_ROUTE], [OFF_ROUTE]]), "ended_by": "image_limit"}
    assert classify_episode(scan, episode, ended).outcome == "no_stop"


def test_step_numbers_and_tags(demo: tuple[Scan, Episode]) -> None:
    scan, episode = demo
    passed = classify_episode(scan, episode, line(scan, [[ON_ROUTE], [NEAR_GOAL], [PAST_GOAL]]))
    assert (passed.left_route_step, passed.closest_step, passed.tags) == (None, 1, ())
    assert passed.closest_m == pytest.approx(1.85, abs=0.01) and passed.final_m == pytest.approx(3.98, abs=0.01)
    assert (passed.steps, passed.cost_usd) == (4, 0.25)
    # Off the route at step 3 for good, after leaving it once at step 1 and coming back.
    wander = [[BESIDE_ROUTE], [OFF_ROUTE], [BESIDE_ROUTE], [OFF_ROUTE]]
    lost = classify_episode(scan, episode, line(scan, wander))
    assert (lost.outcome, lost.left_route_step, lost.tags) == ("lost", 3, ("revisit",))
    still = classify_episode(scan, episode, line(scan, []))
    assert (still.outcome, still.closest_step, still.left_route_step) == ("stopped_early", None, None)


def test_a_planned_jump_and_a_fallback_are_tagged(demo: tuple[Scan, Episode]) -> None:
    scan, episode = demo
    jumped = line(
        scan,
        [[BESIDE_ROUTE, OFF_ROUTE]],
        status="parse_fallback",
        s1={"parse_status": "fallback:no action"},
    )
    outcome = classify_episode(scan, episode, jumped)
    assert (outcome.outcome, outcome.tags, outcome.left_route_step) == ("lost", ("fallback", "backtrack"), 0)


def test_steps_that_do_not_retrace_the_trajectory_are_refused(demo: tuple[Scan, Episode]) -> None:
    scan, episode = demo
    broken = line(scan, [[ON_ROUTE], [NEAR_GOAL]])
    broken["steps"][1]["moved_to"] = []
    with pytest.raises(DataError, match="9001_0: the viewpoints its steps walked are not its trajectory"):
        classify_episode(scan, episode, broken)
    with pytest.raises(DataError, match="no list of steps"):
        classify_episode(scan, episode, {**broken, "steps": None})


def test_first_difference(demo: tuple[Scan, Episode]) -> None:
    scan, _ = demo
    a = moves(line(scan, [[ON_ROUTE], [NEAR_GOAL], [GOAL]]))
    assert first_difference(a, a) is None
    assert first_difference(a, moves(line(scan, [[ON_ROUTE], [NEAR_GOAL], [PAST_GOAL]]))) == 2
    assert first_difference(a, moves(line(scan, [[ON_ROUTE], [NEAR_GOAL], [GOAL]], stop=False))) == 3
    assert first_difference(a, moves(line(scan, [[ON_ROUTE], [NEAR_GOAL]]))) == 2  # a stop where the other moves
