"""The grounding hook of the agent API: any agent whose policy has `ground` can name an object at its stop."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from pathlib import Path

import pytest

from mapgpt_cli.agent.api import Decision, Episode, Grounding, ObjectSighting, Scan, Simulator, ground_record
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.objects import visible_objects
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.scan import load_scan


class _Policy:
    def __init__(self, pick: str) -> None:
        self.pick = pick
        self.offered: tuple[ObjectSighting, ...] = ()

    async def decide(self, sim: Simulator, step: int) -> Decision:
        return Decision(stop=True)

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        self.offered = tuple(objects)
        chosen = objects[-1] if self.pick == "last" else None
        if self.pick == "elsewhere":
            return Grounding("999999")
        return Grounding(chosen.obj_id if chosen else None, ground_record(step, sim.state.viewpoint, chosen))


class _Agent:
    name = "toy-grounder"

    def __init__(self, pick: str) -> None:
        self.policy = _Policy(pick)

    def start_episode(self, episode: Episode, scan: Scan) -> _Policy:
        return self.policy


class _NoHook:
    name = "no-hook"

    def start_episode(self, episode: Episode, scan: Scan) -> object:
        return type("P", (), {"decide": _Policy.decide})()


@pytest.fixture(scope="module")
def stop_with_objects(data_dir: Path):
    for episode in load_episodes(data_dir, "reverie", "val_unseen"):
        objects = visible_objects(data_dir, episode.scan, episode.start_viewpoint)
        if len(objects) >= 2:
            return data_dir, episode, objects
    raise AssertionError("no val_unseen start sees two objects")


def test_a_plugin_policy_grounds_among_the_objects_visible_at_its_stop(stop_with_objects) -> None:
    data_dir, episode, objects = stop_with_objects
    agent = _Agent("last")
    scan = load_scan(data_dir, episode.scan)
    run = asyncio.run(
        run_episode(agent, episode, scan, max_steps=3, grounding=lambda vp: visible_objects(data_dir, episode.scan, vp))
    )
    assert agent.policy.offered == objects
    assert run.grounded and run.pred_obj_id == int(objects[-1].obj_id)
    assert run.steps[-1].action == "ground" and run.steps[-1].extra["object"] == objects[-1].name
    without = asyncio.run(run_episode(_Agent("last"), episode, scan, max_steps=3))
    assert not without.grounded and without.pred_obj_id is None and without.steps == []


def test_naming_an_object_not_in_view_or_having_no_hook_is_one_line(stop_with_objects) -> None:
    data_dir, episode, _ = stop_with_objects
    scan = load_scan(data_dir, episode.scan)

    def objects_at(vp: str) -> tuple[ObjectSighting, ...]:
        return visible_objects(data_dir, episode.scan, vp)

    with pytest.raises(ConfigError, match="named object 999999, not visible"):
        asyncio.run(run_episode(_Agent("elsewhere"), episode, scan, max_steps=3, grounding=objects_at))
    with pytest.raises(ConfigError, match="agent no-hook runs with --grounding, but its policy has no ground"):
        asyncio.run(run_episode(_NoHook(), episode, scan, max_steps=3, grounding=objects_at))  # type: ignore[arg-type]
