"""`mapgpt prompts import-official / show / diff` and `mapgpt run --prompts` (its sha256 pins a resume)."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.testing import ScriptedChatServer, first_move_responder

runner = CliRunner()
SHAPE = Path(__file__).parents[1] / "agent" / "official_shape"


def _import(tmp_path: Path) -> Path:
    out = tmp_path / "official.toml"
    result = runner.invoke(app, ["prompts", "import-official", str(SHAPE), "--out", str(out)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out


def test_import_show_and_diff(tmp_path: Path) -> None:
    template = _import(tmp_path)
    assert template.read_text().startswith("# Prompt template imported by `mapgpt prompts import-official`")
    shown = runner.invoke(
        app, ["prompts", "show", "--prompts", str(template), "--split", "demo"], catch_exceptions=False
    )
    assert shown.exit_code == 0, shown.output
    assert "## system\nYou are a test robot." in shown.output
    assert "Words: " in shown.output and "Choices at 0: ['A) " in shown.output
    assert "[image, detail low: --images/demo_house/" in shown.output
    builtin = runner.invoke(app, ["prompts", "show", "--split", "demo"], catch_exceptions=False)
    assert "Action options (step 0):\nA. " in builtin.output
    diff = runner.invoke(app, ["prompts", "diff", "builtin", str(template)], catch_exceptions=False)
    assert diff.exit_code == 0 and "phrases.stop:\n  - 'stop'\n  + 'halt'" in diff.output
    same = runner.invoke(app, ["prompts", "diff", str(template), str(template)], catch_exceptions=False)
    assert "word every prompt the same" in same.output


def test_a_run_records_the_templates_sha256_and_a_resume_refuses_another(tmp_path: Path, data_dir: Path) -> None:
    template = _import(tmp_path)
    out = tmp_path / "run"
    env = {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "", "OPENAI_API_KEY": ""}
    with ScriptedChatServer(first_move_responder) as server:
        args = [
            *("run", "--split", "val_unseen", "--limit", "1", "--llm", "openai:any", "--objects", "annotations"),
            *("--base-url", server.base_url, "--cache", "off", "--max-steps", "2", "--quiet"),
            *("--prompts", str(template), "--out", str(out)),
        ]
        first = runner.invoke(app, args, env=env, catch_exceptions=False)
        assert first.exit_code == 0, first.output
        sent = server.requests[0].body
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["prompts"]["path"] == str(template.resolve())
    assert manifest["config"]["prompts_sha256"] == manifest["prompts"]["sha256"]
    assert sent is not None and "Choices at 0: ['A) " in sent["messages"][1]["content"]
    steps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()][0]["steps"]
    assert steps[0]["prompt"]["action_options"].startswith("['A) ")
    template.write_text(template.read_text().replace("halt", "end here"))
    again = runner.invoke(app, args, env=env)
    assert again.exit_code != 0 and "prompts_sha256" in str(again.exception)


def test_the_heuristic_follows_a_template_to_the_same_replies(tmp_path: Path) -> None:
    template = _import(tmp_path)  # the official wording: other headers, options as a Python list
    replies, prompts = [], []
    for name, extra in (("builtin", []), ("official", ["--prompts", str(template)])):
        out = tmp_path / name
        args = ["run", "--split", "demo", "--agent", "heuristic", "--quiet", "--out", str(out), *extra]
        result = runner.invoke(app, args, catch_exceptions=False)
        assert result.exit_code == 0, result.output
        lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
        replies.append([[step["raw_reply"] for step in line["steps"]] for line in lines])
        prompts.append(lines[0]["steps"][0]["prompt"]["action_options"])
    assert replies[0] == replies[1] and all(replies[0])
    assert prompts[1].startswith("['A) ") and not prompts[0].startswith("[")


def test_show_says_what_the_runs_first_request_sends() -> None:
    # A snapshot older than structured outputs starts at json_object, as its run does; a reasoning
    # model sends max_completion_tokens and no temperature.
    expected = {
        "openai:gpt-4o-2024-05-13": "## temperature 0, max_tokens 1000, response_format json_object",
        "gpt-4o": "## temperature 0, max_tokens 1000, response_format json_schema",
        "gpt-5": "## max_completion_tokens 1000, response_format json_schema",
    }
    for llm, line in expected.items():
        result = runner.invoke(app, ["prompts", "show", "--llm", llm, "--output", "json"], catch_exceptions=False)
        assert result.exit_code == 0, result.output
        assert result.output.splitlines()[-1] == line


def test_an_imported_template_sends_the_instruction_as_the_annotation_has_it(tmp_path: Path, data_dir: Path) -> None:
    # Every R2R val_unseen instruction ends in a space; the official code sends it so, mapgpt's own wording strips it.
    annotation = json.loads((data_dir / "R2R" / "R2R_val_unseen.json").read_text())[0]
    text = annotation["instructions"][0]
    assert text.endswith(" ") and text != text.strip()
    template = _import(tmp_path)
    env = {"MAPGPT_DATA": str(data_dir)}
    shown = {}
    # The synthetic official-shape manager labels the instruction "Words:", mapgpt's own "Instruction:".
    for name, extra, label in (("imported", ["--prompts", str(template)], "Words: "), ("builtin", [], "Instruction: ")):
        args = [
            "prompts",
            "show",
            "--split",
            "val_unseen",
            "--llm",
            "openai:gpt-4o-2024-05-13",
            "--objects",
            "annotations",
        ]
        result = runner.invoke(app, [*args, *extra], env=env, catch_exceptions=False)
        assert result.exit_code == 0, result.output
        shown[name] = next(line for line in result.output.splitlines() if line.startswith(label))
    assert shown["imported"] == "Words: " + text
    assert shown["builtin"] == "Instruction: " + text.strip()
