"""`mapgpt prompts import-official PATH --agent navgpt` on a hand-made file of the official shape."""

from __future__ import annotations

import runpy
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.agent.navgpt.prompt_import import import_official
from mapgpt_cli.agent.navgpt.template import load_template, template_from_data
from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import ConfigError

SHAPE = Path(__file__).parent / "official_shape" / "navgpt"
PROMPTS = SHAPE / "nav_src" / "prompt" / "planner_prompt.py"


def test_every_prompt_and_tool_text_is_the_module_constant() -> None:
    constants = runpy.run_path(str(PROMPTS))  # our own fixture: plain constants, safe to run
    data, kept = import_official(SHAPE)
    assert data["prompts"]["gpt4"] == constants["VLN_GPT4_PROMPT"]
    assert data["prompts"]["orchestrator"] == constants["VLN_ORCHESTRATOR_PROMPT"]
    assert data["prompts"]["history"] == constants["HISTORY_PROMPT"]
    assert data["prompts"]["action"] == constants["ACTION_PROMPT"]
    assert data["tools"]["action_maker_description"] == constants["MAKE_ACTION_TOOL_DESCRIPTION"]
    assert data["tools"]["back_tracer"] == "return_tool"
    # nav_src/scripts/obs_summarizer.py's two sum_type branches
    assert data["prompts"]["summary_direction"] == "Three views of one side:\n{description}\nOne sentence:"
    assert data["prompts"]["summary_viewpoint"] == "Sum this place up.\n\n{description}\n\nIt is a"
    assert kept == ["messages.incomplete", "messages.invalid_tool"]


def test_the_agent_file_f_strings_become_message_fields() -> None:
    messages = import_official(SHAPE)[0]["messages"]
    assert messages["start_history"] == 'Start.\nAt "{viewpoint}" the view is a {summary}'
    assert messages["step_history"] == '{previous_action}\nAt "{viewpoint}" the view is a {summary}'
    assert messages["turn"] == "Turned {turned:.2f} from {from_side} to {to_side}."
    assert messages["invalid_history"] == 'No viewpoint "{viewpoint}"; stayed.'
    assert messages["invalid_observation"] == "\nNo viewpoint '{viewpoint}'. Choose from {choices}."
    assert messages["back_trace_invalid"] == "\nNo viewpoint '{viewpoint}' to go back to."
    assert messages["back_trace_history"] == "Going back."
    assert messages["unparsable"] == "Unreadable reply: `{text}`"
    assert messages["missing_action"] == "No Action line after the Thought"


def test_the_cli_writes_a_template_that_reads_back(tmp_path: Path) -> None:
    out = tmp_path / "navgpt.toml"
    args = ["prompts", "import-official", str(SHAPE), "--agent", "navgpt", "--out", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "mapgpt's own for messages.incomplete, messages.invalid_tool" in result.output
    loaded = load_template(out)
    direct = template_from_data(import_official(SHAPE)[0], "direct")
    assert (loaded.prompts, loaded.tools, loaded.messages) == (direct.prompts, direct.tools, direct.messages)
    assert loaded.message("turn", turned=12.345, from_side="a", to_side="b") == "Turned 12.35 from a to b."


def test_without_the_agent_file_the_messages_stay_builtin(tmp_path: Path) -> None:
    shutil.copytree(SHAPE / "nav_src" / "prompt", tmp_path / "nav_src" / "prompt")
    data, kept = import_official(tmp_path)
    assert "messages" not in data and kept[0].startswith("messages (no nav_src/agent.py")
    assert template_from_data(data, "x").messages == load_template(None).messages


@pytest.mark.parametrize(
    ("file", "change", "message"),
    [
        ("prompt/planner_prompt.py", ("VLN_GPT35_PROMPT =", "OTHER ="), "could not find VLN_GPT35_PROMPT"),
        ("prompt/planner_prompt.py", ("PLANNER_PROMPT = ", "PLANNER_PROMPT = ("), "is not Python"),
        ("agent.py", ("def get_history", "def other"), "could not find function get_history"),
        ("agent.py", ("{obs[0]", "{obs[1]"), "known field in the first history line"),
        ("agent.py", ("MISSING_ACTION_AFTER", "X_AFTER"), "could not find constant MISSING_ACTION_AFTER"),
    ],
)
def test_a_file_of_another_shape_is_refused_in_one_line(
    tmp_path: Path, file: str, change: tuple[str, str], message: str
) -> None:
    shutil.copytree(SHAPE, tmp_path / "co")
    path = tmp_path / "co" / "nav_src" / file
    path.write_text(path.read_text().replace(*change, 1))
    with pytest.raises(ConfigError, match=message) as caught:
        import_official(tmp_path / "co")
    assert "\n" not in str(caught.value)


def test_a_folder_without_the_prompt_file_and_an_unknown_agent_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="GengzeZhou/NavGPT checkout"):
        import_official(tmp_path)
    result = CliRunner().invoke(app, ["prompts", "import-official", str(tmp_path), "--agent", "x", "--out", "o.toml"])
    assert result.exit_code != 0
