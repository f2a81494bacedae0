"""CI: examples/navgpt-scripted replays exactly from its response cache, with no server.

The example (scripts/record_navgpt_example.py) is a NavGPT run on the demo house whose
perception came from mapgpt's own pipeline: NavGPT's views rendered, captioned into the shipped
captions.json, summarised during the run. Replaying it with `--cache read-only` must give the
same episodes and summary without one HTTP call.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.records import SCHEMA_VERSION
from mapgpt_cli.runs.store import load_run

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "navgpt-scripted"
RUN = "run-r2r"
runner = CliRunner()


def _without_timing(line: dict) -> dict:
    kept = {k: v for k, v in line.items() if k not in ("duration_s", "schema_version")}
    kept["steps"] = [{k: v for k, v in s.items() if k not in ("latency_s", "cache_hit")} for s in line["steps"]]
    return kept


def test_the_navgpt_example_replays_from_its_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for key in ("MAPGPT_DATA", "OPENAI_BASE_URL", "OPENAI_API_KEY"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.chdir(REPO)  # the run names its captions file from the repository root, as recorded
    cache = tmp_path / "cache"
    shutil.copytree(EXAMPLE / "cache", cache)
    args = json.loads((EXAMPLE / "run_args.json").read_text(encoding="utf-8"))["runs"][RUN]
    out = tmp_path / RUN
    result = runner.invoke(
        app, [*args, "--cache", "read-only", "--cache-dir", str(cache), "--out", str(out), "--quiet"]
    )
    assert result.exit_code == 0, result.output

    stored = {line["instr_id"]: line for line in load_run(EXAMPLE / RUN).episodes}
    replayed = {line["instr_id"]: line for line in load_run(out).episodes}
    assert stored and set(replayed) == set(stored)
    for instr_id, line in stored.items():
        assert replayed[instr_id]["schema_version"] == SCHEMA_VERSION
        assert _without_timing(replayed[instr_id]) == _without_timing(line), instr_id
    assert all(step["cache_hit"] for line in replayed.values() for step in line["steps"] if step["raw_reply"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["run"]["llm"]["http_calls"] == 0 and summary["run"]["api_errors"] == 0
    stored_summary = json.loads((EXAMPLE / RUN / "summary.json").read_text())
    assert (
        summary["sr"] == stored_summary["sr"]
        and summary["run"]["prompt_tokens"] == stored_summary["run"]["prompt_tokens"]
    )


def test_the_recorded_navgpt_run_shows_its_pipeline() -> None:
    """What the recording is for: summaries in its observations, ReAct steps, an invalid ID answered."""
    episodes = load_run(EXAMPLE / RUN).episodes
    prompts = [s["prompt"]["prompt"] for line in episodes for s in line["steps"] if s.get("prompt")]
    assert all("Action Input:" in p and "Initial Observation:" in p for p in prompts)
    # The direction texts are the scripted summaries of NavGPT's own views, not raw captions.
    assert all("'This direction shows " in p for p in prompts)
    statuses = [s["parse_status"] for line in episodes for s in line["steps"]]
    assert "invalid_id" in statuses and all(line["status"] != "api_error" for line in episodes)
    captions = json.loads((EXAMPLE / "captions.json").read_text())
    assert captions and all(36 <= int(key.rsplit("_", 1)[1]) < 60 for key in captions)
