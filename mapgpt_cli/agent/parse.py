"""Model reply -> chosen option: free text ("Thought: ... Action: B") or a JSON object.

Tolerant of case, markdown fences and emphasis, trailing prose, "B." / "(B)" / "B. turn left
to Place 3" / the option given by its text. A reply with no usable action takes the paper's
fallback: stop if stopping is offered at this step, else the first option that moves.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from mapgpt_cli.llm.messages import plain_key, reply_json_object

PARSE_OK = "ok"


class _Option(Protocol):
    # Read-only members, so frozen dataclasses (prompts.ActionOption) satisfy the protocol.
    @property
    def label(self) -> str: ...
    @property
    def text(self) -> str: ...
    @property
    def action(self) -> str: ...
    @property
    def place_id(self) -> int | None: ...
    @property
    def is_stop(self) -> bool: ...


@dataclass(frozen=True)
class ParsedReply:
    """What the reply said and which option is taken (after the fallback when needed)."""

    label: str
    status: str  # "ok" or "fallback:<reason>"
    thought: str | None = None
    plan: str | None = None
    distance: str | None = None
    action_text: str | None = None  # the reply's action as written, before resolution

    @property
    def ok(self) -> bool:
        return self.status == PARSE_OK


_FENCE = re.compile(r"^\s*```[\w-]*\s*$", re.M)
_HEADER = re.compile(
    r"^[ \t>#*_\-\"']*(thought|distance|new[ _]planning|planning|action)[ \t*_\"']*[:：][ \t*_]*", re.I | re.M
)
_ACTION_ANYWHERE = re.compile(r"[\"']?\baction\b[\"']?[ \t*_]*[:：=][ \t*_]*", re.I)
_JUST_LABEL = re.compile(r"^[\s(\[*_`\"']*(?:option\s+)?([A-Za-z]{1,2})[\s)\]*_`\"'.,;:!]*$", re.I)
_LABEL_THEN_TEXT = re.compile(r"^[\s(\[*_`\"']*(?:option\s+)?([A-Za-z]{1,2})\s*(?:[.):\]]|\s-)\s*(.+)$", re.I | re.S)
_LABEL_SPACE_TEXT = re.compile(r"^[\s(\[*_`\"']*([A-Za-z]{1,2})\s+(.+)$", re.S)
_PLACE = re.compile(r"\bplace\s+(\d+)\b", re.I)
# A capital letter or pair standing alone; "I" and "A" before a lower-case word are English, not labels.
_UPPER_TOKEN = re.compile(r"\b(?!(?:I|A)\s+[a-z])([A-Z]{1,2})\b")


def fallback_label(options: Sequence[_Option], stop_allowed: bool) -> str:
    """The paper's fallback: stop when it is offered, else the first option that moves."""
    if stop_allowed:
        for option in options:
            if option.is_stop:
                return option.label
    for option in options:
        if not option.is_stop:
            return option.label
    return options[0].label


def parse_reply(text: str | None, options: Sequence[_Option], *, stop_allowed: bool) -> ParsedReply:
    """Read a reply (free text or JSON) and pick the option it names, or fall back."""
    if not options:
        raise ValueError("parse_reply needs at least one option")
    if text is None or not text.strip():
        return ParsedReply(fallback_label(options, stop_allowed), "fallback:empty-reply")
    body = _FENCE.sub("", text).strip()
    fields = _json_fields(body)
    if fields is not None:
        thought, plan, distance = (
            fields.get("thought"),
            fields.get("newplanning") or fields.get("planning"),
            fields.get("distance"),
        )
        action = fields.get("action")
    else:
        thought, plan, distance = _free_text_sections(body)
        action = _action_text(body)
    if action is None or not action.strip():
        # No "Action:" at all: a short last line such as "B" or "I choose B." may still name one.
        last_line = body.splitlines()[-1] if fields is None else ""
        label = _resolve(last_line, options) if last_line and len(last_line) <= 80 else None
        if label is None:
            return ParsedReply(
                fallback_label(options, stop_allowed), "fallback:no-action", thought, plan, distance, None
            )
        return ParsedReply(label, PARSE_OK, thought, plan, distance, last_line.strip())
    action = action.strip()
    label = _resolve(action, options)
    if label is None:
        reason = "stop-not-offered" if _says_stop(action) else "unknown-option"
        return ParsedReply(fallback_label(options, stop_allowed), f"fallback:{reason}", thought, plan, distance, action)
    return ParsedReply(label, PARSE_OK, thought, plan, distance, action)


# -- JSON replies -------------------------------------------------------------------


def _json_fields(body: str) -> dict[str, str | None] | None:
    """Normalised keys ('New Planning' -> 'newplanning') of a JSON object reply, or None if not JSON."""
    data = reply_json_object(body)
    return None if data is None else {plain_key(k): _as_text(v) for k, v in data.items()}


def _as_text(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, str):
        return value.strip()
    return json.dumps(value, ensure_ascii=False)


# -- free-text replies --------------------------------------------------------------


def _free_text_sections(body: str) -> tuple[str | None, str | None, str | None]:
    """Thought, plan and distance: the text after each header up to the next header."""
    found: dict[str, str] = {}
    headers = list(_HEADER.finditer(body))
    for k, match in enumerate(headers):
        name = match.group(1).lower().replace("_", " ")
        end = headers[k + 1].start() if k + 1 < len(headers) else len(body)
        chunk = body[match.end() : end]
        if name != "action":
            # An inline "Action:" after the plan ends the plan.
            inline = _ACTION_ANYWHERE.search(chunk)
            chunk = chunk[: inline.start()] if inline else chunk
        key = "plan" if "planning" in name else name
        found.setdefault(key, chunk.strip().strip("*_ ").strip() or "")
    return found.get("thought") or None, found.get("plan") or None, found.get("distance") or None


def _action_text(body: str) -> str | None:
    """What follows the last 'Action:' of the reply, up to the end of its line (or the next line if empty)."""
    matches = list(_ACTION_ANYWHERE.finditer(body))
    if not matches:
        return None
    rest = body[matches[-1].end() :]
    for line in rest.splitlines():
        if line.strip(" *_`\"'"):
            return line.strip()
    return None


def _normalise(text: str) -> str:
    return " ".join(re.sub(r"[^a-z0-9 ]", " ", text.lower()).split())


def _says_stop(text: str) -> bool:
    """'stop', 'Stop.', 'A. stop': the reply asks to stop, whatever letter it puts first."""
    said = _normalise(text)
    return said.startswith("stop") or bool(re.match(r"^[a-z] stop\b", said))


def _by_label(token: str, options: Sequence[_Option]) -> str | None:
    # One letter in any case; two letters only in capitals, so words like "go" are not labels.
    if len(token) == 1:
        token = token.upper()
    elif not token.isupper():
        return None
    return token if any(o.label == token for o in options) else None


def _by_text(text: str, options: Sequence[_Option]) -> str | None:
    """The option whose text the reply repeats ('turn left to Place 3'), or the only one at that place."""
    said = _normalise(text)
    if not said:
        return None
    if said.startswith("stop"):
        return next((o.label for o in options if o.is_stop), None)
    padded = f" {said} "
    for option in options:
        # Whole words only, so "Place 1" does not match inside "Place 12".
        if not option.is_stop and f" {_normalise(option.action)} " in padded:
            return option.label
    places = {int(m) for m in _PLACE.findall(text)}
    if len(places) == 1:
        hits = [o.label for o in options if o.place_id in places]
        if len(hits) == 1:
            return hits[0]
    return None


def _resolve(action: str, options: Sequence[_Option]) -> str | None:
    """Map the reply's action to an option label; None when it names none of them."""
    action = action.strip()
    match = _JUST_LABEL.match(action)
    if match:
        return _by_label(match.group(1), options)
    # "B. turn left to Place 3": the letter decides, as in the paper, unless the text asks to
    # stop while that letter moves. "B turn left ...": only when the text agrees with the letter.
    for pattern, needs_agreement in ((_LABEL_THEN_TEXT, False), (_LABEL_SPACE_TEXT, True)):
        match = pattern.match(action)
        if not match:
            continue
        label = _by_label(match.group(1), options)
        if label is None:
            continue
        rest = match.group(2)
        named = _by_text(rest, options)
        if named == label:
            return label
        if needs_agreement:
            continue
        chosen = next(o for o in options if o.label == label)
        if _says_stop(rest) and not chosen.is_stop:
            return None
        return label
    label = _by_text(action, options)
    if label is not None:
        return label
    tokens = [t for t in _UPPER_TOKEN.findall(action) if _by_label(t, options)]
    return tokens[-1] if tokens else None
