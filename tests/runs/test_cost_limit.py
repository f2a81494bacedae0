"""--cost-limit: no new episode starts once the spend reaches the limit; a higher limit continues."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing import ScriptedChatServer, first_move_responder


def _options(base_url: str, out: Path, prices: Path, limit_usd: float) -> RunConfig:
    client = ClientConfig(base_url=base_url, cache_mode="off", prices_file=prices)
    agent = AgentConfig(llm="openai:priced")
    return RunConfig(
        agent=agent, client=client, split="demo", limit=12, out=out, max_concurrency=1, cost_limit_usd=limit_usd
    )


def test_cost_limit_stops_new_episodes_and_a_higher_limit_resumes(tmp_path: Path) -> None:
    prices = tmp_path / "prices.json"
    # Expensive enough that one demo episode (a few thousand prompt tokens per step) costs cents.
    prices.write_text(json.dumps({"priced": {"input_per_1m": 10.0, "output_per_1m": 30.0}}))
    out = tmp_path / "run"
    with ScriptedChatServer(first_move_responder) as server:
        first = execute_run(_options(server.base_url, out, prices, limit_usd=0.05))
        per_episode = first.progress.cost_usd / first.progress.done
        assert first.summary["run"]["stopped_by_cost_limit"]
        assert 0 < first.progress.done < 12
        # One episode may start just under the limit and end above it, never more.
        assert first.progress.cost_usd - per_episode * 1.5 < 0.05 <= first.progress.cost_usd
        done_before = first.progress.done
        second = execute_run(_options(server.base_url, out, prices, limit_usd=100.0))
    assert not second.summary["run"]["stopped_by_cost_limit"]
    assert second.progress.skipped == done_before and second.progress.done == 12
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == len({json.loads(line)["instr_id"] for line in lines}) == 12
