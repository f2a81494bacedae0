"""The typed run records (mapgpt_cli/records.py), their published JSON Schema and their versions."""

from __future__ import annotations

import copy
import importlib.util
import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from mapgpt_cli.agent.base import StepRecord
from mapgpt_cli.config import RunConfig
from mapgpt_cli.errors import DataError
from mapgpt_cli.eval.metrics import EpisodeMetrics
from mapgpt_cli.records import SCHEMA_VERSION, EpisodeStatus, MetricsLine, RetryRecord, StepLine, record_version
from mapgpt_cli.records_schema import record_schema
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.retry_failed import RetryTally
from mapgpt_cli.runs.store import load_run, read_manifest, read_summary
from mapgpt_cli.testing.scripted_server import ScriptedChatServer

ROOT = Path(__file__).resolve().parents[1]
SCHEMA_DIR = ROOT / "docs" / "schema"
PREVIOUS = sorted(p for p in (ROOT / "tests" / "fixtures" / "previous_release").iterdir() if p.is_dir())
# The recorded examples (runs and forks), written by this release.
EXAMPLES = sorted(p.parent for p in (ROOT / "examples").glob("*/*/manifest.json"))


def _make_schema() -> Any:
    spec = importlib.util.spec_from_file_location("make_schema", ROOT / "scripts" / "make_schema.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _validator(name: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


MANIFEST, EPISODE, SUMMARY = (_validator(name) for name in ("manifest", "episode", "summary"))


def _errors(validator: jsonschema.Draft202012Validator, record: Any) -> list[str]:
    return [f"{error.json_path}: {error.message[:160]}" for error in validator.iter_errors(record)]


def _check_run_dir(run_dir: Path) -> None:
    assert _errors(MANIFEST, json.loads((run_dir / "manifest.json").read_text())) == []
    if (run_dir / "summary.json").exists():
        assert _errors(SUMMARY, json.loads((run_dir / "summary.json").read_text())) == []
    lines = (run_dir / "episodes.jsonl").read_text(encoding="utf-8").splitlines()
    assert lines
    for number, line in enumerate(lines, start=1):
        assert _errors(EPISODE, json.loads(line)) == [], f"{run_dir} line {number}"


def test_the_committed_schema_and_field_tables_are_those_the_code_generates() -> None:
    stale = [
        str(path.relative_to(ROOT))
        for path, text in _make_schema().expected_files().items()
        if not path.exists() or path.read_text(encoding="utf-8") != text
    ]
    assert stale == [], "run python scripts/make_schema.py"


def test_the_line_types_have_the_fields_of_the_dataclasses_written_into_them() -> None:
    assert set(StepLine.__annotations__) | {"cached_prompt_tokens", "reasoning_tokens", "extra"} == {
        f.name for f in fields(StepRecord)
    }
    assert set(MetricsLine.__annotations__) == {f.name for f in fields(EpisodeMetrics)}
    assert set(RetryRecord.__annotations__) == {f.name for f in fields(RetryTally)}


@pytest.mark.parametrize("run_dir", PREVIOUS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_recorded_runs_of_the_previous_release_match_the_schema(run_dir: Path) -> None:
    _check_run_dir(run_dir)
    # Written before the field existed, and still read; the NavGPT example was recorded with this release.
    expected = SCHEMA_VERSION if run_dir.parent.name == "navgpt-scripted" else 1
    assert record_version(read_manifest(run_dir)) == expected


@pytest.mark.parametrize("run_dir", EXAMPLES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_the_recorded_examples_match_the_schema(run_dir: Path) -> None:
    _check_run_dir(run_dir)
    assert record_version(read_manifest(run_dir)) == SCHEMA_VERSION


@pytest.fixture(scope="module")
def model_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("records") / "run"
    with ScriptedChatServer() as server:
        flags = {"llm": "openai:scripted-gpt", "base_url": server.base_url, "cache_mode": "off"}
        execute_run(RunConfig.from_flags({**flags, "split": "demo", "limit": 2, "out": out}))
    return out


def test_a_fresh_model_run_matches_the_schema_and_says_its_version(model_run: Path) -> None:
    _check_run_dir(model_run)
    run = load_run(model_run)
    summary = read_summary(model_run)
    assert summary is not None and summary["schema_version"] == SCHEMA_VERSION
    assert run.manifest["schema_version"] == SCHEMA_VERSION and run.manifest["model"] == "scripted-gpt"
    assert run.manifest["agent"]["name"] == "mapgpt" and "temperature" in run.manifest["agent"]["options"]
    assert {line["schema_version"] for line in run.episodes} == {SCHEMA_VERSION}
    assert {line["status"] for line in run.episodes} <= set(EpisodeStatus)


def test_a_fresh_random_run_with_agent_options_matches_the_schema(tmp_path: Path) -> None:
    out = tmp_path / "run"
    execute_run(RunConfig.from_flags({"agent": "random", "agent_options": ("moves=2",), "limit": 2, "out": out}))
    _check_run_dir(out)
    manifest = read_manifest(out)
    assert manifest["config"].get("agent_options") == {"moves": 2} and manifest["agent"]["options"]["moves"] == 2


def test_the_schema_refuses_what_the_format_does_not_hold(model_run: Path) -> None:
    line = json.loads((model_run / "episodes.jsonl").read_text().splitlines()[0])
    with_extra = copy.deepcopy(line)
    with_extra["steps"][0]["extra"] = {"depth": 2, "scores": [0.5, 0.25]}  # an agent's own fields are open
    assert _errors(EPISODE, with_extra) == []
    assert _errors(EPISODE, {**line, "status": "crashed"})  # not an EpisodeStatus
    assert _errors(EPISODE, {**line, "surprise": 1})  # a field the schema does not name
    assert _errors(EPISODE, {**line, "schema_version": 3})
    assert _errors(EPISODE, {k: v for k, v in line.items() if k != "steps"})
    manifest = json.loads((model_run / "manifest.json").read_text())
    assert _errors(MANIFEST, {**manifest, "agent": {"name": "mapgpt"}})  # package, version, options missing
    assert _errors(MANIFEST, {**manifest, "config": {**manifest["config"], "new_flag": 1}}) == []  # config is open


def _rewrite(path: Path, change: dict[str, Any]) -> None:
    path.write_text(json.dumps({**json.loads(path.read_text()), **change}))


@pytest.mark.parametrize("version", [3, "2", True])
def test_a_record_of_a_version_this_release_does_not_read_is_refused_in_one_line(
    model_run: Path, tmp_path: Path, version: object
) -> None:
    for name in ("manifest.json", "summary.json"):
        copied = tmp_path / name.split(".")[0]
        copied.mkdir()
        for file in model_run.iterdir():
            (copied / file.name).write_bytes(file.read_bytes())
        _rewrite(copied / name, {"schema_version": version})
        with pytest.raises(DataError, match=rf"{name}: schema_version") as caught:
            load_run(copied) if name == "manifest.json" else read_summary(copied)
        assert "\n" not in str(caught.value)
    lines = (model_run / "episodes.jsonl").read_text().splitlines()
    lines[1] = json.dumps({**json.loads(lines[1]), "schema_version": version})
    copied = tmp_path / "episodes"
    copied.mkdir()
    (copied / "manifest.json").write_bytes((model_run / "manifest.json").read_bytes())
    (copied / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"episodes.jsonl line 2: schema_version"):
        load_run(copied)


def test_every_type_of_the_records_has_a_schema() -> None:
    schema = record_schema(StepLine, "a step")
    assert schema["properties"]["moved_to"] == {
        "description": "the viewpoints walked this step (several when planning jumps)",
        "type": "array",
        "items": {"type": "string"},
    }
    assert schema["properties"]["action_label"]["type"] == ["string", "null"]
    assert set(schema["required"]) == set(StepLine.__required_keys__) and "extra" not in schema["required"]
