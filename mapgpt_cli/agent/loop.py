"""One episode's loop, shared by every agent: decide, log, walk, until stop or max steps."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field, replace
from typing import Any

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT, Agent, Decision, StepRecord
from mapgpt_cli.agent.call_replay import ReplayMismatch, StepReplay, journal_calls, replaying
from mapgpt_cli.agent.grounding import GroundingPolicy, pred_obj_id
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.errors import ConfigError, FatalLLMError, LLMError
from mapgpt_cli.records import ENDED_BY_IMAGE_LIMIT, EpisodeStatus
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import Simulator


@dataclass(frozen=True)
class EpisodeReplay:
    """A fork's first steps: the parent's logged steps, replayed at the model handle before the new config decides.

    `check_requests`: each request must be the parent's (same fingerprint); False when the fork
    changed a prompt flag, and then only the decisions are checked.
    """

    steps: Sequence[Mapping[str, Any]]
    check_requests: bool = True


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


def _replay_of(replay: EpisodeReplay | None, episode: Episode, step: int) -> StepReplay | None:
    if replay is None or step >= len(replay.steps):
        return None
    calls = replay.steps[step].get("model_calls") or ()
    return StepReplay(where=f"episode {episode.instr_id} step {step}", calls=calls, check=replay.check_requests)


def _check_replayed(parent: Mapping[str, Any], answered: StepReplay, decision: Decision) -> None:
    """The replayed step used every logged reply and went where the parent went, or ReplayMismatch."""
    if answered.used < len(answered.calls):
        raise ReplayMismatch(
            f"fork: {answered.where} made {answered.used} of the parent's {len(answered.calls)} model calls; "
            "the agent does not repeat its parent's steps"
        )
    record = decision.record
    went = (record.action, list(record.moved_to)) if record is not None else None
    if went is not None and went != (parent.get("action"), list(parent.get("moved_to") or ())):
        raise ReplayMismatch(
            f"fork: at {answered.where} the parent's reply leads the agent to {went[0]!r}, "
            f"not to the parent's {parent.get('action')!r}; the flags given change what its options mean before --at"
        )


async def run_episode(
    agent: Agent,
    episode: Episode,
    scan: Scan,
    *,
    max_steps: int,
    replay: EpisodeReplay | None = None,
    grounding: ObjectsAt | None = None,
) -> EpisodeRun:
    """Drive one episode; an API error ends it early and is recorded, never raised.

    With `grounding` (--grounding), a policy that stops is asked once more to name one of the
    objects visible where it stopped (agent/grounding.py); an episode that ends otherwise names none.
    The exception is FatalLLMError (an unreachable server, a refused key): it would fail every
    episode alike, so it propagates and stops the run. With `replay` (a fork), the first steps'
    model calls are answered from the parent's log; a step that departs from it raises ReplayMismatch.
    """
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    policy = agent.start_episode(episode, scan)
    steps: list[StepRecord] = []
    status: EpisodeStatus = EpisodeStatus.OK
    error: str | None = None
    ended_by: str | None = None
    stopped_at: int | None = None
    for step in range(max_steps):
        answered = _replay_of(replay, episode, step)
        scope: AbstractContextManager[Any] = replaying(answered) if answered is not None else nullcontext()
        try:
            with journal_calls() as journal, scope:
                decision = await policy.decide(sim, step)
        except LLMError as exc:
            if isinstance(exc, FatalLLMError):
                raise
            status, error = EpisodeStatus.API_ERROR, str(exc)
            steps.append(StepRecord(step=step, viewpoint=sim.state.viewpoint, action="error", error=error))
            break
        if answered is not None and replay is not None:
            _check_replayed(replay.steps[step], answered, decision)
        if decision.record is not None:
            record = replace(decision.record, model_calls=tuple(journal.calls), replayed=answered is not None)
            steps.append(record)
            if record.parse_status.startswith("fallback") and status == EpisodeStatus.OK:
                status = EpisodeStatus.PARSE_FALLBACK
            if record.parse_status == PARSE_IMAGE_LIMIT:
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
            with journal_calls() as journal:
                answer = await policy.ground(sim, stopped_at + 1, objects)
        except LLMError as exc:
            if isinstance(exc, FatalLLMError):
                raise
            status, error = EpisodeStatus.API_ERROR, str(exc)
            steps.append(StepRecord(step=stopped_at + 1, viewpoint=sim.state.viewpoint, action="error", error=error))
        else:
            if answer.record is not None:
                steps.append(replace(answer.record, model_calls=tuple(journal.calls)))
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
