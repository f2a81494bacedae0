"""Calibration agents that need no model: oracle, stop, random.

They run through the same loop and write the same run directory as the LLM agent, so their
known scores (oracle SR = SPL = 100, stop NE = mean start-goal distance, random SR about 16 %
on R2R val_unseen) check the whole pipeline.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass

from mapgpt_cli.agent.base import Decision, StepRecord
from mapgpt_cli.agent.grounding import Grounding, ground_record
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.sim.geometry import HEADING_INCREMENT_RAD, discretize_heading
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator, navigable_locations


def goal_for(episode: Episode, scan: Scan) -> str:
    """The viewpoint an oracle walks to: R2R's goal, or REVERIE's nearest target viewpoint."""
    if episode.goal_viewpoints:
        dist = scan.distances_from(episode.start_viewpoint)
        return min(episode.goal_viewpoints, key=lambda vp: (dist[scan.idx(vp)], vp))
    return episode.goal_viewpoint


@dataclass
class _StopPolicy:
    async def decide(self, sim: Simulator, step: int) -> Decision:
        return Decision(stop=True, record=StepRecord(step=step, viewpoint=sim.state.viewpoint, action="stop"))

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        """Names no object: the floor of RGS (0)."""
        return Grounding(None, ground_record(step, sim.state.viewpoint, None))


class StopAgent:
    """Stays at the start."""

    name = "stop"

    def start_episode(self, episode: Episode, scan: Scan) -> _StopPolicy:
        return _StopPolicy()


@dataclass
class _OraclePolicy:
    route: list[str]
    target: str | None = None  # REVERIE's annotated object

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        """Names the annotated target when it is visible from where it stopped, else none."""
        found = next((o for o in objects if o.obj_id == self.target), None)
        return Grounding(found.obj_id if found else None, ground_record(step, sim.state.viewpoint, found))

    async def decide(self, sim: Simulator, step: int) -> Decision:
        here = sim.state.viewpoint
        position = self.route.index(here)
        if position == len(self.route) - 1:
            return Decision(stop=True, record=StepRecord(step=step, viewpoint=here, action="stop"))
        nxt = self.route[position + 1]
        return Decision(
            stop=False,
            path=(nxt,),
            record=StepRecord(step=step, viewpoint=here, action=f"go to {nxt}", moved_to=(nxt,)),
        )


class OracleAgent:
    """Walks the shortest path to the goal and stops there."""

    name = "oracle"

    def start_episode(self, episode: Episode, scan: Scan) -> _OraclePolicy:
        route = scan.shortest_path(episode.start_viewpoint, goal_for(episode, scan))
        return _OraclePolicy(route=route, target=episode.target_obj_id)


@dataclass
class _RandomPolicy:
    scan: Scan
    heading_rad: float
    turns_left: int
    moves_left: int = 5
    iterations_left: int = 30
    ground_rng: random.Random | None = None

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding:
        """Names one of the visible objects uniformly at random (seeded per episode); none when none is visible."""
        assert self.ground_rng is not None
        found = self.ground_rng.choice(list(objects)) if objects else None
        return Grounding(found.obj_id if found else None, ground_record(step, sim.state.viewpoint, found))

    async def decide(self, sim: Simulator, step: int) -> Decision:
        # The official R2R RandomAgent: turn right a random number of 30-degree steps, then go
        # "forward" (the nearest navigable location in view) up to five times, turning right
        # whenever nothing is in view; at most 30 simulator actions. One decision here bundles
        # the turns before a move, since turning does not change the viewpoint.
        here = sim.state.viewpoint
        while self.iterations_left > 0 and self.moves_left > 0:
            self.iterations_left -= 1
            if self.turns_left > 0:
                self.turns_left -= 1
                self.heading_rad = discretize_heading(self.heading_rad + HEADING_INCREMENT_RAD)
                continue
            in_view = navigable_locations(self.scan, here, self.heading_rad, 0.0)
            if len(in_view) > 1:
                self.moves_left -= 1
                nxt = in_view[1].viewpoint
                return Decision(
                    stop=False,
                    path=(nxt,),
                    record=StepRecord(step=step, viewpoint=here, action=f"go forward to {nxt}", moved_to=(nxt,)),
                )
            self.heading_rad = discretize_heading(self.heading_rad + HEADING_INCREMENT_RAD)
        return Decision(stop=True, record=StepRecord(step=step, viewpoint=here, action="stop"))


class RandomAgent:
    """The R2R paper's random baseline, seeded per episode so runs are reproducible and resumable."""

    name = "random"

    def __init__(self, seed: int = 0, *, moves: int = 5, actions: int = 30) -> None:
        self.seed = seed
        self.moves = moves  # the official code's budgets: 5 forward moves within 30 simulator actions
        self.actions = actions

    def start_episode(self, episode: Episode, scan: Scan) -> _RandomPolicy:
        rng = random.Random(f"random-agent:{self.seed}:{episode.instr_id}")
        return _RandomPolicy(
            scan=scan,
            heading_rad=discretize_heading(episode.start_heading_rad),
            turns_left=rng.randrange(12),
            moves_left=self.moves,
            iterations_left=self.actions,
            # Its own stream, so grounding leaves the walk exactly as it is without --grounding.
            ground_rng=random.Random(f"random-ground:{self.seed}:{episode.instr_id}"),
        )
