"""One episode's loop, shared by every agent: decide, log, walk, until stop or max steps."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT, Agent, StepRecord
from mapgpt_cli.agent.grounding import GroundingPolicy, pred_obj_id
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.errors import ConfigError, FatalLLMError, LLMError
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
    grounded: bool = False  # the run grounds (--grounding): pred_obj_id is the episode's answer, None = none named
    pred_obj_id: int | None = None

    @property
    def viewpoints(self) -> list[str]:
        return [vp for vp, _, _ in self.trajectory]


# The objects visible from a viewpoint of the episode's scan (data/objects.visible_objects bound to the data folder).
ObjectsAt = Callable[[str], Sequence[ObjectSighting]]


async def run_episode(
    agent: Agent, episode: Episode, scan: Scan, *, max_steps: int, grounding: ObjectsAt | None = None
) -> EpisodeRun:
    """Drive one episode; an API error ends it early and is recorded, never raised.

    With `grounding` (--grounding), a policy that stops is asked once more to name one of the
    objects visible where it stopped (agent/grounding.py); an episode that ends otherwise names none.
    The exception is FatalLLMError (an unreachable server, a refused key): it would fail every
    episode alike, so it propagates and stops the run.
    """
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    policy = agent.start_episode(episode, scan)
    steps: list[StepRecord] = []
    status: EpisodeStatus = EpisodeStatus.OK
    error: str | None = None
    ended_by: str | None = None
    stopped_at: int | None = None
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
            stopped_at = step
            break
        for viewpoint in decision.path:
            sim.move_to(viewpoint)
    named: int | None = None
    if grounding is not None and stopped_at is not None:
        if not isinstance(policy, GroundingPolicy):
            raise ConfigError(f"agent {agent.name} runs with --grounding, but its policy has no ground() method")
        objects = tuple(grounding(sim.state.viewpoint))
        try:
            answer = await policy.ground(sim, stopped_at + 1, objects)
        except LLMError as exc:
            if isinstance(exc, FatalLLMError):
                raise
            status, error = EpisodeStatus.API_ERROR, str(exc)
            steps.append(StepRecord(step=stopped_at + 1, viewpoint=sim.state.viewpoint, action="error", error=error))
        else:
            if answer.record is not None:
                steps.append(answer.record)
                if answer.record.parse_status.startswith("fallback") and status == EpisodeStatus.OK:
                    status = EpisodeStatus.PARSE_FALLBACK
            if answer.obj_id is not None and answer.obj_id not in {o.obj_id for o in objects}:
                # The annotations define what is visible there: a name from elsewhere is a bug of the agent.
                raise ConfigError(f"agent {agent.name} named object {answer.obj_id}, not visible from where it stopped")
            named = pred_obj_id(answer.obj_id)
    return EpisodeRun(
        episode=episode,
        trajectory=list(sim.trajectory),
        steps=steps,
        status=status,
        error=error,
        ended_by=ended_by,
        grounded=grounding is not None,
        pred_obj_id=named,
    )
