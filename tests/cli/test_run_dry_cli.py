"""`mapgpt run --dry-run`: the estimate printed as a table or JSON, with nothing sent or written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app

runner = CliRunner()


@pytest.fixture()
def env(data_dir: Path) -> dict[str, str]:
    # A base URL that nothing listens on: a dry run must never reach it.
    return {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "http://127.0.0.1:9/v1", "OPENAI_API_KEY": ""}


def test_json_estimate_of_the_72scenes_gpt4o_setting_subset(
    env: dict[str, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["run", "--split", "72scenes", "--llm", "gpt-4o", "--limit", "6", "--dry-run", "--format", "json"]
    result = runner.invoke(app, [*args, "--max-connections", "3", "--latency-guess", "2"], env=env)
    assert result.exit_code == 0, result.output
    estimate = json.loads(result.stdout)
    assert estimate["episodes"] == 6 and estimate["model"] == "gpt-4o-2024-08-06"
    for key in ("calls", "input_tokens", "output_tokens", "cost_usd", "wall_time_s"):
        low, expected, high = (estimate[key][k] for k in ("low", "expected", "high"))
        assert 0 < low <= expected <= high, key
    assert estimate["wall_time_s"]["expected"] == pytest.approx(estimate["calls"]["expected"] * 2 / 3, abs=0.1)
    assert list(tmp_path.iterdir()) == []  # no run directory, no cache


def test_table_estimate(env: dict[str, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["run", "--split", "val_unseen", "--llm", "gpt-4", "--objects", "annotations", "--limit", "3", "--dry-run"]
    result = runner.invoke(app, args, env=env)
    assert result.exit_code == 0, result.output
    assert "gpt-4-0613" in result.stdout and "cl100k_base" in result.stdout
    for word in ("calls", "input tokens", "cost (USD)", "wall time", "expected"):
        assert word in result.stdout
    # gpt-4-0613 has no cached-input rate: the cached row must not read as a discount.
    assert "no cached-input price for this model: cached tokens are billed at the full input price" in result.stdout
    assert list(tmp_path.iterdir()) == []


def test_a_model_with_a_cached_rate_gets_no_full_price_note(env: dict[str, str]) -> None:
    args = ["run", "--split", "demo", "--llm", "gpt-4o", "--limit", "2", "--dry-run"]
    result = runner.invoke(app, args, env=env)
    assert result.exit_code == 0, result.output
    assert "of which cached" in result.stdout and "no cached-input price" not in result.stdout


def test_a_dry_run_needs_no_images_folder(env: dict[str, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A dry run reads no image: a folder not rendered yet (the sweep spec's `images = "views"`) is noted, not refused.
    monkeypatch.chdir(tmp_path)
    args = ["run", "--split", "72scenes", "--llm", "gpt-4o", "--limit", "2", "--images", "views", "--dry-run"]
    result = runner.invoke(app, args, env=env)
    assert result.exit_code == 0, result.output
    assert "images folder views does not exist (yet)" in result.stdout
    repo = Path(__file__).resolve().parents[2]
    # Three episodes a cell: nine cells of 216 priced offline would take a minute and a half.
    sweep = [
        "sweep",
        str(repo / "examples" / "sweeps" / "table5.toml"),
        "--dry-run",
        "--format",
        "json",
        "--limit",
        "3",
    ]
    result = runner.invoke(app, [*sweep, "--out", str(tmp_path / "s")], env=env)
    assert result.exit_code == 0, result.output
    assert len(json.loads(result.stdout)["cells"]) == 9
    assert list(tmp_path.iterdir()) == []
