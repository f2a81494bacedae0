"""Every MapGPT prompt is built here: PM(D, I, H_t, O_t, A_t, M_t, P_{t-1}).

D is the task description (system message); the user message holds the instruction I, the
history H_t, the map M_t (trajectory, connectivity or coordinates, supplementary places), the
previous planning P_{t-1} and the action options A_t, whose places carry their observations
O_t (images labelled "Image i" for Place i, or text descriptions).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.agent.observations import (
    NO_DESCRIPTION,
    NO_OBJECTS,
    ImageRef,
    PlaceObservation,
    choose_image_places,
    load_image,
)
from mapgpt_cli.agent.task_description import PromptConfig, answer_schema, task_description
from mapgpt_cli.agent.topo_map import TopologicalMap
from mapgpt_cli.llm.messages import image_part
from mapgpt_cli.llm.types import ChatRequest

INITIAL_HISTORY = "The navigation has just begun, with no history."
INITIAL_PLANNING = "Navigation has just started, with no planning yet."
NO_PLAN = "No plans currently."
NO_SUPPLEMENTARY = "Nothing yet."
STOP = "stop"
JUMP = "go to"  # the direction phrase of a planning jump to a supplementary place


@dataclass(frozen=True)
class CandidateView:
    """A neighbour the agent can move to now, with the direction phrase seen from its heading."""

    place_id: int
    viewpoint: str
    direction: str  # "turn left to", "go forward to", ...


@dataclass(frozen=True)
class HistoryEntry:
    """One earlier step: the action taken (without its label) and the place it led to."""

    step: int
    direction: str  # a direction phrase, or "go to" for a planning jump
    place_id: int
    via: tuple[int, ...] = ()  # places passed on the way during a planning jump
    description: str | None = None  # the place's text observation when the action was taken


@dataclass(frozen=True)
class ActionOption:
    """One lettered option: what the model reads and where choosing it takes the agent."""

    label: str
    text: str  # as shown after the label, e.g. "turn left to Place 3: a hallway, which also includes door"
    action: str  # short form for logs and history, e.g. "turn left to Place 3" or "stop"
    place_id: int | None = None
    viewpoint: str | None = None
    path: tuple[str, ...] = ()  # viewpoints to walk, each adjacent to the one before (the current one first excluded)
    direction: str | None = None

    @property
    def is_stop(self) -> bool:
        return self.place_id is None


@dataclass(frozen=True)
class Prompt:
    """The messages for the API, their sections for logs, and the option table."""

    messages: tuple[dict[str, Any], ...]
    sections: dict[str, str]
    options: tuple[ActionOption, ...]
    images: tuple[ImageRef, ...] = ()
    stop_allowed: bool = False
    response_format: str = "text"
    json_schema: dict[str, Any] | None = field(default=None)

    def option(self, label: str) -> ActionOption | None:
        for option in self.options:
            if option.label == label:
                return option
        return None

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(o.label for o in self.options)

    def request(
        self, model: str, *, temperature: float, max_tokens: int | None, reasoning_effort: str | None = None
    ) -> ChatRequest:
        """The Chat Completions request that asks `model` this prompt, in the prompt's reply format."""
        return ChatRequest(
            model,
            self.messages,
            temperature=temperature,
            max_tokens=max_tokens,
            response_format=self.response_format,
            json_schema=self.json_schema,
            reasoning_effort=reasoning_effort,
        )


def option_label(index: int) -> str:
    """A, B, ..., Z, then AA, AB, ... for long option lists (planning jumps can add many)."""
    if index < 26:
        return chr(65 + index)
    return option_label(index // 26 - 1) + chr(65 + index % 26)


# -- the user message -------------------------------------------------------------------


class _PlaceText:
    """How a place is referred to in this prompt: by its image or by its text description."""

    def __init__(self, topo_map: TopologicalMap, image_ids: set[int]) -> None:
        self.topo_map = topo_map
        self.image_ids = image_ids

    def _suffix(self, place_id: int, description: str | None = None) -> str:
        if place_id in self.image_ids:
            return f", which is corresponding to Image {place_id}"
        if description is not None:
            return f": {description}"
        obs: PlaceObservation | None = self.topo_map.observation(place_id)
        return "" if obs is None else f": {obs.text or NO_DESCRIPTION}"

    def describe(self, place_id: int) -> str:
        """'Place 3, which is corresponding to Image 3' or 'Place 3: a hallway, which also includes door'."""
        return f"Place {place_id}{self._suffix(place_id)}"

    def move(self, direction: str, place_id: int, via: Sequence[int] = (), description: str | None = None) -> str:
        """'turn left to Place 3: ...'; a planning jump names the places on its way ('via Places 4, 1').

        `description` (history) keeps the text seen when the action was taken; without an image
        it replaces the place's latest observation.
        """
        route = f" via Place{'s' if len(via) > 1 else ''} {', '.join(str(i) for i in via)}" if via else ""
        return f"{direction} Place {place_id}{route}{self._suffix(place_id, description)}"


def _image_priority(topo_map: TopologicalMap, candidates: Sequence[CandidateView], config: PromptConfig) -> list[int]:
    if config.observations != "images":
        return []

    def has_image(place_id: int) -> bool:
        obs = topo_map.observation(place_id)
        return obs is not None and obs.image_path is not None

    def recent_first(ids: Sequence[int]) -> list[int]:
        return sorted(ids, key=lambda i: (topo_map.last_seen_step(i), i), reverse=True)

    trajectory_ids = topo_map.trajectory_ids
    visit_order = list(dict.fromkeys(reversed(trajectory_ids)))  # most recent visit first
    chosen = choose_image_places(
        [c.place_id for c in candidates if has_image(c.place_id)],
        [i for i in recent_first(topo_map.supplementary_ids()) if has_image(i)],
        [i for i in visit_order if has_image(i)],
        config.image_limit,
    )
    return sorted(chosen)


def _build_options(
    config: PromptConfig,
    topo_map: TopologicalMap,
    candidates: Sequence[CandidateView],
    step: int,
    places: _PlaceText,
) -> tuple[list[ActionOption], bool]:
    """Stop (from stop_after on), the candidates, and with action planning the reachable supplementary places."""
    moves: list[tuple[str, str, int, tuple[str, ...]]] = []  # direction, option text, place, path
    for cand in candidates:
        moves.append((cand.direction, places.move(cand.direction, cand.place_id), cand.place_id, (cand.viewpoint,)))
    if config.planning == "action":
        here = topo_map.current_viewpoint
        for place_id in topo_map.supplementary_ids():
            route = topo_map.shortest_known_path(here, topo_map.viewpoint_of(place_id))
            if route is None or len(route) < 2:
                continue
            via = [topo_map.place_id(vp) for vp in route[1:-1]]
            moves.append((JUMP, places.move(JUMP, place_id, via), place_id, tuple(route[1:])))
    # With nowhere to go, stopping is the only honest option whatever the step.
    stop_allowed = step >= config.stop_after or not moves
    options: list[ActionOption] = []
    if stop_allowed:
        options.append(ActionOption(label=option_label(0), text=STOP, action=STOP))
    for direction, text, place_id, path in moves:
        options.append(
            ActionOption(
                label=option_label(len(options)),
                text=text,
                action=f"{direction} Place {place_id}",
                place_id=place_id,
                viewpoint=topo_map.viewpoint_of(place_id),
                path=path,
                direction=direction,
            )
        )
    return options, stop_allowed


def history_text(entries: Sequence[HistoryEntry], places: _PlaceText) -> str:
    """H_t: 'step 0: turn left to Place 1, ..., step 1: ...'; H_0 says nothing happened yet."""
    if not entries:
        return INITIAL_HISTORY
    return ", ".join(f"step {e.step}: {places.move(e.direction, e.place_id, e.via, e.description)}" for e in entries)


def build_prompt(
    config: PromptConfig,
    *,
    instruction: str,
    step: int,
    topo_map: TopologicalMap,
    candidates: Sequence[CandidateView],
    history: Sequence[HistoryEntry] = (),
    previous_planning: str | None = None,
    surroundings: str | None = None,
    image_loader: Callable[..., ImageRef] = load_image,  # (place id, image file); a dry run never reads it
) -> Prompt:
    """Build the full prompt for one step; `topo_map` must already hold this step's observations."""
    image_ids = _image_priority(topo_map, candidates, config)
    images = tuple(image_loader(i, topo_map.observation(i).image_path) for i in image_ids)
    places = _PlaceText(topo_map, set(image_ids))
    options, stop_allowed = _build_options(config, topo_map, candidates, step, places)

    sections: dict[str, str] = {"task": task_description(config), "instruction": instruction.strip()}
    sections["history"] = history_text(history, places)
    if config.map_mode != "none":
        sections["trajectory"] = topo_map.trajectory_text()
    if config.map_mode == "topological":
        sections["map"] = "\n".join(topo_map.connectivity_lines())
    elif config.map_mode == "coordinate":
        sections["map"] = "\n".join(topo_map.coordinate_lines())
    if config.map_mode != "none" or config.planning == "action":
        supp = [places.describe(i) for i in topo_map.supplementary_ids()]
        sections["supplementary"] = "\n".join(supp) if supp else NO_SUPPLEMENTARY
    if config.dataset == "reverie":
        sections["surroundings"] = surroundings if surroundings is not None else NO_OBJECTS
    if config.planning == "adaptive":
        sections["previous_planning"] = previous_planning or INITIAL_PLANNING
    sections["action_options"] = "\n".join(f"{o.label}. {o.text}" for o in options)
    if images:
        sections["images"] = "\n".join(f"Image {img.place_id}: {img.path} sha256:{img.sha256}" for img in images)

    user_text = render_user_text(sections, step)
    messages = (
        {"role": "system", "content": sections["task"]},
        {"role": "user", "content": _user_content(user_text, images)},
    )
    json_mode = config.output == "json"
    return Prompt(
        messages=messages,
        sections=sections,
        options=tuple(options),
        images=images,
        stop_allowed=stop_allowed,
        response_format="json_schema" if json_mode else "text",
        json_schema=answer_schema(config, [o.label for o in options]) if json_mode else None,
    )


_USER_LAYOUT = (
    ("instruction", "Instruction: {}"),
    ("history", "History: {}"),
    ("trajectory", "Trajectory: {}"),
    ("map", "Map:\n{}"),
    ("supplementary", "Supplementary Info:\n{}"),
    ("surroundings", "Surroundings: {}"),
    ("previous_planning", "Previous Planning:\n{}"),
)


def render_user_text(sections: dict[str, str], step: int) -> str:
    """The text part of the user message, sections in the paper's order, options one per line."""
    lines = [template.format(sections[key]) for key, template in _USER_LAYOUT if key in sections]
    lines.append(f"Action options (step {step}):\n{sections['action_options']}")
    return "\n".join(lines)


def _user_content(text: str, images: Sequence[ImageRef]) -> str | list[dict[str, Any]]:
    if not images:
        return text
    parts: list[dict[str, Any]] = []
    for img in images:
        parts.append({"type": "text", "text": f"Image {img.place_id}:"})
        parts.append(image_part(img.data_uri, "low"))
    parts.append({"type": "text", "text": text})
    return parts
