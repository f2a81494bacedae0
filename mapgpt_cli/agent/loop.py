"""One episode's loop, shared by every agent: decide, log, walk, until stop or max steps."""

from __future__ import annotations

from dataclasses import dataclass, field

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT, Agent, StepRecord
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import FatalLLMError, LLMError
from mapgpt_cli.records import ENDED_BY_IMAGE_LIMIT, EpisodeStatus
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator


@dataclass(frozen=True)
class EpisodeRun:
    """What an agent did in one episode, before scoring."""

    episode: Episode
    trajectory: list[tuple[str, float, float]]  # (viewpoint, heading_rad, elevation_rad), start first
    steps: list[StepRecord] = field(default_factory=list)
    status: EpisodeStatus = EpisodeStatus.OK
    error: str | None = None
    ended_by: str | None = None  # ENDED_BY_IMAGE_LIMIT; None for a stop, the step limit or an API error

    @property
    def viewpoints(self) -> list[str]:
        return [vp for vp, _, _ in self.trajectory]


async def run_episode(agent: Agent, episode: Episode, scan: Scan, *, max_steps: int) -> EpisodeRun:
    """Drive one episode; an API error ends it early and is recorded, never raised.

    The exception is FatalLLMError (an unreachable server, a refused key): it would fail every
    episode alike, so it propagates and stops the run.
    """
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    policy = agent.start_episode(episode, scan)
    steps: list[StepRecord] = []
    status: EpisodeStatus = EpisodeStatus.OK
    error: str | None = None
    ended_by: str | None = None
    for step in range(max_steps):
        try:
            decision = await policy.decide(sim, step)
        except LLMError as exc:
            if isinstance(exc, FatalLLMError):
                raise
            status, error = EpisodeStatus.API_ERROR, str(exc)
            steps.append(StepRecord(step=step, viewpoint=sim.state.viewpoint, action="error", error=error))
            break
        if decision.record is not None:
            steps.append(decision.record)
            if decision.record.parse_status.startswith("fallback") and status == EpisodeStatus.OK:
                status = EpisodeStatus.PARSE_FALLBACK
            if decision.record.parse_status == PARSE_IMAGE_LIMIT:
                ended_by = ENDED_BY_IMAGE_LIMIT
        if decision.stop:
            break
        for viewpoint in decision.path:
            sim.move_to(viewpoint)
    return EpisodeRun(
        episode=episode, trajectory=list(sim.trajectory), steps=steps, status=status, error=error, ended_by=ended_by
    )
