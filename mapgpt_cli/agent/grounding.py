"""REVERIE's remote grounding step: where an agent stops, it names one object visible from there.

With `--grounding` the episode loop asks a policy that has a `ground` method (its spec sets
`grounds=True`) once more after it stops, handing it the objects the REVERIE annotations show from
the stop viewpoint. The answer's object id becomes the episode's `pred_obj_id` (the leaderboard's
`predObjId`); its step record is logged after the stop like any other step (action "ground").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from mapgpt_cli.agent.base import StepRecord
from mapgpt_cli.data.objects import ObjectSighting
from mapgpt_cli.records import GROUND_ACTION
from mapgpt_cli.sim.simulator import Simulator

__all__ = [
    "GROUND_ACTION",
    "Grounding",
    "GroundingPolicy",
    "ObjectSighting",
    "ground_extra",
    "ground_record",
    "pred_obj_id",
]


@dataclass(frozen=True)
class Grounding:
    """The object a policy names where it stopped (None: none), and the step record of how it chose."""

    obj_id: str | None
    record: StepRecord | None = None


@runtime_checkable
class GroundingPolicy(Protocol):
    """A policy that can ground: `objects` are the annotated objects visible from where it stopped (maybe none)."""

    async def ground(self, sim: Simulator, step: int, objects: Sequence[ObjectSighting]) -> Grounding: ...


def ground_extra(obj: ObjectSighting | None) -> dict[str, Any]:
    """A grounding step's own fields: the id named (an integer, or None) and its name."""
    extra: dict[str, Any] = {"pred_obj_id": pred_obj_id(obj.obj_id) if obj else None}
    if obj is not None:
        extra["object"] = obj.name
    return extra


def ground_record(step: int, viewpoint: str, obj: ObjectSighting | None) -> StepRecord:
    """The record of a grounding step taken by rule (no model): action "ground", the object in `extra`."""
    return StepRecord(step=step, viewpoint=viewpoint, action=GROUND_ACTION, extra=ground_extra(obj))


def pred_obj_id(obj_id: str | None) -> int | None:
    """The id as the leaderboard writes it, an integer (REVERIE's ids are integers); None stays None."""
    if obj_id is None:
        return None
    try:
        return int(obj_id)
    except ValueError:
        raise ValueError(f"object id {obj_id!r} is not an integer, as REVERIE's annotation ids are") from None
