"""The lockstep Batch API backend on 10 real R2R val_unseen episodes, against the loopback servers.

A direct run (Chat Completions, one request per step) and a batched run (one batch per round)
use the same deterministic responder, so their episode lines must agree in everything but
timing, cache and cost fields; batch costs are half the direct ones. Failed lines are retried
in the next round, within a bound; an expired batch's unanswered half goes into the next round;
a cancelled run resumes the batch in flight instead of creating it again, also when the process
died between creating a batch and recording it.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.agent.mapgpt import MapGPTAgent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.errors import FatalLLMError
from mapgpt_cli.llm.batch import BatchClient, BatchInfo
from mapgpt_cli.llm.batching import LockstepBackend, RoundStatus
from mapgpt_cli.llm.cache import ResponseCache
from mapgpt_cli.llm.client import ChatClient
from mapgpt_cli.llm.models import ModelSpec, batch_priced, resolve_model
from mapgpt_cli.runs.batch_journal import BatchJournal
from mapgpt_cli.runs.manifest import build_manifest
from mapgpt_cli.runs.runner import run_episodes
from mapgpt_cli.runs.store import RunStore
from mapgpt_cli.testing import FaultPlan, ScriptedChatServer, ScriptedHTTPError
from mapgpt_cli.testing.batch_server import BatchAPIServer, LineFaultPlan
from tests.reliability._support import HashedModel, behaviour

EPISODES = 10
PRICES = {"scripted-gpt": {"input_per_1m": 2.0, "output_per_1m": 8.0}}
FAST = {"backoff_base_s": 0.005, "backoff_max_s": 0.02}


class _Stop(BaseException):
    """Ends a run the way a kill would: not an Exception, so nothing records or cleans up after it."""


@pytest.fixture(scope="module")
def episodes(data_dir: Path) -> list[Episode]:
    return load_episodes(data_dir, "r2r", "val_unseen")[:EPISODES]


@pytest.fixture(scope="module")
def spec() -> ModelSpec:
    return resolve_model("openai:scripted-gpt", PRICES)


def _open_store(run_dir: Path, data_dir: Path) -> RunStore:
    config = {"dataset": "r2r", "split": "val_unseen", "llm": "openai:scripted-gpt"}
    return RunStore.open(run_dir, build_manifest(config, {"limit": EPISODES}, data_dir, {}))


async def _direct(data_dir: Path, episodes: list[Episode], spec: ModelSpec, base_url: str, run_dir: Path) -> None:
    store = _open_store(run_dir, data_dir)
    client = ChatClient(base_url, **FAST)
    agent = MapGPTAgent(MapGPTOptions().for_model(spec), client, spec, data_dir=data_dir)
    try:
        await run_episodes(agent, episodes, store, data_dir=data_dir, max_concurrency=4)
    finally:
        await client.aclose()
        store.close()


async def _batched(
    data_dir: Path,
    episodes: list[Episode],
    spec: ModelSpec,
    base_url: str,
    work: Path,
    *,
    journal: BatchJournal | None = None,
    on_status: Callable[[RoundStatus], None] | None = None,
    **backend_kw: Any,
) -> LockstepBackend:
    run_dir = work / "run"
    store = _open_store(run_dir, data_dir)
    cache = ResponseCache(work / "responses.sqlite")
    client = ChatClient(base_url, cache=cache, **FAST)
    backend = LockstepBackend(
        client,
        BatchClient(base_url, **FAST),
        run_id="test-run",
        journal=journal if journal is not None else BatchJournal(run_dir),
        poll_s=0.01,
        on_status=on_status,
        **backend_kw,
    )
    priced = batch_priced(spec)
    agent = MapGPTAgent(MapGPTOptions().for_model(priced), backend, priced, data_dir=data_dir)
    try:
        await run_episodes(agent, episodes, store, data_dir=data_dir, max_concurrency=len(episodes), tracker=backend)
    finally:
        await backend.aclose()
        await client.aclose()
        cache.close()
        store.close()
    return backend


def _lines(run_dir: Path) -> dict[str, dict[str, Any]]:
    with open(run_dir / "episodes.jsonl", encoding="utf-8") as handle:
        return {line["instr_id"]: line for line in map(json.loads, handle)}


def _same_behaviour(a: dict[str, Any], b: dict[str, Any]) -> bool:
    def strip(line: dict[str, Any]) -> dict[str, Any]:
        kept = behaviour(line)
        kept.pop("cost_usd")
        kept["steps"] = [{k: v for k, v in s.items() if k != "cost_usd"} for s in kept["steps"]]
        return kept

    return strip(a) == strip(b)


@pytest.fixture(scope="module")
def chat_server():
    with ScriptedChatServer(HashedModel()) as srv:
        yield srv


@pytest.fixture(scope="module")
def direct(data_dir, episodes, spec, chat_server, tmp_path_factory) -> dict[str, dict[str, Any]]:
    run_dir = tmp_path_factory.mktemp("direct") / "run"
    asyncio.run(_direct(data_dir, episodes, spec, chat_server.base_url, run_dir))
    return _lines(run_dir)


def test_batched_run_equals_direct_run_at_half_the_cost(data_dir, episodes, spec, direct, chat_server, tmp_path):
    statuses: list[RoundStatus] = []
    with BatchAPIServer(HashedModel(), complete_after_s=0.02) as server:
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path, on_status=statuses.append))
        batches = server.batches()
        lines_sent = [line for b in batches for line in server.batch_lines(b["id"])]
    batched = _lines(tmp_path / "run")
    assert set(batched) == set(direct)
    for instr_id, line in direct.items():
        assert _same_behaviour(line, batched[instr_id]), instr_id
        assert batched[instr_id]["cost_usd"] == pytest.approx(line["cost_usd"] / 2)
        assert line["cost_usd"] > 0
    # One batch per round; a round holds one line per episode still walking.
    longest = max(len(line["steps"]) for line in direct.values())
    assert len(batches) == longest == backend.stats.rounds == backend.stats.batches_created
    assert [b["metadata"]["mapgpt_round"] for b in batches] == [str(n) for n in range(1, longest + 1)]
    assert batches[0]["request_counts"]["total"] == EPISODES
    assert sum(b["request_counts"]["total"] for b in batches) == sum(len(x["steps"]) for x in direct.values())
    # Each line's body is the exact body the direct client posted.
    posted = sorted(json.dumps(r.body, sort_keys=True) for r in chat_server.requests if r.path.endswith("/completions"))
    sent = sorted(json.dumps(line["body"], sort_keys=True) for line in lines_sent)
    assert sent == posted
    assert {line["url"] for line in lines_sent} == {"/v1/chat/completions"}
    assert statuses[-1].status == "done" and statuses[-1].round == longest
    assert any(s.status == "in_progress" for s in statuses)
    # The journal holds each batch's three events, in order.
    events = [e["event"] for e in BatchJournal(tmp_path / "run").events]
    assert events == ["creating", "created", "finished"] * longest


def test_a_rerun_answers_from_the_cache_and_sends_nothing(data_dir, episodes, spec, direct, tmp_path):
    with BatchAPIServer(HashedModel()) as server:
        asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path / "first"))
        first = server.creates
        (tmp_path / "first" / "run").rename(tmp_path / "old-run")  # a fresh run directory, the same cache
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path / "first"))
        assert server.creates == first
    assert backend.stats.rounds == 0 and backend.stats.cache_hits == sum(len(x["steps"]) for x in direct.values())
    rerun = _lines(tmp_path / "first" / "run")
    assert all(_same_behaviour(direct[i], rerun[i]) for i in direct)
    assert all(line["cost_usd"] == 0 for line in rerun.values())  # cache hits cost nothing


def test_failed_lines_are_retried_in_the_next_round(data_dir, episodes, spec, direct, tmp_path):
    faults = LineFaultPlan(rate=0.3, seed=3, fail_attempts=1)
    with BatchAPIServer(HashedModel(), line_faults=faults) as server:
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        retried = [cid for cid, n in server.line_attempts.items() if n == 2]
        assert retried and max(server.line_attempts.values()) == 2
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)
    assert backend.stats.lines_failed == len(retried)
    assert sum(line["retries"] for line in batched.values()) == len(retried)


def test_a_line_that_keeps_failing_ends_its_episode_with_an_api_error(data_dir, episodes, spec, tmp_path):
    faults = LineFaultPlan(rate=1.0, fail_attempts=99, status=503)
    with BatchAPIServer(HashedModel(), line_faults=faults) as server:
        asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path, max_line_attempts=2))
        assert set(server.line_attempts.values()) == {2}
        assert server.creates == 2
    batched = _lines(tmp_path / "run")
    assert len(batched) == EPISODES
    for line in batched.values():
        assert line["status"] == "api_error"
        assert "failed in 2 rounds" in line["error"] and "503" in line["error"]


def test_an_expired_batch_sends_its_unanswered_half_again(data_dir, episodes, spec, direct, tmp_path):
    with BatchAPIServer(HashedModel(), expire_batches=(0,)) as server:
        asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        batches = server.batches()
    assert batches[0]["status"] == "expired"
    assert batches[0]["request_counts"] == {"total": EPISODES, "completed": EPISODES // 2, "failed": EPISODES // 2}
    assert batches[1]["request_counts"]["total"] == EPISODES  # the expired half and the next steps of the rest
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)


def _stop_after_creates(server: BatchAPIServer, creates: int) -> Callable[[RoundStatus], None]:
    def on_status(status: RoundStatus) -> None:
        if status.status == "in_progress" and server.creates >= creates:
            raise _Stop

    return on_status


def test_a_restarted_run_polls_the_batch_in_flight(data_dir, episodes, spec, direct, tmp_path):
    with BatchAPIServer(HashedModel(), complete_after_s=0.05) as reference:
        asyncio.run(_batched(data_dir, episodes, spec, reference.base_url, tmp_path / "reference"))
    with BatchAPIServer(HashedModel(), complete_after_s=0.05) as server:
        with pytest.raises(_Stop):
            asyncio.run(
                _batched(data_dir, episodes, spec, server.base_url, tmp_path, on_status=_stop_after_creates(server, 3))
            )
        assert server.creates == 3
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        assert server.creates == reference.creates  # the batch of round 3 was polled, not made again
        assert backend.stats.batches_resumed == 1
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)


class _DiesAfterCreate(BatchJournal):
    """A journal whose process "dies" right after the server made a batch, before it is recorded."""

    def __init__(self, run_dir: Path, round_no: int) -> None:
        super().__init__(run_dir)
        self.round_no = round_no

    def record_created(self, round_no: int, digest: str, batch: BatchInfo) -> None:
        if round_no == self.round_no:
            raise _Stop
        super().record_created(round_no, digest, batch)


def test_a_batch_created_but_never_recorded_is_found_on_the_server(data_dir, episodes, spec, direct, tmp_path):
    with BatchAPIServer(HashedModel()) as server:
        journal = _DiesAfterCreate(tmp_path / "run", round_no=2)
        with pytest.raises(_Stop):
            asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path, journal=journal))
        assert server.creates == 2
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        assert server.calls["list"] >= 1
        assert backend.stats.batches_resumed == 1
        longest = max(len(line["steps"]) for line in direct.values())
        assert server.creates == longest
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)


class _NoJsonSchema(HashedModel):
    """A model server that refuses response_format json_schema, as some OpenAI-compatible servers do."""

    def __call__(self, request: dict[str, Any]) -> str:
        fmt = request.get("response_format")
        if isinstance(fmt, dict) and fmt.get("type") == "json_schema":
            raise ScriptedHTTPError(400, "response_format json_schema is not supported", param="response_format")
        return super().__call__(request)


def test_a_refused_response_format_steps_down_as_the_direct_client_does(data_dir, episodes, tmp_path):
    spec = replace(resolve_model("openai:scripted-gpt", PRICES), output="json")
    with ScriptedChatServer(HashedModel(), faults=FaultPlan(reject_json_schema=True)) as chat:
        asyncio.run(_direct(data_dir, episodes, spec, chat.base_url, tmp_path / "direct"))
        direct_formats = {r.response_format for r in chat.requests if r.status == 200}
    with BatchAPIServer(_NoJsonSchema()) as server:
        backend = asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        sent = [
            line["body"]["response_format"]["type"] for b in server.batches() for line in server.batch_lines(b["id"])
        ]
    assert direct_formats == {"json_object"}
    # The first round asks for json_schema and is refused; the same requests go again as json_object.
    assert sent[:EPISODES] == ["json_schema"] * EPISODES and set(sent[EPISODES:]) == {"json_object"}
    assert backend.stats.lines_failed == 0
    direct = _lines(tmp_path / "direct")
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)


async def _stale_batch(base_url: str, lines: bytes) -> BatchInfo:
    async with BatchClient(base_url, **FAST) as client:
        return await client.create_batch(await client.upload_file(lines), {"mapgpt_run": "test-run"})


def test_a_batch_left_open_that_carries_none_of_the_requests_does_not_stall_the_run(
    data_dir, episodes, spec, direct, tmp_path
):
    line = {"custom_id": "unrelated", "method": "POST", "url": "/v1/chat/completions", "body": {"model": "m"}}
    with BatchAPIServer(HashedModel()) as server:
        stale = asyncio.run(_stale_batch(server.base_url, (json.dumps(line) + "\n").encode()))
        _open_store(tmp_path / "run", data_dir).close()  # a run directory, then a journal in it
        BatchJournal(tmp_path / "run").record_created(1, "unrelated-digest", stale)
        # A stalled run would wait forever: bound it.
        backend = asyncio.run(asyncio.wait_for(_batched(data_dir, episodes, spec, server.base_url, tmp_path), 60))
        assert backend.stats.batches_resumed == 1
        assert server.creates == 1 + max(len(line["steps"]) for line in direct.values())
    assert BatchJournal(tmp_path / "run").open_batches() == []
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)


def test_a_batch_that_failed_validation_stops_the_run_once(data_dir, episodes, spec, direct, tmp_path):
    with BatchAPIServer(HashedModel()) as server:
        failed = asyncio.run(_stale_batch(server.base_url, b"not json\n"))
        assert failed.status == "failed"
        _open_store(tmp_path / "run", data_dir).close()
        BatchJournal(tmp_path / "run").record_created(1, "bad-digest", failed)
        with pytest.raises(FatalLLMError, match=f"batch {failed.id} of round 1 failed validation: invalid_json_line"):
            asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
        # Recorded as finished: the same command goes on without it.
        asyncio.run(_batched(data_dir, episodes, spec, server.base_url, tmp_path))
    batched = _lines(tmp_path / "run")
    assert all(_same_behaviour(direct[i], batched[i]) for i in direct)
