"""The Batch API client against the loopback Batch API server: files, batches, paging, cancel, retries."""

from __future__ import annotations

import asyncio
import json
import socket
from collections.abc import Awaitable
from typing import Any, TypeVar

import pytest

from mapgpt_cli.errors import FatalLLMError, LLMError
from mapgpt_cli.llm.batch import BatchClient, BatchInfo
from mapgpt_cli.llm.batch_files import parse_result_lines
from mapgpt_cli.testing.batch_server import BatchAPIServer, LineFaultPlan
from tests.llm._support import OPTIONS_PROMPT

T = TypeVar("T")
FAST = {"backoff_base_s": 0.005, "backoff_max_s": 0.02, "timeout_s": 5.0}


def run(coro: Awaitable[T]) -> T:
    return asyncio.run(coro)  # type: ignore[arg-type]


def _jsonl(custom_ids: list[str]) -> bytes:
    lines = []
    for custom_id in custom_ids:
        body = {"model": "scripted-gpt", "messages": [{"role": "user", "content": OPTIONS_PROMPT}], "temperature": 0.0}
        lines.append(
            json.dumps({"custom_id": custom_id, "method": "POST", "url": "/v1/chat/completions", "body": body})
        )
    return ("\n".join(lines) + "\n").encode()


async def _submit(client: BatchClient, custom_ids: list[str], **metadata: str) -> BatchInfo:
    file_id = await client.upload_file(_jsonl(custom_ids))
    return await client.create_batch(file_id, metadata or {"purpose": "test"})


async def _wait(client: BatchClient, batch: BatchInfo) -> BatchInfo:
    while not batch.done:
        await asyncio.sleep(0.01)
        batch = await client.retrieve_batch(batch.id)
    return batch


def test_upload_create_poll_and_download():
    async def scenario(server: BatchAPIServer) -> tuple[BatchInfo, BatchInfo, list[Any]]:
        async with BatchClient(server.base_url, **FAST) as client:
            created = await _submit(client, ["a", "b", "c"], mapgpt_run="r1")
            done = await _wait(client, created)
            assert done.output_file_id is not None
            return created, done, parse_result_lines(await client.file_content(done.output_file_id), "out")

    with BatchAPIServer(complete_after_s=0.05) as server:
        created, done, lines = run(scenario(server))
        assert server.calls["upload"] == 1 and server.creates == 1 and server.calls["retrieve"] >= 1
    assert created.status == "in_progress" and created.metadata == {"mapgpt_run": "r1"}
    assert done.status == "completed" and done.error_file_id is None
    assert (done.counts.total, done.counts.completed, done.counts.failed) == (3, 3, 0)
    assert [line.custom_id for line in lines] == ["a", "b", "c"]
    assert all(line.status_code == 200 and line.error is None for line in lines)
    # The scripted responder picked the first way forward of the prompt's options.
    assert all("Action: B" in line.body["choices"][0]["message"]["content"] for line in lines)
    assert all(line.body["usage"]["prompt_tokens"] > 0 for line in lines)


def test_failed_lines_land_in_the_error_file():
    async def scenario(server: BatchAPIServer) -> tuple[BatchInfo, list[Any]]:
        async with BatchClient(server.base_url, **FAST) as client:
            done = await _wait(client, await _submit(client, [f"id-{n}" for n in range(20)]))
            assert done.error_file_id is not None
            return done, parse_result_lines(await client.file_content(done.error_file_id), "errors")

    with BatchAPIServer(line_faults=LineFaultPlan(rate=0.5, seed=1, status=500)) as server:
        done, errors = run(scenario(server))
    assert done.status == "completed" and 0 < done.counts.failed < 20
    assert len(errors) == done.counts.failed
    assert all(line.status_code == 500 and "scripted 500" in (line.error or "") for line in errors)


def test_listing_pages_through_every_batch_newest_first():
    async def scenario(server: BatchAPIServer) -> tuple[list[str], list[str], BatchInfo | None]:
        async with BatchClient(server.base_url, **FAST) as client:
            made = [(await _submit(client, ["x"], n=str(n))).id for n in range(5)]
            listed = [b.id async for b in client.list_batches(page_size=2)]
            return made, listed, await client.find_batch({"n": "3"})

    with BatchAPIServer() as server:
        made, listed, found = run(scenario(server))
        assert server.calls["list"] == 3 + 1  # three pages, then find_batch's first page holds n=3
    assert listed == list(reversed(made))
    assert found is not None and found.id == made[3]


def test_cancel_moves_a_batch_to_cancelled_with_its_lines_unanswered():
    async def scenario(server: BatchAPIServer) -> tuple[BatchInfo, BatchInfo, list[Any]]:
        async with BatchClient(server.base_url, **FAST) as client:
            batch = await _submit(client, ["a", "b"])
            cancelling = await client.cancel_batch(batch.id)
            done = await _wait(client, cancelling)
            assert done.error_file_id is not None
            return cancelling, done, parse_result_lines(await client.file_content(done.error_file_id), "errors")

    with BatchAPIServer(complete_after_s=60) as server:
        cancelling, done, errors = run(scenario(server))
    assert cancelling.status == "cancelling" and done.status == "cancelled"
    assert [(e.custom_id, e.status_code) for e in errors] == [("a", None), ("b", None)]
    assert all((e.error or "").startswith("batch_cancelled") for e in errors)


def test_an_invalid_input_file_fails_validation_with_the_reason():
    async def scenario(server: BatchAPIServer) -> BatchInfo:
        async with BatchClient(server.base_url, **FAST) as client:
            content = _jsonl(["same", "same"])
            return await client.create_batch(await client.upload_file(content), {})

    with BatchAPIServer() as server:
        batch = run(scenario(server))
    assert batch.status == "failed"
    assert batch.errors is not None and "used more than once" in batch.errors and "line 2" in batch.errors


def test_transient_answers_are_retried():
    async def scenario(server: BatchAPIServer) -> tuple[BatchInfo, int]:
        async with BatchClient(server.base_url, **FAST) as client:
            batch = await _wait(client, await _submit(client, ["a"]))
            return batch, client.retries

    with BatchAPIServer(http_faults=(429, 503, None, 500)) as server:
        batch, retries = run(scenario(server))
        assert server.calls["upload"] == 1 and server.creates == 1
    assert batch.status == "completed" and retries == 2  # the upload's two, then the create's own loop
    with BatchAPIServer(http_faults=(500,) * 10) as server:
        with pytest.raises(LLMError, match="HTTP 500"):
            run(scenario(server))


def test_a_create_whose_answer_was_lost_is_found_not_repeated():
    async def scenario(server: BatchAPIServer) -> BatchInfo:
        async with BatchClient(server.base_url, **FAST) as client:
            file_id = await client.upload_file(_jsonl(["a"]))
            return await client.create_batch(file_id, {"mapgpt_requests": "digest-1"})

    with BatchAPIServer(http_faults=(None, "lost:502")) as server:
        batch = run(scenario(server))
        assert server.creates == 1 and server.calls["list"] == 1
        assert batch.id == server.batches()[0]["id"]


def test_refused_key_and_missing_server_stop_the_run():
    async def retrieve(base_url: str) -> BatchInfo:
        async with BatchClient(base_url, api_key="sk-secret-123", **FAST) as client:
            return await client.retrieve_batch("batch-1")

    with BatchAPIServer(http_faults=(401,)) as server:
        with pytest.raises(FatalLLMError, match="refused the key") as info:
            run(retrieve(server.base_url))
        assert "sk-secret-123" not in str(info.value)
    with BatchAPIServer() as server:
        with pytest.raises(LLMError, match="No such Batch object"):
            run(retrieve(server.base_url))
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(FatalLLMError, match="unreachable"):
        run(retrieve(f"http://127.0.0.1:{port}/v1"))


def test_result_lines_that_are_not_json_name_the_file():
    with pytest.raises(LLMError, match="file-9 line 2 is not JSON"):
        parse_result_lines(b'{"custom_id": "a", "response": {"status_code": 200, "body": {}}}\n{oops\n', "file-9")
