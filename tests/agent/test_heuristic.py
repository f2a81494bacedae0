"""The heuristic backend: reads MapGPT prompts, answers in the LLM format, navigates better than random."""

from __future__ import annotations

import asyncio
import json
import re

import pytest

from mapgpt_cli.agent.baselines import RandomAgent
from mapgpt_cli.agent.heuristic import (
    MODEL_NAME,
    HeuristicBackend,
    HeuristicState,
    analyse_instruction,
    content_stems,
    direction_cue,
    heuristic_agent,
    read_prompt,
    reply_for,
    target_stems,
)
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.agent.mapgpt import MapGPTAgent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.parse import parse_reply
from mapgpt_cli.agent.prompts import render_user_text
from mapgpt_cli.agent.task_description import task_description
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.eval.metrics import score_episode
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.llm import ChatRequest, ChatResponse
from mapgpt_cli.records import EpisodeStatus
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator

MAX_STEPS = 15


@pytest.fixture(scope="module")
def r2r_episodes(data_dir):
    return load_episodes(data_dir, "r2r", "val_unseen")


@pytest.fixture(scope="module")
def reverie_episodes(data_dir):
    return load_episodes(data_dir, "reverie", "val_unseen")


def _spread(episodes, count):
    """`count` episodes spread evenly over the split (so over its scans), always the same ones."""
    return episodes[:: len(episodes) // count][:count]


async def _run_all(agent, episodes, data_dir):
    scans = {}
    runs = []
    for episode in episodes:
        scan = scans.setdefault(episode.scan, load_scan(data_dir, episode.scan))
        runs.append(run_episode(agent, episode, scan, max_steps=MAX_STEPS))
    return list(zip(await asyncio.gather(*runs), (scans[e.scan] for e in episodes), strict=False))


def _run(agent, episodes, data_dir):
    return asyncio.run(_run_all(agent, episodes, data_dir))


def _messages(dataset: str, sections: dict[str, str], step: int) -> tuple[dict, ...]:
    """A prompt in the real layout (system message and section order) from hand-written sections."""
    config = MapGPTOptions(dataset=dataset, observations="text")
    return (
        {"role": "system", "content": task_description(config)},
        {"role": "user", "content": render_user_text(sections, step)},
    )


# -- the agent as the pipeline sees it --------------------------------------------------


def test_heuristic_agent_is_mapgpt_with_text_observations_and_output(data_dir):
    agent = heuristic_agent(data_dir, "reverie")
    assert isinstance(agent, MapGPTAgent) and isinstance(agent.backend, HeuristicBackend)
    config = agent.options
    assert (agent.model, config.observations, config.output, config.dataset) == (MODEL_NAME, "text", "text", "reverie")
    overridden = heuristic_agent(data_dir, "r2r", map_mode="none", planning=None, stop_after=0)
    assert overridden.options.map_mode == "none" and overridden.options.planning == "adaptive"
    assert overridden.options.stop_after == 0


def test_backend_response_has_no_tokens_cache_or_retries():
    sections = {
        "instruction": "Walk forward and stop at the bed.",
        "history": "The navigation has just begun, with no history.",
        "trajectory": "Place 0",
        "map": "Place 0 is connected with Places 1, 2",
        "supplementary": "Nothing yet.",
        "previous_planning": "Navigation has just started, with no planning yet.",
        "action_options": "A. turn left to Place 1: a view which includes bed\nB. go forward to Place 2: no description available",
    }
    request = ChatRequest(model=MODEL_NAME, messages=_messages("r2r", sections, 0))
    response = asyncio.run(HeuristicBackend().complete(request))
    assert isinstance(response, ChatResponse)
    assert response.prompt_tokens is None and response.completion_tokens is None
    assert response.cache_hit is False and response.retries == 0 and response.raw == {}
    assert response.response_format_used == "text" and response.latency_s >= 0
    lines = response.text.splitlines()
    assert [line.split(":")[0] for line in lines] == ["Thought", "Distance", "New Planning", "Action"]


def test_runs_are_deterministic_and_every_reply_parses(data_dir, r2r_episodes, reverie_episodes):
    sample = [("r2r", e) for e in _spread(r2r_episodes, 6)] + [("reverie", e) for e in _spread(reverie_episodes, 6)]
    first, second = [], []
    for dataset in ("r2r", "reverie"):
        episodes = [e for d, e in sample if d == dataset]
        first += _run(heuristic_agent(data_dir, dataset), episodes, data_dir)
        second += _run(heuristic_agent(data_dir, dataset), episodes, data_dir)
    for (run, _), (again, _) in zip(first, second, strict=False):
        assert run.trajectory == again.trajectory
        assert [s.raw_reply for s in run.steps] == [s.raw_reply for s in again.steps]
        assert run.status == EpisodeStatus.OK
        assert all(step.parse_status == "ok" for step in run.steps)
        # Every episode ends by choosing stop, well before the step limit.
        assert run.steps[-1].action == "stop" and len(run.steps) < MAX_STEPS
        for step in run.steps:
            reply = step.raw_reply
            assert reply.startswith("Thought: ") and re.search(r"\nAction: [A-Z]+$", reply)
            assert ("\nDistance: " in reply) == (run.episode.dataset == "r2r")
            # The state written at one step is the Previous Planning of the next.
            assert HeuristicState.read(step.plan) is not None
        plans = [s.plan for s in run.steps]
        assert [s.prompt["previous_planning"] for s in run.steps[1:]] == plans[:-1]


def test_json_output_and_map_ablations_still_parse(data_dir, reverie_episodes):
    episodes = _spread(reverie_episodes, 4)
    for overrides in ({"output": "json"}, {"map_mode": "none", "planning": "none"}, {"planning": "action"}):
        for run, _ in _run(heuristic_agent(data_dir, "reverie", **overrides), episodes, data_dir):
            assert run.status == EpisodeStatus.OK, overrides
            assert all(step.parse_status == "ok" for step in run.steps), overrides
            if overrides.get("output") == "json":
                assert set(json.loads(run.steps[0].raw_reply)) == {"thought", "new_planning", "action"}


def test_read_prompt_recovers_the_options_and_map_of_a_real_prompt(data_dir, reverie_episodes):
    episode = _spread(reverie_episodes, 10)[3]
    scan = load_scan(data_dir, episode.scan)
    agent = heuristic_agent(data_dir, "reverie")
    policy = agent.start_episode(episode, scan)
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    for step in range(4):
        decision = asyncio.run(policy.decide(sim, step))
        prompt = policy.last_prompt
        view = read_prompt(prompt.messages)
        assert view.dataset == "reverie" and view.step == step and view.instruction == episode.instruction
        assert [(o.label, o.place_id, o.direction) for o in view.options] == [
            (o.label, o.place_id, o.direction[: -len(" to")] if o.direction else None) for o in prompt.options
        ]
        assert list(view.trajectory) == policy.topo_map.trajectory_ids
        assert set(view.supplementary) == set(policy.topo_map.supplementary_ids())
        assert view.surroundings == prompt.sections["surroundings"]
        if decision.stop:
            break
        for viewpoint in decision.path:
            sim.move_to(viewpoint)


# -- reading instructions ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("instruction", "target"),
    [
        ("Go to the lounge with green walls and polish the candle on the right", {"candle"}),
        ("Go to the kitchen and turn on the light above the sink", {"light"}),
        ("Go to the lounge and collect the small navy cushion on the chair and bring it to me", {"navy", "pillow"}),
        ("Go to the living room and clean the top of the side table next to the small couch", {"side", "table"}),
        ("Dust off the chandelier in the dining room with five windows", {"chandelier"}),
        ("Go to the bathroom and empty the trashcan near the sink", {"trash"}),
    ],
)
def test_target_is_the_object_of_the_task_verb(instruction, target):
    assert target_stems(instruction) == target


def test_clauses_carry_direction_cues_in_order():
    plan = analyse_instruction(
        "Turn around and walk up the stairs. At the top, turn left, go past the couch on your right and stop by the bed.",
        "r2r",
    )
    # "go past the couch on your right": a clause ending on a side heads that way.
    assert [c.cue for c in plan.clauses] == ["around", "up", None, "left", "right", None]
    assert plan.clauses[-1].is_stop and "bed" in plan.goal_landmarks
    assert "couch" in plan.clauses[4].landmarks
    assert (
        direction_cue("the door on your left by the stairs") is None and direction_cue("make a sharp right") == "right"
    )
    assert direction_cue("walk down the stairs") == "down" and direction_cue("walk down the hallway") is None
    # Rooms stand for the objects that suggest them.
    assert {"bed", "pillow"} <= analyse_instruction("Walk into the bedroom and stop.", "r2r").landmarks


# -- stopping and backtracking -----------------------------------------------------------

_REVERIE_SECTIONS = {
    "instruction": "Go to the lounge and polish the candle on the table",
    "history": "step 0: turn left to Place 1: a view which includes chair, step 1: go forward to Place 4: no description available, "
    "step 2: turn right to Place 5: a view which includes table",
    "trajectory": "Place 0 1 4 5",
    "map": "Place 0 is connected with Places 1, 2\nPlace 1 is connected with Places 0, 3, 4\n"
    "Place 4 is connected with Places 1, 5\nPlace 5 is connected with Places 4, 6",
    "supplementary": "Place 2: no description available\nPlace 3: a view which includes lamp",
    "previous_planning": "Explore. [state: clause=0; goal=none; target_at=none; maybe_at=none; stay=0]",
    "action_options": "A. stop\nB. turn around to Place 4: no description available\nC. go forward to Place 6: a view which includes couch",
}


def _choice(dataset, sections, step):
    messages = _messages(dataset, sections, step)
    reply = reply_for(messages)
    view = read_prompt(messages)
    parsed = parse_reply(reply, view.options, stop_allowed=view.stop_option is not None)
    assert parsed.ok, reply
    return next(o for o in view.options if o.label == parsed.label), parsed


def test_reverie_stops_when_the_target_is_among_the_surroundings():
    seen = dict(_REVERIE_SECTIONS, surroundings="couch, table, candle, picture")
    option, parsed = _choice("reverie", seen, 3)
    assert option.is_stop
    not_seen = dict(_REVERIE_SECTIONS, surroundings="couch, table, picture")
    option, _ = _choice("reverie", not_seen, 3)
    assert option.place_id == 6  # the unexplored place, not back to Place 4
    # Seen before stopping is offered: the place is remembered (to be walked back to later).
    early = dict(seen, action_options=seen["action_options"].replace("A. stop\nB.", "A.").replace("\nC.", "\nB."))
    option, parsed = _choice("reverie", early, 2)
    assert not option.is_stop and HeuristicState.read(parsed.plan).target_at == 5


def _decide_at(data_dir, episode, walk):
    """The heuristic's decision after walking `walk` (the test drives the simulator; the heuristic reads the prompt)."""
    scan = load_scan(data_dir, episode.scan)
    policy = heuristic_agent(data_dir, "reverie", stop_after=0).start_episode(episode, scan)
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    for viewpoint in walk:
        sim.move_to(viewpoint)
    decision = asyncio.run(policy.decide(sim, len(walk)))
    return decision, policy.last_prompt.sections["surroundings"]


def test_reverie_stops_at_real_goal_viewpoints_and_not_at_the_start(data_dir, reverie_episodes):
    stops = {"goal": 0, "start": 0}
    for episode in _spread(reverie_episodes, 40):
        assert episode.start_viewpoint not in episode.goal_viewpoints
        target = target_stems(episode.instruction)
        for where, walk in (("goal", episode.gt_path[1:]), ("start", ())):
            decision, surroundings = _decide_at(data_dir, episode, walk)
            if decision.stop:
                stops[where] += 1
                # It stops only where some object of the surroundings is named like the target.
                assert target & set(content_stems(surroundings)), (where, episode.instruction, surroundings)
    assert stops["goal"] >= 12 and stops["start"] <= stops["goal"] // 3, stops


def test_backtracks_along_the_map_when_every_option_is_explored():
    # Place 2 is a dead end; Place 3, seen from Place 0, shows the target: walk 2 -> 1 -> 0 -> 3.
    sections = {
        "instruction": "Go to the bedroom and fluff the pillow on the bed",
        "history": "step 0: turn left to Place 1: no description available, step 1: go forward to Place 2: a view which includes lamp",
        "trajectory": "Place 0 1 2",
        "map": "Place 0 is connected with Places 1, 3\nPlace 1 is connected with Places 0, 2, 4\nPlace 2 is connected with Places 1",
        "supplementary": "Place 3: a view which includes bed, pillow\nPlace 4: a view which includes chair",
        "surroundings": "lamp",
        "previous_planning": "Explore. [state: clause=0; goal=none; target_at=none; maybe_at=none; stay=0]",
        "action_options": "A. turn around to Place 1: no description available",
    }
    option, parsed = _choice("reverie", sections, 2)
    assert option.place_id == 1 and HeuristicState.read(parsed.plan).goal == 3
    # Back at Place 1, the unexplored Place 4 next to it comes before the walk back...
    at_one = dict(
        sections,
        history=sections["history"] + ", step 2: turn around to Place 1: no description available",
        trajectory="Place 0 1 2 1",
        supplementary="Place 3: a view which includes bed, pillow",
        previous_planning=parsed.plan,
        action_options="A. stop\nB. turn around to Place 0: no description available\n"
        "C. turn around to Place 2: a view which includes lamp\nD. turn right to Place 4: a view which includes chair",
    )
    option, _ = _choice("reverie", at_one, 3)
    assert option.place_id == 4
    # ...and with Place 4 explored too, the walk goes on to Place 0, on the way to Place 3, then into it.
    option, parsed = _choice("reverie", dict(at_one, trajectory="Place 0 1 2 1 4 1"), 5)
    assert option.place_id == 0 and HeuristicState.read(parsed.plan).goal == 3
    at_zero = dict(
        at_one,
        trajectory="Place 0 1 2 1 4 1 0",
        previous_planning=parsed.plan,
        action_options="A. stop\nB. turn around to Place 1: no description available\n"
        "C. turn left to Place 3: a view which includes bed, pillow",
    )
    option, _ = _choice("reverie", at_zero, 6)
    assert option.place_id == 3


def test_real_backtracking_walks_known_edges_to_the_place_it_aimed_for(data_dir, reverie_episodes):
    runs = _run(heuristic_agent(data_dir, "reverie"), _spread(reverie_episodes, 30), data_dir)
    started = reached = 0
    for run, scan in runs:
        score_episode(scan, run.episode, run.viewpoints)  # raises unless every move follows a graph edge
        for k, step in enumerate(run.steps):
            goal = HeuristicState.read(step.plan).goal
            previous = HeuristicState.read(run.steps[k - 1].plan).goal if k else None
            if goal is not None and previous is None:
                started += 1
                # The walk back ends at its goal unless something new turns up on the way.
                later = [s.prompt["trajectory"].split()[-1] for s in run.steps[k + 1 :]]
                reached += str(goal) in later
    assert started >= 5 and 2 * reached >= started, (started, reached)


# -- better than random -------------------------------------------------------------------


@pytest.mark.parametrize(("dataset", "margin"), [("r2r", 10.0), ("reverie", 5.0)])
def test_beats_random_on_100_val_unseen_episodes(data_dir, r2r_episodes, reverie_episodes, dataset, margin):
    episodes = _spread(r2r_episodes if dataset == "r2r" else reverie_episodes, 100)
    scores = {}
    for name, agent in (("heuristic", heuristic_agent(data_dir, dataset)), ("random", RandomAgent(seed=0))):
        results = _run(agent, episodes, data_dir)
        scores[name] = summarize([score_episode(scan, run.episode, run.viewpoints) for run, scan in results])
    assert scores["heuristic"]["sr"] >= scores["random"]["sr"] + margin, scores
    assert scores["heuristic"]["spl"] > scores["random"]["spl"], scores
