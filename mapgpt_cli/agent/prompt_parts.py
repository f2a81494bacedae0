"""What a MapGPT prompt's user message shows, as data: kept beside the rendered text by agent/prompts.py.

Whatever the template's wording, these are the facts the text states: the moves (history and
options) with the places on their way and the description shown of each place, the trajectory,
the map's connections, the supplementary places, REVERIE's surroundings and the previous plan.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ShownMove:
    """A move as the prompt states it: direction phrase, place, places passed on the way, the place's text."""

    direction: str  # "turn left to", ... or the template's jump phrase
    place_id: int
    via: tuple[int, ...] = ()
    description: str | None = None  # the text description shown; None when an image or nothing stands for it
    jump: bool = False  # a planning jump to a supplementary place (its direction is the template's word)


@dataclass(frozen=True)
class PromptParts:
    """A user message's content; a section the prompt variant leaves out is None."""

    dataset: str  # the prompt's dataset: r2r or reverie
    instruction: str  # as shown
    step: int
    history: tuple[tuple[int, ShownMove], ...]  # (step, move) of each earlier step
    trajectory: tuple[int, ...] | None  # the places stood on, in order
    connections: tuple[tuple[int, tuple[int, ...]], ...] | None  # the topological map: place, places seen from it
    supplementary: tuple[tuple[int, str | None], ...] | None  # place, its text description (None: image or none)
    surroundings: str | None  # REVERIE
    previous_planning: str | None  # adaptive planning
