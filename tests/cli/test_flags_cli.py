"""Flags that had no command-level test: score --merge, data check --strict, --api-key-env, --subset-seed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.testing import ScriptedChatServer
from tests.cli.test_run_llm_cli import hashed_choice_responder

runner = CliRunner()


def _invoke(*args: str, env: dict[str, str]) -> Any:
    return runner.invoke(app, list(args), env=env, catch_exceptions=False)


def _env(data_dir: Path, **extra: str) -> dict[str, str]:
    return {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "", "OPENAI_API_KEY": "", **extra}


def test_score_merge_of_shards_equals_the_unsharded_run(data_dir: Path, tmp_path: Path) -> None:
    env = _env(data_dir)
    base = ["run", "--split", "val_unseen", "--limit", "12", "--llm", "random", "--seed", "4", "--quiet"]
    assert _invoke(*base, "--out", str(tmp_path / "whole"), env=env).exit_code == 0
    for i in (1, 2, 3):
        assert _invoke(*base, "--shard", f"{i}/3", "--out", str(tmp_path / f"s{i}"), env=env).exit_code == 0
    whole = _invoke("score", str(tmp_path / "whole"), "--format", "json", env=env)
    merged = _invoke("score", *(str(tmp_path / f"s{i}") for i in (1, 2, 3)), "--merge", "--format", "json", env=env)
    assert whole.exit_code == 0 and merged.exit_code == 0, merged.output

    def metrics(output: str) -> dict[str, Any]:
        data = json.loads(output)
        row = data[0] if isinstance(data, list) else data
        return {k: v for k, v in row.items() if k not in ("run", "path", "name")}

    assert metrics(merged.output) == metrics(whole.output)
    with pytest.raises(ConfigError, match="shard 2/3 missing"):
        _invoke("score", str(tmp_path / "s1"), str(tmp_path / "s3"), "--merge", env=env)


def test_data_check_strict_requires_every_published_file(data_dir: Path, tmp_path: Path) -> None:
    # A folder that holds what one R2R split needs, and nothing else of the published layout.
    partial = tmp_path / "data"
    shutil.copytree(data_dir / "connectivity", partial / "connectivity")
    (partial / "R2R").mkdir()
    shutil.copy(data_dir / "R2R" / "R2R_val_unseen.json", partial / "R2R")
    loose = runner.invoke(app, ["data", "check", "--data-dir", str(partial)])
    assert loose.exit_code == 0, loose.output
    strict = runner.invoke(app, ["data", "check", "--data-dir", str(partial), "--strict"])
    assert strict.exit_code == 1 and isinstance(strict.exception, DataError)
    assert "R2R" in str(strict.exception) or "REVERIE" in str(strict.exception)


def test_api_key_env_names_the_variable_sent_as_the_bearer_key(data_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(hashed_choice_responder) as srv:
        result = _invoke(
            "run", "--split", "val_unseen", "--limit", "1", "--max-steps", "2", "--objects", "annotations",
            "--llm", "openai:any", "--base-url", srv.base_url, "--api-key-env", "MY_LAB_KEY", "--cache", "off",
            "--out", str(tmp_path / "run"), "--quiet",
            env=_env(data_dir, MY_LAB_KEY="sk-lab-0123456789abcdef", OPENAI_API_KEY="sk-not-this-one"),
        )  # fmt: skip
        headers = [r.headers.get("authorization") for r in srv.requests]
    assert result.exit_code == 0, result.output
    assert headers and set(headers) == {"Bearer sk-lab-0123456789abcdef"}
    assert "sk-lab-0123456789abcdef" not in (tmp_path / "run" / "manifest.json").read_text()


def test_subset_seed_draws_another_72scenes_subset(data_dir: Path, tmp_path: Path) -> None:
    def drawn(seed: str, out: str) -> list[str]:
        result = _invoke(
            "run", "--split", "72scenes", "--llm", "stop", "--subset-seed", seed, "--limit", "15",
            "--out", str(tmp_path / out), "--quiet",
            env=_env(data_dir),
        )  # fmt: skip
        assert result.exit_code == 0, result.output
        lines = (tmp_path / out / "episodes.jsonl").read_text().splitlines()
        return sorted(json.loads(line)["instr_id"] for line in lines)

    assert drawn("0", "a") != drawn("1", "b")
    assert drawn("1", "c") == drawn("1", "b")
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert manifest["config"]["subset_seed"] == 1
