"""Reply parsing: free text and JSON, tolerant forms, and the paper's fallback."""

from __future__ import annotations

import pytest

from mapgpt_cli.agent.parse import fallback_label, parse_reply
from mapgpt_cli.agent.prompts import ActionOption


def _options(stop: bool) -> list[ActionOption]:
    moves = [("turn left to", 3), ("go forward to", 1), ("turn around to", 12), ("turn right to", 5)]
    options = [ActionOption(label="A", text="stop", action="stop")] if stop else []
    for direction, place in moves:
        label = chr(65 + len(options))
        options.append(
            ActionOption(
                label=label,
                text=f"{direction} Place {place}: a hallway, which also includes door",
                action=f"{direction} Place {place}",
                place_id=place,
                viewpoint=f"vp{place}",
                path=(f"vp{place}",),
                direction=direction,
            )
        )
    return options


WITH_STOP = _options(stop=True)  # A stop, B left 3, C forward 1, D around 12, E right 5
NO_STOP = _options(stop=False)  # A left 3, B forward 1, C around 12, D right 5


def _parse(text, stop=True):
    return parse_reply(text, WITH_STOP if stop else NO_STOP, stop_allowed=stop)


def test_paper_free_text_reply():
    reply = (
        "Thought: The instruction says to walk past the bar; Place 3 on the left shows it.\n"
        "Distance: about 6 meters\n"
        "New Planning: Go to Place 3, then turn left towards the tables.\n"
        "Action: B"
    )
    parsed = _parse(reply)
    assert (parsed.label, parsed.status) == ("B", "ok")
    assert parsed.thought.startswith("The instruction says to walk past the bar")
    assert parsed.distance == "about 6 meters"
    assert parsed.plan == "Go to Place 3, then turn left towards the tables."


@pytest.mark.parametrize(
    "action, label",
    [
        ("Action: B.", "B"),
        ("action: (C)", "C"),
        ("ACTION: d", "D"),
        ("**Action:** E", "E"),
        ("Action: **B**", "B"),
        ("Action: [C]", "C"),
        ("Action: Option D", "D"),
        ("Action: B. turn left to Place 3", "B"),
        ("Action: (E) turn right to Place 5", "E"),
        ("Action: turn left to Place 3", "B"),
        ("Action: go forward to place 1.", "C"),
        ("Action: turn around to Place 12", "D"),
        ("Action: Place 5", "E"),
        ("Action: stop", "A"),
        ("Action: A. stop", "A"),
        ("Action:\nC", "C"),
        ("Action: I choose C because it leads to the bar.", "C"),
    ],
)
def test_tolerant_action_forms(action, label):
    parsed = _parse(f"Thought: thinking.\n{action}")
    assert (parsed.label, parsed.status) == (label, "ok"), action


def test_trailing_prose_and_last_action_wins():
    reply = "Thought: my earlier action: B was wrong.\nNew Planning: go back.\nAction: D\n\nI picked D since it turns around."
    parsed = _parse(reply)
    assert (parsed.label, parsed.status) == ("D", "ok")
    assert parsed.plan == "go back."


def test_place_numbers_match_whole_words_only():
    # "Place 1" must not match inside "Place 12".
    assert _parse("Action: turn around to Place 12").label == "D"
    assert _parse("Action: go forward to Place 1").label == "C"


def test_json_reply_in_markdown_fence():
    reply = '```json\n{"thought": "the bar is ahead", "distance": "4 m", "new_planning": "walk on", "action": "C"}\n```'
    parsed = _parse(reply)
    assert (parsed.label, parsed.status, parsed.thought, parsed.plan, parsed.distance) == (
        "C",
        "ok",
        "the bar is ahead",
        "walk on",
        "4 m",
    )


def test_json_reply_with_the_official_keys():
    parsed = _parse('{"Thought": "x", "New Planning": "y", "Action": "B"}')
    assert (parsed.label, parsed.thought, parsed.plan) == ("B", "x", "y")
    assert _parse('{"thought": "x", "action": "C. go forward to Place 1"}').label == "C"


def test_truncated_json_still_finds_the_action():
    parsed = _parse('{"thought": "the bar is ahead", "action": "E"')
    assert (parsed.label, parsed.status) == ("E", "ok")


def test_short_reply_without_header():
    assert _parse("C").label == "C"
    assert _parse("Thought: the hall.\nI will go with E.").label == "E"


@pytest.mark.parametrize(
    "reply, stop, label, status",
    [
        ("", True, "A", "fallback:empty-reply"),
        ("   ", False, "A", "fallback:empty-reply"),
        ("Thought: I am lost and cannot decide.", True, "A", "fallback:no-action"),
        ("Thought: I am lost and cannot decide.", False, "A", "fallback:no-action"),
        ("Thought: x\nAction: Q", True, "A", "fallback:unknown-option"),
        ("Thought: x\nAction: Z", False, "A", "fallback:unknown-option"),
        ("Thought: x\nAction: turn left to Place 42", False, "A", "fallback:unknown-option"),
        ("Thought: done\nAction: stop", False, "A", "fallback:stop-not-offered"),
        ('{"thought": "x"}', True, "A", "fallback:no-action"),
        ('{"thought": "x", "action": "G"}', False, "A", "fallback:unknown-option"),
    ],
)
def test_fallback_stops_when_allowed_else_first_move(reply, stop, label, status):
    parsed = _parse(reply, stop=stop)
    assert (parsed.label, parsed.status) == (label, status)
    chosen = next(o for o in (WITH_STOP if stop else NO_STOP) if o.label == parsed.label)
    assert chosen.is_stop == stop
    assert not parsed.ok


def test_a_stop_letter_that_moves_is_not_a_stop():
    # Before stop_after, "A" is the first move; a reply "A. stop" asks for what is not offered.
    parsed = _parse("Action: A. stop", stop=False)
    assert parsed.status == "fallback:stop-not-offered" and parsed.label == "A"
    assert _parse("Action: A", stop=False).label == "A"


def test_fallback_label_without_stop_option_is_first_move():
    assert fallback_label(WITH_STOP, stop_allowed=False) == "B"
    assert fallback_label(NO_STOP, stop_allowed=True) == "A"


def test_words_are_not_labels():
    # "go" is not an option label even though options could reach "GO" in long lists.
    parsed = _parse("Thought: x\nAction: go")
    assert parsed.status == "fallback:unknown-option"
