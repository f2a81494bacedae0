"""Calibration agents on the real data: the oracle is perfect, random matches the official one."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from mapgpt_cli.agent.baselines import OracleAgent, RandomAgent, StopAgent, _RandomPolicy
from mapgpt_cli.agent.loop import run_episode
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.eval.metrics import score_episode
from mapgpt_cli.sim.geometry import discretize_heading
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator


async def _walks_as(policy, sim: Simulator, expected: list[str]) -> bool:
    """Whether the policy's walk visits exactly `expected`; gives up at the first step that leaves it."""

    def visited() -> list[str]:
        return [vp for vp, _, _ in sim.trajectory]

    for step in range(40):
        if visited() != expected[: len(visited())]:
            return False
        decision = await policy.decide(sim, step)
        if decision.stop:
            break
        for viewpoint in decision.path:
            sim.move_to(viewpoint)
    return visited() == expected


def test_random_policy_reproduces_the_official_random_agent(data_dir: Path, golden_dir: Path) -> None:
    """Given the same number of initial right turns, our walk equals the official trajectory."""
    episodes = {e.instr_id: e for e in load_episodes(data_dir, "r2r", "val_unseen")}
    golden = json.loads((golden_dir / "eval_reference" / "random_official.json").read_text())

    async def count_reproduced() -> int:
        reproduced = 0
        for entry in golden:
            ep = episodes[entry["instr_id"]]
            scan = load_scan(data_dir, ep.scan)
            expected = [entry["trajectory"][0][0]]
            expected += [
                b[0] for a, b in zip(entry["trajectory"], entry["trajectory"][1:], strict=False) if b[0] != a[0]
            ]
            for turns in range(12):
                policy = _RandomPolicy(
                    scan=scan, heading_rad=discretize_heading(ep.start_heading_rad), turns_left=turns
                )
                if await _walks_as(policy, Simulator(scan, ep.start_viewpoint, ep.start_heading_rad), expected):
                    reproduced += 1
                    break
        return reproduced

    assert asyncio.run(count_reproduced()) == len(golden)


def test_random_agent_is_seeded_per_episode(data_dir: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "val_unseen")[:30]

    def trajectories(seed: int) -> list[list[str]]:
        agent = RandomAgent(seed=seed)
        return [
            asyncio.run(run_episode(agent, ep, load_scan(data_dir, ep.scan), max_steps=15)).viewpoints
            for ep in episodes
        ]

    assert trajectories(0) == trajectories(0)
    assert trajectories(0) != trajectories(1)


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_oracle_is_perfect_and_stop_stays(data_dir: Path, dataset: str) -> None:
    episodes = load_episodes(data_dir, dataset, "val_unseen")
    for ep in episodes[::7]:
        scan = load_scan(data_dir, ep.scan)
        run = asyncio.run(run_episode(OracleAgent(), ep, scan, max_steps=40))
        metrics = score_episode(scan, ep, run.viewpoints)
        assert metrics.success == 1 and metrics.spl == pytest.approx(1.0) and metrics.nav_error == pytest.approx(0.0)
        stay = asyncio.run(run_episode(StopAgent(), ep, scan, max_steps=15))
        assert stay.viewpoints == [ep.start_viewpoint]
