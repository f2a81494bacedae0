"""Cached prompt tokens through a whole run: server usage -> step -> episode -> summary, billed exactly."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.llm.cost import cost_usd
from mapgpt_cli.llm.models import load_prices, resolve_model
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.testing.scripted_server import ScriptedChatServer
from mapgpt_cli.testing.token_usage import TokenUsage

# Long scene captions make prompts pass OpenAI's 1024-token caching threshold part-way through
# an episode, as real captions do.
CAPTION = (
    "a bright room with wooden floors, white walls and a framed painting next to a doorway; a grey sofa faces "
    "a low table, tall windows look out on a garden, and a corridor leads on past a staircase with a metal railing"
)


def test_cached_tokens_are_recorded_everywhere_and_billed_at_the_cached_rate(data_dir: Path, tmp_path: Path) -> None:
    episodes = load_episodes(data_dir, "r2r", "val_unseen")[:6]
    captions = {
        f"{scan}_{vp}": CAPTION for scan in {e.scan for e in episodes} for vp in load_scan(data_dir, scan).viewpoints
    }
    (tmp_path / "captions.json").write_text(json.dumps(captions))
    prices = tmp_path / "prices.json"
    prices.write_text(
        json.dumps({"scripted-gpt": {"input_per_1m": 2.5, "output_per_1m": 10, "cached_input_per_1m": 1.25}})
    )
    spec = resolve_model("openai:scripted-gpt", load_prices(prices))
    with ScriptedChatServer(usage=TokenUsage()) as server:
        config = RunConfig.from_flags(
            {
                "llm": "openai:scripted-gpt",
                "observations": "text",
                "objects": "annotations",
                "base_url": server.base_url,
                "cache_mode": "off",
                "prices_file": prices,
                "captions_file": tmp_path / "captions.json",
                "split": "val_unseen",
                "data_dir": data_dir,
                "limit": 6,
                "max_concurrency": 2,
                "out": tmp_path / "run",
            }
        )
        result = execute_run(config)
        served = server.requests
    steps = [step for line in load_run(tmp_path / "run").episodes for step in line["steps"]]
    assert len(steps) == len(served)
    assert sum(s["cached_prompt_tokens"] for s in steps) == sum(r.cached_tokens for r in served) > 0
    for step in steps:
        assert step["cost_usd"] == cost_usd(
            spec, step["prompt_tokens"], step["completion_tokens"], step["cached_prompt_tokens"]
        )
    for line in load_run(tmp_path / "run").episodes:
        assert line["tokens"]["cached_prompt"] == sum(s["cached_prompt_tokens"] for s in line["steps"])
        assert line["cost_usd"] == sum(s["cost_usd"] for s in line["steps"])
    run = result.summary["run"]
    assert run["cached_prompt_tokens"] == sum(r.cached_tokens for r in served)
    assert run["llm"]["cached_prompt_tokens"] == run["cached_prompt_tokens"]
    assert result.progress.cached_prompt_tokens == run["cached_prompt_tokens"]
    full_price = cost_usd(spec, run["prompt_tokens"], run["completion_tokens"])
    saved = run["cached_prompt_tokens"] * (2.5 - 1.25) / 1_000_000
    assert abs(run["cost_usd"] - (full_price - saved)) < 1e-12
