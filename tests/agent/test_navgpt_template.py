"""NavGPT's built-in template: its fixed ReAct lines in order, and bad template files refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from mapgpt_cli.agent.navgpt.template import load_template
from mapgpt_cli.errors import ConfigError

# The lines the official format section has and the parser depends on, in their order.
FORMAT_LINES = [
    "Instruction: ",
    "Initial Observation: ",
    "Thought: ",
    "Action: ",
    'Action Input: "Viewpoint ID"',
    "Observation: ",
    "Thought: ",
    "Final Answer: Finished!",
    "Begin!",
    "Instruction: {action_plan}",
    "Initial Observation: {init_observation}",
    "Thought: ",
]


@pytest.mark.parametrize("key", ["gpt4", "gpt35", "orchestrator"])
def test_each_react_prompt_has_the_format_lines_in_order_and_ends_with_the_scratchpad(key: str) -> None:
    text = load_template(None).prompts[key]
    at = 0
    for line in FORMAT_LINES:
        found = text.find(line, at)
        assert found >= 0, f"{key}: {line!r} missing after position {at}"
        at = found + len(line)
    assert text.endswith("{agent_scratchpad}") and "{tool_descriptions}" in text and "[{tool_names}]" in text


def test_the_filled_prompt_carries_the_inputs_where_the_executor_puts_them() -> None:
    t = load_template(None)
    text = t.prompt(
        "gpt4",
        tool_names="action_maker",
        tool_descriptions="D",
        action_plan="P",
        init_observation="O",
        agent_scratchpad="S",
    )
    assert text.endswith(
        "\nInstruction: P\nInitial Observation: O\nThought: I will start by following the instruction, S"
    )
    assert "one of [action_maker]" in text


def test_a_partial_file_overrides_only_what_it_names(tmp_path: Path) -> None:
    path = tmp_path / "t.toml"
    path.write_text('schema = 1\nagent = "navgpt"\n[messages]\nturn = "turned {turned:.1f}"\n', encoding="utf-8")
    t = load_template(path)
    assert t.message("turn", turned=1.26) == "turned 1.3"
    assert t.prompts == load_template(None).prompts


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('schema = 1\nagent = "mapgpt"\n', "agent must be 'navgpt'"),
        ('schema = 2\nagent = "navgpt"\n', "schema must be 1"),
        ('schema = 1\nagent = "navgpt"\n[prompts]\ngpt5 = "x"\n', "unknown key prompts.gpt5"),
        ('schema = 1\nagent = "navgpt"\n[prompts]\nplanner = "{route}"\n', r"uses \{route\}"),
        ('schema = 1\nagent = "navgpt"\n[prompts]\ngpt4 = "no fields"\n', r"lacks \{action_plan\}"),
        ('schema = 1\nagent = "navgpt"\n[messages]\nturn = "{turned"\n', "malformed format field"),
        ("schema = ", "is not TOML"),
    ],
)
def test_a_bad_template_is_one_line_naming_the_problem(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(body, encoding="utf-8")
    with pytest.raises(ConfigError, match=message) as caught:
        load_template(path)
    assert "\n" not in str(caught.value)


def test_a_missing_template_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_template(tmp_path / "none.toml")
