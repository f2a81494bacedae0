"""The dry-run estimate against a real loopback run whose server counts tokens with the real tokenizer."""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.dry_run import (
    DEFAULT_OUTPUT_TOKENS_PER_STEP,
    Range,
    estimate_run,
    read_like_run,
)
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.walks import dry_image
from mapgpt_cli.testing.scripted_server import ScriptedChatServer
from mapgpt_cli.testing.token_usage import TokenUsage

MODEL = "openai:scripted-gpt"
PRICES = {"scripted-gpt": {"input_per_1m": 2.5, "output_per_1m": 10.0, "cached_input_per_1m": 1.25}}
LIMIT = 30


@pytest.fixture(scope="module")
def loopback_runs(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Run A (the first 30 val_unseen episodes) and run B (another slice, the --like run) over real HTTP."""
    work = tmp_path_factory.mktemp("estimate")
    prices = work / "prices.json"
    prices.write_text(json.dumps(PRICES))
    ids = [ep.instr_id for ep in load_episodes(data_dir, "r2r", "val_unseen")]
    with ScriptedChatServer(usage=TokenUsage()) as server:
        served = dict(
            llm=MODEL,
            observations="text",
            objects="annotations",
            base_url=server.base_url,
            cache_mode="off",
            prices_file=prices,
            split="val_unseen",
            data_dir=data_dir,
        )
        measured = execute_run(RunConfig.from_flags({**served, "limit": LIMIT, "out": work / "a"}))
        execute_run(RunConfig.from_flags({**served, "episode_ids": tuple(ids[300:320]), "out": work / "b"}))
        requests = server.request_count
    return {"work": work, "prices": prices, "measured": measured.summary["run"], "requests": requests}


def _config(data_dir: Path, prices: Path | None, **flags: Any) -> RunConfig:
    values: dict[str, Any] = {
        "llm": MODEL,
        "observations": "text",
        "objects": "annotations",
        "prices_file": prices,
        "split": "val_unseen",
        "data_dir": data_dir,
        "limit": LIMIT,
    }
    values.update(flags)
    return RunConfig.from_flags(values)


def _within(rng: Range, value: float) -> bool:
    return rng.low <= value <= rng.high


def test_expected_cost_is_within_15_percent_of_the_measured_run_and_brackets_it(
    loopback_runs: dict[str, Any], data_dir: Path
) -> None:
    measured = loopback_runs["measured"]
    assert measured["cost_usd"] > 0 and measured["llm"]["http_calls"] > 0
    estimate = estimate_run(_config(data_dir, loopback_runs["prices"]), like=loopback_runs["work"] / "b")
    assert estimate.episodes == LIMIT and estimate.source.startswith("like ")
    assert abs(estimate.cost_usd.expected - measured["cost_usd"]) <= 0.15 * measured["cost_usd"]
    assert abs(estimate.input_tokens.expected - measured["prompt_tokens"]) <= 0.15 * measured["prompt_tokens"]
    assert _within(estimate.cost_usd, measured["cost_usd"])
    assert _within(estimate.input_tokens, measured["prompt_tokens"])
    assert _within(estimate.output_tokens, measured["completion_tokens"])
    assert _within(estimate.calls, measured["llm"]["http_calls"])


def test_dry_run_sends_nothing_and_writes_nothing(
    loopback_runs: dict[str, Any], data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with ScriptedChatServer(usage=TokenUsage()) as server:
        estimate_run(_config(data_dir, write_prices(tmp_path), base_url=server.base_url, limit=3))
        assert server.request_count == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prices.json"]  # no run directory, no cache


def write_prices(folder: Path) -> Path:
    path = folder / "prices.json"
    path.write_text(json.dumps(PRICES))
    return path


def test_defaults_without_like_follow_the_annotated_paths(data_dir: Path, tmp_path: Path) -> None:
    estimate = estimate_run(_config(data_dir, write_prices(tmp_path), limit=5))
    episodes = load_episodes(data_dir, "r2r", "val_unseen")[:5]
    assert estimate.source == "defaults"
    assert estimate.steps_per_episode.expected == statistics.fmean(min(15, max(4, len(e.gt_path))) for e in episodes)
    assert (estimate.steps_per_episode.low, estimate.steps_per_episode.high) == (4.0, 15.0)
    assert estimate.output_tokens_per_step == Range(*DEFAULT_OUTPUT_TOKENS_PER_STEP)
    assert estimate.cost_usd.low < estimate.cost_usd.expected < estimate.cost_usd.high
    as_json = estimate.as_dict()
    for key in ("calls", "input_tokens", "output_tokens", "cost_usd", "wall_time_s"):
        assert set(as_json[key]) == {"low", "expected", "high"}
    # Wall time: calls spread over min(K, episodes) lanes at the assumed latency.
    assert estimate.wall_time_s.expected == pytest.approx(estimate.calls.expected * estimate.latency_s / 5)


def test_images_are_counted_by_rule_without_any_image_file(data_dir: Path) -> None:
    ref = dry_image(3, Path("/nowhere/scan/vp/14.jpg"))  # never opened
    assert ref.place_id == 3 and ref.data_uri.endswith("14.jpg")
    text = estimate_run(_config(data_dir, None, llm="gpt-4o", limit=3))
    images = estimate_run(_config(data_dir, None, llm="gpt-4o", observations=None, limit=3))
    assert any("counted by rule" in note for note in images.notes)
    assert images.model == "gpt-4o-2024-08-06" and images.tokenizer == "o200k_base"
    # Every call carries at least a few images of 85 tokens on top of much the same text.
    assert images.input_tokens.expected > text.input_tokens.expected + 2 * 85 * images.calls.expected


def test_latency_guess_and_rate_limits_set_the_wall_time(data_dir: Path, tmp_path: Path) -> None:
    prices = write_prices(tmp_path)
    estimate = estimate_run(_config(data_dir, prices, limit=4, max_concurrency=2), latency_guess_s=3.0)
    assert estimate.latency_s == 3.0
    assert estimate.wall_time_s.expected == pytest.approx(estimate.calls.expected * 3.0 / 2)
    slow = estimate_run(_config(data_dir, prices, limit=4, max_concurrency=2, rpm=6), latency_guess_s=3.0)
    assert slow.wall_time_s.expected == pytest.approx(slow.calls.expected / 6 * 60)


def test_bad_requests_are_one_line_errors(data_dir: Path, tmp_path: Path, loopback_runs: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match="calls no model"):
        estimate_run(_config(data_dir, None, llm="heuristic"))
    with pytest.raises(ConfigError, match="--latency-guess"):
        estimate_run(_config(data_dir, loopback_runs["prices"]), latency_guess_s=0.0)
    heuristic = execute_run(_config(data_dir, None, llm="heuristic", limit=2, out=tmp_path / "h"))
    with pytest.raises(DataError, match="no finished episode with model replies"):
        read_like_run(heuristic.run_dir)
    with pytest.raises(DataError, match="not a run directory"):
        read_like_run(tmp_path / "missing")
