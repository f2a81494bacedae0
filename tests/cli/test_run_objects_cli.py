"""`mapgpt run --objects`: the R2R refusal, the defaults, what the manifest and the closing lines record."""

from __future__ import annotations

import json
import os
from pathlib import Path

from mapgpt_cli.runs.manifest import object_source_label
from tests.support.cli import CliResult, run_mapgpt


def _run(*args: str, cwd: Path) -> CliResult:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENAI_")}
    return run_mapgpt("run", *args, "--quiet", cwd=cwd, env=env)


def test_r2r_text_observations_without_captions_are_refused_in_one_line(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    for model_args in (["--llm", "gpt-4"], ["--llm", "gpt-4o", "--observations", "text"]):
        args = ["--dataset", "r2r", "--split", "val_unseen", "--data-dir", str(data_dir), "--limit", "1"]
        result = _run(*args, *model_args, "--out", str(out), cwd=tmp_path)
        assert result.returncode == 1, result.stderr
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
        assert result.stderr.startswith("error: R2R text observations need captions: pass --captions FILE")
        assert "`mapgpt views caption`" in result.stderr and "--objects annotations" in result.stderr
        assert not out.exists()  # refused before anything was written


def test_the_heuristic_defaults_to_annotations_and_an_explicit_source_is_recorded(
    data_dir: Path, tmp_path: Path
) -> None:
    common = ["--dataset", "r2r", "--split", "val_unseen", "--data-dir", str(data_dir), "--limit", "1"]
    default = _run(*common, "--out", str(tmp_path / "default"), cwd=tmp_path)
    assert default.returncode == 0, default.stderr
    assert "objects: annotations (REVERIE ground truth)" in default.stderr
    manifest = json.loads((tmp_path / "default" / "manifest.json").read_text())
    assert "objects" not in manifest["config"]  # at its default: recorded runs from before the flag match
    assert object_source_label(manifest) == "annotations (REVERIE ground truth)"

    none = _run(*common, "--objects", "none", "--out", str(tmp_path / "none"), cwd=tmp_path)
    assert none.returncode == 0, none.stderr
    assert "objects: none (no objects named)" in none.stderr
    manifest = json.loads((tmp_path / "none" / "manifest.json").read_text())
    assert manifest["config"]["objects"] == "none"
    assert (
        manifest["config_digest"] != json.loads((tmp_path / "default" / "manifest.json").read_text())["config_digest"]
    )
    line = json.loads((tmp_path / "none" / "episodes.jsonl").read_text().splitlines()[0])
    prompts = json.dumps([step["prompt"] for step in line["steps"]])
    assert "includes" not in prompts and "no description available" in prompts

    replay = run_mapgpt("replay", line["instr_id"], "--run", str(tmp_path / "none"))
    assert replay.returncode == 0, replay.stderr
    assert "objects" in replay.stdout and "none (no objects named)" in replay.stdout


def test_a_bad_object_source_is_one_line(tmp_path: Path) -> None:
    result = _run("--split", "demo", "--objects", "labels", "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr == "error: --objects must be one of captions, annotations, none, got 'labels'\n"
