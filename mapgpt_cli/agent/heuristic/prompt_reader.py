"""What the heuristic sees of a MapGPT prompt: its parts as data (`view_of`), or read back from its text.

`view_of` takes the parts the prompt builder keeps (agent/prompt_parts.py), so any template's
wording drives the heuristic alike; `read_prompt` parses the built-in wording back from the
messages, for a prompt that arrives as text only (a loopback server, a hand-written prompt).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mapgpt_cli.agent.action_options import parse_action_options
from mapgpt_cli.agent.prompt_parts import ShownMove
from mapgpt_cli.agent.prompts import Prompt
from mapgpt_cli.llm.messages import message_text

# -- reading the prompt ---------------------------------------------------------------


@dataclass(frozen=True)
class PromptOption:
    """One lettered option as the prompt shows it."""

    label: str
    text: str
    is_stop: bool = False
    direction: str | None = None  # "turn left", "go forward", ..., "go" for a planning jump
    place_id: int | None = None  # None for stop, and for a move whose text could not be read
    via: tuple[int, ...] = ()
    description: str | None = None


@dataclass(frozen=True)
class PastStep:
    """One History entry: the action's direction, the place it led to and the places passed on the way."""

    step: int
    direction: str
    place_id: int
    via: tuple[int, ...]
    description: str | None


@dataclass(frozen=True)
class PromptView:
    """Everything the heuristic uses, read back from the prompt's text."""

    dataset: str  # "r2r" or "reverie"
    instruction: str
    step: int
    options: tuple[PromptOption, ...]
    history: tuple[PastStep, ...] = ()
    trajectory: tuple[int, ...] = (0,)
    connections: Mapping[int, tuple[int, ...]] = field(default_factory=dict)
    supplementary: Mapping[int, str | None] = field(default_factory=dict)
    surroundings: str | None = None
    previous_planning: str | None = None
    has_planning: bool = False

    @property
    def here(self) -> int:
        return self.trajectory[-1]

    @property
    def visited(self) -> set[int]:
        return set(self.trajectory)

    @property
    def moves(self) -> int:
        """How many places the agent has moved through (a planning jump counts each place on its way)."""
        return len(self.trajectory) - 1

    @property
    def stop_option(self) -> PromptOption | None:
        return next((o for o in self.options if o.is_stop), None)

    def known_graph(self) -> dict[int, set[int]]:
        """Undirected adjacency from the Map lines, with the options' places joined to the current place."""
        graph: dict[int, set[int]] = {}
        for a, nbrs in self.connections.items():
            for b in nbrs:
                graph.setdefault(a, set()).add(b)
                graph.setdefault(b, set()).add(a)
        for option in self.options:
            if option.place_id is not None and not option.via:
                graph.setdefault(self.here, set()).add(option.place_id)
                graph.setdefault(option.place_id, set()).add(self.here)
        return graph


_HEADERS = (
    ("instruction", "Instruction:"),
    ("history", "History:"),
    ("trajectory", "Trajectory:"),
    ("map", "Map:"),
    ("supplementary", "Supplementary Info:"),
    ("surroundings", "Surroundings:"),
    ("previous_planning", "Previous Planning:"),
    ("options", "Action options (step"),
)
_MOVE_TEXT = re.compile(
    r"^(?P<dir>[a-z ]+?) to Place (?P<place>\d+)(?: via Places? (?P<via>\d+(?:, \d+)*))?"
    r"(?::\s?(?P<desc>.*)|, which is corresponding to Image \d+)?$"
)
_HISTORY_STEP = re.compile(r"(?:^|, )step (\d+): ([a-z ]+?) to Place (\d+)(?: via Places? (\d+(?:, \d+)*))?")
_CONNECTION = re.compile(r"^Place (\d+) is connected with Places? (\d+(?:, \d+)*)$")
_SUPPLEMENTARY = re.compile(r"^Place (\d+)(?:: (.*)|, which is corresponding to Image \d+)?$")
_STEP_NUMBER = re.compile(r"^Action options \(step (\d+)\):", re.M)


def _sections(user_text: str) -> dict[str, str]:
    """Section name -> its text, splitting at the headers that start a line."""
    marks: list[tuple[int, int, str]] = []
    for name, header in _HEADERS:
        match = re.search(r"(?m)^" + re.escape(header), user_text)
        if match:
            marks.append((match.start(), match.end(), name))
    marks.sort()
    out: dict[str, str] = {}
    for k, (_, end, name) in enumerate(marks):
        stop = marks[k + 1][0] if k + 1 < len(marks) else len(user_text)
        out[name] = user_text[end:stop].strip()
    return out


def _parse_option(label: str, text: str) -> PromptOption:
    if text.strip().lower() == "stop":
        return PromptOption(label=label, text=text, is_stop=True)
    match = _MOVE_TEXT.match(text.strip())
    if match is None:
        return PromptOption(label=label, text=text)
    via = tuple(int(v) for v in match.group("via").split(", ")) if match.group("via") else ()
    return PromptOption(
        label=label,
        text=text,
        direction=match.group("dir").strip(),
        place_id=int(match.group("place")),
        via=via,
        description=match.group("desc"),
    )


def _parse_history(text: str) -> tuple[PastStep, ...]:
    matches = list(_HISTORY_STEP.finditer(text))
    steps = []
    for k, match in enumerate(matches):
        end = matches[k + 1].start() if k + 1 < len(matches) else len(text)
        rest = text[match.end() : end]
        description = rest[2:].strip() if rest.startswith(": ") else None
        via = tuple(int(v) for v in match.group(4).split(", ")) if match.group(4) else ()
        steps.append(PastStep(int(match.group(1)), match.group(2).strip(), int(match.group(3)), via, description))
    return tuple(steps)


def read_prompt(messages: Sequence[Mapping[str, Any]]) -> PromptView:
    """Read a MapGPT prompt (system + user message) back into its parts."""
    system = message_text(messages[0].get("content")) if messages else ""
    user = message_text(messages[-1].get("content")) if messages else ""
    sections = _sections(user)
    step_match = _STEP_NUMBER.search(user)
    options = [_parse_option(label, text) for label, text in parse_action_options(user)]
    history = _parse_history(sections.get("history", ""))
    if "trajectory" in sections:
        trajectory = tuple(int(t) for t in re.findall(r"\d+", sections["trajectory"])) or (0,)
    else:
        trajectory = _trajectory_from_history(history)
    connections: dict[int, tuple[int, ...]] = {}
    for line in sections.get("map", "").splitlines():
        match = _CONNECTION.match(line.strip())
        if match:
            connections[int(match.group(1))] = tuple(int(v) for v in match.group(2).split(", "))
    supplementary: dict[int, str | None] = {}
    for line in sections.get("supplementary", "").splitlines():
        match = _SUPPLEMENTARY.match(line.strip())
        if match:
            supplementary[int(match.group(1))] = match.group(2)
    reverie = "surroundings" in sections or "target object" in system
    return PromptView(
        dataset="reverie" if reverie else "r2r",
        instruction=sections.get("instruction", ""),
        step=int(step_match.group(1)) if step_match else len(history),
        options=tuple(options),
        history=history,
        trajectory=trajectory,
        connections=connections,
        supplementary=supplementary,
        surroundings=sections.get("surroundings"),
        previous_planning=sections.get("previous_planning"),
        has_planning="previous_planning" in sections,
    )


# -- the prompt's parts as data ---------------------------------------------------------


def _concept_words(move: ShownMove) -> str:
    """The direction as the text reader takes it: 'turn left to' -> 'turn left'; a planning jump -> 'go'."""
    return "go" if move.jump else move.direction.removesuffix(" to").strip()


def _trajectory_from_history(history: Sequence[PastStep]) -> tuple[int, ...]:
    """Without a map the history is the only record of where the agent has been."""
    return (0, *(place for s in history for place in (*s.via, s.place_id)))


def view_of(prompt: Prompt) -> PromptView | None:
    """The prompt's parts as the heuristic reads them, whatever the wording; None for a prompt without parts."""
    parts = prompt.parts
    if parts is None:
        return None
    options = []
    for option in prompt.options:
        move = option.shown
        if move is None:
            options.append(PromptOption(label=option.label, text=option.text.strip(), is_stop=True))
            continue
        options.append(
            PromptOption(
                label=option.label,
                text=option.text.strip(),
                direction=_concept_words(move),
                place_id=move.place_id,
                via=move.via,
                description=move.description,
            )
        )
    history = tuple(
        PastStep(step, _concept_words(move), move.place_id, move.via, move.description) for step, move in parts.history
    )
    return PromptView(
        dataset=parts.dataset,
        instruction=parts.instruction.strip(),
        step=parts.step,
        options=tuple(options),
        history=history,
        trajectory=parts.trajectory or _trajectory_from_history(history),
        connections=dict(parts.connections or ()),
        supplementary=dict(parts.supplementary or ()),
        surroundings=None if parts.surroundings is None else parts.surroundings.strip(),
        previous_planning=None if parts.previous_planning is None else parts.previous_planning.strip(),
        has_planning=parts.previous_planning is not None,
    )
