"""Prompt template files: partial templates over the built-in one, one-line refusals, TOML out and back, diffs."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from mapgpt_cli.agent.action_options import parse_action_options
from mapgpt_cli.agent.prompt_template import builtin_data, builtin_template, load_template, template_sha256
from mapgpt_cli.agent.prompt_toml import dumps, template_diff
from mapgpt_cli.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "prompts.toml"
    path.write_text(text)
    return path


def test_a_partial_template_changes_only_what_it_gives(tmp_path: Path) -> None:
    path = _write(tmp_path, '[phrases]\nstop = "halt here"\n[lists]\noptions = "python_list"\n')
    template = load_template(path)
    assert template.phrases.stop == "halt here" and template.lists.options == "python_list"
    changed = {p for p, _, _ in template_diff(builtin_data(), template.data)}
    assert changed == {"phrases.stop", "lists.options"}
    assert template.phrases.no_plan == builtin_template().phrases.no_plan
    assert len(template_sha256(path)) == 64
    path.write_text('[phrases]\nstop = "halt"\n')  # an edited file is read afresh
    assert load_template(path).phrases.stop == "halt"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[phrases]\nstopp = "x"\n', "unknown key phrases.'stopp'"),
        ('[phrases]\nmove_image = "{direction} Place {room}"\n', "phrases.move_image uses {room}"),
        ('[phrases]\nhistory_item = "step {step"\n', "phrases.history_item is not a valid format string"),
        ('[lists]\noptions = "bullets"\n', "lists.options must be lines or python_list"),
        ('[user]\nlayout = [["plans", "P: {plans}"]]\n', "unknown section 'plans'"),
        ("[[system]]\nwhen = { dataset = 'rxr' }\nparts = [{ text = 'x' }]\n", "system[0].when.dataset must be one of"),
        ("schema = 2\n", "schema must be 1"),
        ("[phrases\n", "not valid TOML"),
    ],
)
def test_a_wrong_template_is_refused_in_one_line(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_template(_write(tmp_path, text))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_missing_template_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_template(tmp_path / "nope.toml")


def test_a_template_with_no_variant_for_a_setting_says_which(tmp_path: Path) -> None:
    path = _write(tmp_path, "[[system]]\nwhen = { dataset = 'r2r' }\nparts = [{ text = 'x' }]\n")
    settings = {"dataset": "reverie", "observations": "images", "output": "text", "map": "none", "planning": "none"}
    with pytest.raises(ConfigError, match="no \\[\\[system\\]\\] variant holds for dataset=reverie"):
        load_template(path).system_variant(settings)


def test_templates_go_to_toml_and_back_unchanged(tmp_path: Path) -> None:
    assert tomllib.loads(dumps(builtin_data(), "a comment")) == builtin_data()
    odd = {**builtin_data(), "name": 'quotes " and \\ and \x7f and {braces}'}
    assert tomllib.loads(dumps(odd)) == odd


def test_a_written_template_keeps_texts_of_several_lines_readable() -> None:
    data = {"phrases": {"stop": 'line one\nline two "quoted"\n'}, "layout": [["a", "x\ny"]], "when": {"k": "v"}}
    text = dumps(data)
    assert tomllib.loads(text) == data
    assert 'stop = """\nline one\nline two \\"quoted\\"\n"""' in text  # a section's own text: its lines as lines
    assert 'layout = [\n  ["a", "x\\ny"],\n]' in text  # a row stays on one line
    assert 'when = { k = "v" }' in text


def test_python_list_options_read_back_like_option_lines() -> None:
    options = ["A. stop", "B. turn left to Place 1 which is corresponding to Image 1", "C. go to Place 2's door"]
    listed = f"Instruction: Go.\nAction options (step 3): {options!r}"
    assert parse_action_options(listed) == [("A", "stop"), ("B", options[1][3:]), ("C", options[2][3:])]
