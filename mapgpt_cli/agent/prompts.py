"""Every MapGPT prompt is built here: PM(D, I, H_t, O_t, A_t, M_t, P_{t-1}).

D is the task description (system message); the user message holds the instruction I, the
history H_t, the map M_t (trajectory, connectivity or coordinates, supplementary places), the
previous planning P_{t-1} and the action options A_t, whose places carry their observations
O_t (images labelled "Image i" for Place i, or text descriptions). Which parts there are comes
from MapGPTOptions, every word from the prompt template; the request's layout (system message,
then one user message of labelled images and the step text) is fixed here whatever the template.
The prompt also keeps its parts as data (`Prompt.parts`, agent/prompt_parts.py), so a reader such
as the heuristic never parses the wording back.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.observations import (
    NO_DESCRIPTION,
    NO_OBJECTS,
    ImageRef,
    PlaceObservation,
    choose_image_places,
    load_image,
)
from mapgpt_cli.agent.prompt_parts import PromptParts, ShownMove
from mapgpt_cli.agent.prompt_template import Phrases, PromptTemplate, builtin_template
from mapgpt_cli.agent.task_description import answer_schema, task_description
from mapgpt_cli.agent.topo_map import TopologicalMap
from mapgpt_cli.llm.messages import image_part
from mapgpt_cli.llm.types import ChatRequest

# The built-in template's phrases, for callers that name them.
_BUILTIN = builtin_template().phrases
INITIAL_HISTORY = _BUILTIN.initial_history
INITIAL_PLANNING = _BUILTIN.initial_planning
NO_PLAN = _BUILTIN.no_plan
NO_SUPPLEMENTARY = _BUILTIN.no_supplementary
STOP = _BUILTIN.stop
JUMP = _BUILTIN.jump  # the direction phrase of a planning jump to a supplementary place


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
    shown: ShownMove | None = None  # the move as data, as the text shows it; None for stop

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
    parts: PromptParts | None = None  # what the user message shows, as data (None for a hand-made prompt)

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

    def __init__(self, topo_map: TopologicalMap, image_ids: set[int], phrases: Phrases) -> None:
        self.topo_map = topo_map
        self.image_ids = image_ids
        self.phrases = phrases

    def _seen(self, place_id: int, description: str | None = None) -> tuple[str, str | None]:
        """('image' | 'text' | 'plain', the text description): what this prompt shows of the place."""
        if place_id in self.image_ids:
            return "image", None
        if description is not None:
            return "text", description
        obs: PlaceObservation | None = self.topo_map.observation(place_id)
        return ("plain", None) if obs is None else ("text", obs.text or NO_DESCRIPTION)

    def shown(self, place_id: int, description: str | None = None) -> str | None:
        """The text description this prompt shows of the place; None when its image or nothing stands for it."""
        kind, seen = self._seen(place_id, description)
        return seen if kind == "text" else None

    def shown_move(
        self, direction: str, place_id: int, via: Sequence[int] = (), description: str | None = None, *, jump: bool
    ) -> ShownMove:
        """What `move` writes, as data."""
        return ShownMove(direction, place_id, tuple(via), self.shown(place_id, description), jump=jump)

    def describe(self, place_id: int) -> str:
        """'Place 3, which is corresponding to Image 3' or 'Place 3: a hallway, which also includes door'."""
        kind, description = self._seen(place_id)
        phrase = getattr(self.phrases, f"place_{kind}")
        return str(phrase.format(place=place_id, description=description))

    def move(self, direction: str, place_id: int, via: Sequence[int] = (), description: str | None = None) -> str:
        """'turn left to Place 3: ...'; a planning jump names the places on its way ('via Places 4, 1').

        `description` (history) keeps the text seen when the action was taken; without an image
        it replaces the place's latest observation.
        """
        p = self.phrases
        route = ""
        if via:
            route = (p.via_many if len(via) > 1 else p.via_one).format(places=p.via_join.join(str(i) for i in via))
        kind, seen = self._seen(place_id, description)
        phrase = getattr(p, f"move_{kind}")
        return str(phrase.format(direction=direction, place=place_id, via=route, description=seen))


def _image_priority(topo_map: TopologicalMap, candidates: Sequence[CandidateView], config: MapGPTOptions) -> list[int]:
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
        config.prompt_image_limit,
    )
    return sorted(chosen)


def _build_options(
    config: MapGPTOptions,
    topo_map: TopologicalMap,
    candidates: Sequence[CandidateView],
    step: int,
    places: _PlaceText,
) -> tuple[list[ActionOption], bool]:
    """Stop (from stop_after on), the candidates, and with action planning the reachable supplementary places."""
    moves: list[tuple[str, str, int, tuple[str, ...], ShownMove]] = []  # direction, option text, place, path, data
    phrases = places.phrases
    for cand in candidates:
        shown = places.shown_move(cand.direction, cand.place_id, jump=False)
        moves.append(
            (cand.direction, places.move(cand.direction, cand.place_id), cand.place_id, (cand.viewpoint,), shown)
        )
    if config.planning == "action":
        here = topo_map.current_viewpoint
        for place_id in topo_map.supplementary_ids():
            route = topo_map.shortest_known_path(here, topo_map.viewpoint_of(place_id))
            if route is None or len(route) < 2:
                continue
            via = [topo_map.place_id(vp) for vp in route[1:-1]]
            jump = phrases.jump
            shown = places.shown_move(jump, place_id, via, jump=True)
            moves.append((jump, places.move(jump, place_id, via), place_id, tuple(route[1:]), shown))
    # With nowhere to go, stopping is the only honest option whatever the step.
    stop_allowed = step >= config.stop_after or not moves
    options: list[ActionOption] = []
    if stop_allowed:
        options.append(ActionOption(label=option_label(0), text=phrases.stop, action=STOP))
    for direction, text, place_id, path, shown in moves:
        options.append(
            ActionOption(
                label=option_label(len(options)),
                text=text,
                action=f"{direction} Place {place_id}",
                place_id=place_id,
                viewpoint=topo_map.viewpoint_of(place_id),
                path=path,
                direction=direction,
                shown=shown,
            )
        )
    return options, stop_allowed


def history_text(entries: Sequence[HistoryEntry], places: _PlaceText) -> str:
    """H_t: 'step 0: turn left to Place 1, ..., step 1: ...'; H_0 says nothing happened yet."""
    p = places.phrases
    if not entries:
        return p.initial_history
    return p.history_join.join(
        p.history_item.format(step=e.step, action=places.move(e.direction, e.place_id, e.via, e.description))
        for e in entries
    )


def _connections(topo_map: TopologicalMap) -> tuple[tuple[int, tuple[int, ...]], ...]:
    """Each explored place with the places seen from it (the topological map's lines), in order."""
    out = []
    for place_id in topo_map.explored_ids():
        neighbours = topo_map.observed_neighbours(topo_map.viewpoint_of(place_id))
        if neighbours:
            out.append((place_id, tuple(topo_map.place_id(vp) for vp in neighbours)))
    return tuple(out)


def _map_lines(config: MapGPTOptions, p: Phrases, topo_map: TopologicalMap) -> list[str]:
    """M_t's lines: each explored place's neighbours (topological) or each place's position (coordinate)."""
    if config.map_mode == "coordinate":
        return [
            p.coordinate.format(place=c.place_id, x=_metres(c.x_m), y=_metres(c.y_m), z=_metres(c.z_m))
            for c in topo_map.coordinates()
        ]
    return [
        p.connectivity.format(place=place_id, places=p.connectivity_join.join(str(i) for i in ids))
        for place_id, ids in _connections(topo_map)
    ]


def _metres(value: float) -> str:
    return f"{round(value, 1) + 0.0:.1f}"  # + 0.0 turns -0.0 into 0.0


def _listed(items: Sequence[str], item: str, join: str) -> str:
    return join.join(item.format(item=text) for text in items)


def _options_text(template: PromptTemplate, options: Sequence[ActionOption]) -> str:
    lists = template.lists
    shown = [lists.option.format(label=o.label, text=o.text) for o in options]
    # The official code puts the Python list itself into its f-string, so its repr is the text.
    return repr(shown) if lists.options == "python_list" else lists.options_join.join(shown)


def build_prompt(
    config: MapGPTOptions,
    *,
    instruction: str,
    step: int,
    topo_map: TopologicalMap,
    candidates: Sequence[CandidateView],
    history: Sequence[HistoryEntry] = (),
    previous_planning: str | None = None,
    surroundings: str | None = None,
    image_loader: Callable[..., ImageRef] = load_image,  # (place id, image file); a dry run never reads it
    template: PromptTemplate | None = None,  # the wording; None = mapgpt's own
) -> Prompt:
    """Build the full prompt for one step; `topo_map` must already hold this step's observations."""
    template = template or builtin_template()
    p, lists = template.phrases, template.lists
    image_ids = _image_priority(topo_map, candidates, config)
    images = tuple(image_loader(i, topo_map.observation(i).image_path) for i in image_ids)
    places = _PlaceText(topo_map, set(image_ids), p)
    options, stop_allowed = _build_options(config, topo_map, candidates, step, places)
    reverie = config.prompt_dataset == "reverie"

    shown_instruction = instruction.strip() if template.strip_instruction else instruction
    sections: dict[str, str] = {"task": task_description(config, template), "instruction": shown_instruction}
    sections["history"] = history_text(history, places)
    trajectory = connections = supplementary = None
    if config.map_mode != "none":
        trajectory = tuple(topo_map.trajectory_ids)
        sections["trajectory"] = p.trajectory.format(places=p.trajectory_join.join(str(i) for i in trajectory))
        sections["map"] = _listed(_map_lines(config, p, topo_map), lists.map_item, lists.map_join)
        connections = _connections(topo_map) if config.map_mode == "topological" else ()
    if config.map_mode != "none" or config.planning == "action":
        supplementary = tuple((i, places.shown(i)) for i in topo_map.supplementary_ids())
        supp = [places.describe(i) for i, _ in supplementary]
        sections["supplementary"] = (
            _listed(supp, lists.supplementary_item, lists.supplementary_join) if supp else p.no_supplementary
        )
    if reverie:
        sections["surroundings"] = surroundings if surroundings is not None else NO_OBJECTS
    if config.planning == "adaptive":
        sections["previous_planning"] = previous_planning or p.initial_planning
    sections["action_options"] = _options_text(template, options)
    if images:
        sections["images"] = "\n".join(f"Image {img.place_id}: {img.path} sha256:{img.sha256}" for img in images)

    user_text = render_user_text(sections, step, template)
    messages = (
        {"role": "system", "content": sections["task"]},
        {"role": "user", "content": _user_content(user_text, images, p.image_label)},
    )
    parts = PromptParts(
        dataset=config.prompt_dataset,
        instruction=shown_instruction,
        step=step,
        history=tuple(
            (e.step, places.shown_move(e.direction, e.place_id, e.via, e.description, jump=e.direction == p.jump))
            for e in history
        ),
        trajectory=trajectory,
        connections=connections,
        supplementary=supplementary,
        surroundings=sections.get("surroundings"),
        previous_planning=sections.get("previous_planning"),
    )
    json_mode = config.output == "json"
    return Prompt(
        messages=messages,
        sections=sections,
        options=tuple(options),
        images=images,
        stop_allowed=stop_allowed,
        response_format="json_schema" if json_mode else "text",
        json_schema=answer_schema(config, [o.label for o in options], template) if json_mode else None,
        parts=parts,
    )


def render_user_text(sections: dict[str, str], step: int, template: PromptTemplate | None = None) -> str:
    """The text part of the user message: the template's line for each section present, in its order."""
    template = template or builtin_template()
    lines = [line.format(**{key: sections[key], "step": step}) for key, line in template.layout if key in sections]
    return template.user_join.join(lines)


def _user_content(text: str, images: Sequence[ImageRef], image_label: str) -> str | list[dict[str, Any]]:
    if not images:
        return text
    parts: list[dict[str, Any]] = []
    for img in images:
        parts.append({"type": "text", "text": image_label.format(place=img.place_id)})
        parts.append(image_part(img.data_uri, "low"))
    parts.append({"type": "text", "text": text})
    return parts
