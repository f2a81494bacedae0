"""CI smoke test: examples/scripted-gpt replays exactly from its response cache, with no server.

The example holds demo-house runs (and a fork) made by scripts/record_example.py with scripted (not
model) replies, one of them with image observations read from the views shipped in images/. Replaying them with `--cache read-only` must give the same episodes and
metrics; a request the cache does not hold must fail the run with one line. The cache is
copied to tmp_path first, so the test never writes into the repository.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.records import SCHEMA_VERSION
from mapgpt_cli.runs.store import load_run

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "scripted-gpt"
MAPGPT = str(Path(sys.executable).parent / "mapgpt")
# Fields that measure one execution rather than what the agent did.
STEP_TIMING_FIELDS = ("latency_s", "cache_hit")
EPISODE_TIMING_FIELDS = ("duration_s",)
# Counters of how replies were obtained (server or cache), not of what the agent did.
SUMMARY_RUN_SOURCE_FIELDS = ("llm", "wall_time_s")  # and how long that took

runner = CliRunner()


def recorded_runs() -> dict[str, list[str]]:
    return json.loads((EXAMPLE / "run_args.json").read_text(encoding="utf-8"))["runs"]


def without_timing(line: dict[str, Any]) -> dict[str, Any]:
    kept = {k: v for k, v in line.items() if k not in EPISODE_TIMING_FIELDS}
    kept["steps"] = [{k: v for k, v in step.items() if k not in STEP_TIMING_FIELDS} for step in line["steps"]]
    return kept


def without_new_empty_fields(replayed: Any, stored: Any) -> Any:
    """`replayed` less the fields a newer toolkit adds that the recording lacks, each asserted empty (None or 0)."""
    if isinstance(replayed, dict) and isinstance(stored, dict):
        added = set(replayed) - set(stored)
        assert all(replayed[k] in (None, 0) for k in added), {k: replayed[k] for k in added}
        return {k: without_new_empty_fields(v, stored[k]) for k, v in replayed.items() if k in stored}
    if isinstance(replayed, list) and isinstance(stored, list) and len(replayed) == len(stored):
        return [without_new_empty_fields(r, s) for r, s in zip(replayed, stored, strict=True)]
    return replayed


def by_id(run_dir: Path) -> dict[str, dict[str, Any]]:
    return {line["instr_id"]: line for line in load_run(run_dir).episodes}


def offline_env() -> dict[str, str]:
    """No data folder and no server settings: the example must not need them."""
    drop = ("MAPGPT_DATA", "OPENAI_BASE_URL", "OPENAI_API_KEY")
    return {k: v for k, v in os.environ.items() if k not in drop}


@pytest.fixture()
def cache_copy(tmp_path: Path) -> Path:
    target = tmp_path / "cache"
    shutil.copytree(EXAMPLE / "cache", target)
    return target


@pytest.mark.parametrize("name", sorted(recorded_runs()))
def test_replay_from_cache_reproduces_the_stored_run(
    name: str, cache_copy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for key in ("MAPGPT_DATA", "OPENAI_BASE_URL", "OPENAI_API_KEY"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.chdir(REPO)  # the image run names its views from the repository root, as recorded
    out = tmp_path / name
    args = [
        *recorded_runs()[name],
        "--cache",
        "read-only",
        "--cache-dir",
        str(cache_copy),
        "--out",
        str(out),
        "--quiet",
    ]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output

    stored, replayed = by_id(EXAMPLE / name), by_id(out)
    assert stored and set(replayed) == set(stored)
    for instr_id, line in stored.items():
        assert replayed[instr_id].pop("schema_version") == SCHEMA_VERSION  # the one field a new format adds
        assert line.pop("schema_version", SCHEMA_VERSION) == SCHEMA_VERSION  # recorded before or after it existed
        assert without_new_empty_fields(without_timing(replayed[instr_id]), line) == without_timing(line), instr_id
    assert all(step["cache_hit"] for line in replayed.values() for step in line["steps"])

    stored_summary = json.loads((EXAMPLE / name / "summary.json").read_text())
    replayed_summary = json.loads((out / "summary.json").read_text())
    stored_run, replayed_run = stored_summary.pop("run"), replayed_summary.pop("run")
    assert replayed_summary.pop("schema_version") == SCHEMA_VERSION
    assert stored_summary.pop("schema_version", SCHEMA_VERSION) == SCHEMA_VERSION
    assert replayed_summary == stored_summary
    # Counters a newer toolkit adds are not in an older recording; the shared ones must agree.
    shared = (set(stored_run) & set(replayed_run)) - set(SUMMARY_RUN_SOURCE_FIELDS)
    assert {"episodes_finished", "api_errors", "prompt_tokens", "completion_tokens"} <= shared
    assert {k: replayed_run[k] for k in shared} == {k: stored_run[k] for k in shared}
    assert json.loads((out / "summary.json").read_text())["run"]["llm"]["http_calls"] == 0

    score = runner.invoke(app, ["score", str(out), "--allow-partial"], catch_exceptions=False)
    assert score.exit_code == 0, score.output
    assert name in score.stdout and f"{stored_summary['sr']:.2f}" in score.stdout


def test_stored_runs_score_where_their_data_path_does_not_exist(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The manifests record the recorder's absolute demo path; a fresh clone lives elsewhere."""
    monkeypatch.delenv("MAPGPT_DATA", raising=False)
    for name in recorded_runs():
        copy = tmp_path / name
        shutil.copytree(EXAMPLE / name, copy)
        manifest = json.loads((copy / "manifest.json").read_text())
        manifest["data_dir"] = str(tmp_path / "elsewhere" / "mapgpt_cli" / "data" / "demo")
        (copy / "manifest.json").write_text(json.dumps(manifest))
        result = runner.invoke(app, ["score", str(copy), "--format", "json", "--allow-partial"], catch_exceptions=False)
        assert result.exit_code == 0, result.output
        summary = json.loads((EXAMPLE / name / "summary.json").read_text())
        scored = json.loads(result.stdout)["summary"]
        assert scored["episodes"] == summary["episodes"]
        assert scored["sr"] == pytest.approx(summary["sr"]) and scored["spl"] == pytest.approx(summary["spl"])


def _with_extra_episode(args: list[str]) -> list[str]:
    changed = list(args)
    index = changed.index("--episodes") + 1
    changed[index] = changed[index] + ",9002_0"  # a demo episode the example never recorded
    return changed


def _with_stop_from_start(args: list[str]) -> list[str]:
    return [*args, "--stop-after", "0"]  # offering stop at step 0 changes every prompt


@pytest.mark.parametrize("change", [_with_extra_episode, _with_stop_from_start], ids=["extra-episode", "stop-after"])
def test_cache_miss_in_read_only_mode_fails_with_one_line(change, cache_copy: Path, tmp_path: Path) -> None:
    args = change(recorded_runs()["run-r2r"])
    result = subprocess.run(
        [
            MAPGPT,
            *args,
            "--cache",
            "read-only",
            "--cache-dir",
            str(cache_copy),
            "--out",
            str(tmp_path / "miss"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=offline_env(),
        timeout=120,
    )
    assert "Traceback" not in result.stdout + result.stderr
    assert result.returncode != 0, f"a read-only cache miss exited 0:\n{result.stdout}\n{result.stderr}"
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "cache miss" in lines[0], result.stderr


# -- the image-mode run --------------------------------------------------------------------------


def _recorder() -> Any:
    spec = importlib.util.spec_from_file_location("record_example", REPO / "scripts" / "record_example.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_image_run_showed_the_shipped_views() -> None:
    """Every image a prompt of the image run named is a shipped file with the digest the prompt logged."""
    args = recorded_runs()["run-r2r-images"]
    assert args[args.index("--observations") + 1] == "images"
    named = 0
    for line in by_id(EXAMPLE / "run-r2r-images").values():
        for step in line["steps"]:
            for row in step["prompt"]["images"].splitlines():
                *_, path, digest = row.split(" ")  # "Image 3: <path> sha256:<hex>"
                assert digest == "sha256:" + hashlib.sha256((REPO / path).read_bytes()).hexdigest(), row
                named += 1
    assert named > 0


def test_rendering_the_shipped_viewpoints_again_gives_the_same_views(tmp_path: Path) -> None:
    """The renderer is deterministic on one machine; another's JPEG encoder may differ by a few levels."""
    shipped = EXAMPLE / "images"
    viewpoints = sorted(p.name for p in shipped.glob("*/*") if p.is_dir())
    assert viewpoints
    out = tmp_path / "views"
    result = runner.invoke(app, _recorder().render_args(out, viewpoints), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    files = sorted(p.relative_to(shipped) for p in shipped.rglob("*.jpg"))
    assert files == sorted(p.relative_to(out) for p in out.rglob("*.jpg"))
    for name in files:
        a = np.asarray(Image.open(shipped / name).convert("RGB"), dtype=np.int16)
        b = np.asarray(Image.open(out / name).convert("RGB"), dtype=np.int16)
        diff = np.abs(a - b)
        assert a.shape == b.shape == (240, 320, 3), name
        assert diff.mean() <= 1.0 and np.percentile(diff, 99.9) <= 8, name
