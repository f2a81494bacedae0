"""The one option-line parser shared by the heuristic's prompt reader and the scripted server."""

from mapgpt_cli.agent.action_options import parse_action_options, parse_option_line
from mapgpt_cli.agent.heuristic import read_prompt
from mapgpt_cli.agent.prompts import option_label


def test_option_line_forms() -> None:
    assert parse_option_line("A. stop") == ("A", "stop")
    assert parse_option_line("  (B) go forward to Place 2  ") == ("B", "go forward to Place 2")
    assert parse_option_line("AB. turn left to Place 30") == ("AB", "turn left to Place 30")
    assert parse_option_line("Thought: I go") is None


def test_options_follow_the_header_line_not_the_prose() -> None:
    text = (
        "'Action options' are the actions you can take.\nNo list here.\n"
        "Action options (step 2):\nA. stop\nB. go forward to Place 1\n\nAfter the list."
    )
    assert parse_action_options(text) == [("A", "stop"), ("B", "go forward to Place 1")]
    assert parse_action_options("no options at all") == []


def test_more_than_26_options_are_all_read() -> None:
    labels = [option_label(k) for k in range(30)]
    lines = [f"{label}. go forward to Place {k}" for k, label in enumerate(labels)]
    user = "Instruction: walk.\nAction options (step 0):\n" + "\n".join(lines)
    assert [label for label, _ in parse_action_options(user)] == labels
    view = read_prompt([{"role": "system", "content": "navigate"}, {"role": "user", "content": user}])
    assert [o.label for o in view.options] == labels
    assert view.options[29].place_id == 29
