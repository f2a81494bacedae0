"""Reading a reply's JSON object, the way the agent's parser and the captioner both do."""

from __future__ import annotations

import pytest

from mapgpt_cli.llm.messages import plain_key, reply_json_object


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('{"Action": "B"}', {"Action": "B"}),
        ('Sure:\n```json\n{"scene": "a hall", "objects": ["door"]}\n```', {"scene": "a hall", "objects": ["door"]}),
        ('{"a": {"b": 1}} trailing', {"a": {"b": 1}}),
        ("no object here", None),
        ("} backwards {", None),
        ('{"a": 1', None),
        ("[1, 2]", None),
        ('{"a": 1} and {"b": 2}', None),  # first `{` to last `}` is not one object: no guess
    ],
)
def test_the_json_object_of_a_reply(text: str, expected: object) -> None:
    assert reply_json_object(text) == expected


def test_keys_are_compared_as_letters_only() -> None:
    assert {plain_key(k) for k in ("New Planning", "new_planning", "NEW-PLANNING", "newPlanning")} == {"newplanning"}
