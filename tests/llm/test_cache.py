"""ResponseCache: hits skip HTTP, modes, keys, no secrets on disk, integrity under concurrent writers."""

from __future__ import annotations

import asyncio
import hashlib
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mapgpt_cli.errors import DataError, LLMError
from mapgpt_cli.llm import ChatRequest
from mapgpt_cli.llm.cache import ResponseCache, canonical_request_json, default_cache_path, request_key
from mapgpt_cli.testing import FaultPlan, ScriptedChatServer, ScriptedHTTPError
from tests.llm._support import API_KEY, fast_client, image_part, run, user_request

BASE = "http://127.0.0.1:8000/v1"


async def _complete_all(base_url, cache, requests, mode="read-write", **kwargs):
    async with fast_client(base_url, cache=cache, cache_mode=mode, **kwargs) as client:
        responses = [await client.complete(r) for r in requests]
        return responses, client.stats


def test_a_hit_makes_no_http_call_and_returns_the_same_response(tmp_path):
    with ScriptedChatServer() as srv, ResponseCache(tmp_path / "c.sqlite") as cache:
        (first, second), stats = run(_complete_all(srv.base_url, cache, [user_request(), user_request()]))
        assert srv.request_count == 1
    assert not first.cache_hit and second.cache_hit
    assert stats.http_calls == 1 and stats.cache_hits == 1
    for field in ("text", "prompt_tokens", "completion_tokens", "raw", "response_format_used", "finish_reason"):
        assert getattr(first, field) == getattr(second, field)
    assert second.retries == 0


def test_recorded_responses_survive_a_new_process_state(tmp_path):
    path = tmp_path / "c.sqlite"
    with ScriptedChatServer() as srv:
        with ResponseCache(path) as cache:
            (recorded,), _ = run(_complete_all(srv.base_url, cache, [user_request()]))
        # A new cache object and a new event loop, in read-only (CI) mode.
        with ResponseCache(path) as cache:
            (replayed,), stats = run(_complete_all(srv.base_url, cache, [user_request()], mode="read-only"))
        assert srv.request_count == 1
    assert replayed.cache_hit and replayed.text == recorded.text and replayed.raw == recorded.raw
    assert stats.http_calls == 0


def test_read_only_miss_is_an_error_without_http(tmp_path):
    with ScriptedChatServer() as srv, ResponseCache(tmp_path / "c.sqlite") as cache:
        with pytest.raises(LLMError, match="cache miss in read-only mode for scripted-model request [0-9a-f]{12}"):
            run(_complete_all(srv.base_url, cache, [user_request()], mode="read-only"))
        assert srv.request_count == 0


def test_off_mode_neither_reads_nor_writes(tmp_path):
    with ScriptedChatServer() as srv, ResponseCache(tmp_path / "c.sqlite") as cache:
        responses, stats = run(_complete_all(srv.base_url, cache, [user_request()] * 2, mode="off"))
        assert srv.request_count == 2 and len(cache) == 0
    assert not any(r.cache_hit for r in responses) and stats.cache_hits == 0


def test_errors_are_never_cached(tmp_path):
    def refuse(_request):
        raise ScriptedHTTPError(400, "context length exceeded")

    with ResponseCache(tmp_path / "c.sqlite") as cache:
        with ScriptedChatServer(refuse) as srv:
            with pytest.raises(LLMError):
                run(_complete_all(srv.base_url, cache, [user_request()]))
        with ScriptedChatServer(faults=FaultPlan(rate=1.0, kinds=("502",))) as srv:
            with pytest.raises(LLMError):
                run(_complete_all(srv.base_url, cache, [user_request()], max_attempts=2))
        assert len(cache) == 0
        # A success after transient failures is cached once.
        with ScriptedChatServer(faults=FaultPlan(script=("502",))) as srv:
            run(_complete_all(srv.base_url, cache, [user_request()]))
        assert len(cache) == 1


def test_the_fallback_level_is_cached_with_the_response(tmp_path):
    schema = {"type": "object", "properties": {"action": {"type": "string"}}}
    request = user_request(response_format="json_schema", json_schema=schema)
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        with ScriptedChatServer(faults=FaultPlan(reject_json_schema=True)) as srv:
            (first,), _ = run(_complete_all(srv.base_url, cache, [request]))
            (second,), _ = run(_complete_all(srv.base_url, cache, [request]))
            assert srv.request_count == 2  # the rejected json_schema call and the json_object call
    assert first.response_format_used == second.response_format_used == "json_object" and second.cache_hit


def test_key_covers_every_request_field():
    base = user_request(max_tokens=100)
    variants = [
        user_request("another prompt", max_tokens=100),
        user_request(model="other-model", max_tokens=100),
        user_request(temperature=0.7, max_tokens=100),
        user_request(max_tokens=101),
        user_request(max_tokens=100, response_format="json_object"),
        user_request(max_tokens=100, response_format="json_schema", json_schema={"type": "object"}),
        user_request(max_tokens=100, response_format="json_schema", json_schema={"type": "array"}),
    ]
    keys = {request_key(base, BASE)} | {request_key(v, BASE) for v in variants}
    keys.add(request_key(base, "http://127.0.0.1:8001/v1"))
    assert len(keys) == len(variants) + 2
    assert request_key(base, BASE) == request_key(user_request(max_tokens=100), BASE + "/")
    assert request_key(user_request(temperature=0), BASE) == request_key(user_request(temperature=0.0), BASE)


def test_images_are_keyed_by_the_hash_of_their_bytes():
    def with_image(data: bytes) -> ChatRequest:
        content = [{"type": "text", "text": "Image 1:"}, image_part(data)]
        return ChatRequest("m", ({"role": "user", "content": content},))

    picture, other = b"\xff\xd8\xff" + bytes(range(256)) * 40, b"\xff\xd8\xff" + bytes(range(255, -1, -1)) * 40
    canonical = canonical_request_json(with_image(picture), BASE)
    assert hashlib.sha256(picture).hexdigest() in canonical
    assert "base64," not in canonical and len(canonical) < 600
    assert request_key(with_image(picture), BASE) == request_key(with_image(bytes(picture)), BASE)
    assert request_key(with_image(picture), BASE) != request_key(with_image(other), BASE)


def _all_bytes(path: Path) -> bytes:
    return b"".join(p.read_bytes() for p in path.parent.glob(path.name + "*"))


def test_the_api_key_never_reaches_the_cache_file(tmp_path):
    path = tmp_path / "c.sqlite"
    with ScriptedChatServer() as srv:
        cache = ResponseCache(path)
        requests = [user_request(f"prompt {i}") for i in range(5)]
        run(_complete_all(srv.base_url, cache, requests))
        assert srv.requests[0].headers["authorization"].endswith(API_KEY)  # the key was really sent
        on_disk_open = _all_bytes(path)  # WAL content while still open
        cache.close()
    on_disk = on_disk_open + _all_bytes(path)
    assert b"Action: stop" in on_disk  # the responses are there (no options in these prompts)...
    assert API_KEY.encode() not in on_disk and b"Bearer" not in on_disk  # ...the key is not


def test_concurrent_tasks_share_one_cache(tmp_path):
    async def many(base_url, cache):
        async with fast_client(base_url, cache=cache) as client:
            requests = [user_request(f"prompt {i % 40}") for i in range(80)]
            return await asyncio.gather(*(client.complete(r) for r in requests))

    with ScriptedChatServer(latency_s=0.01) as srv, ResponseCache(tmp_path / "c.sqlite") as cache:
        run(many(srv.base_url, cache))
        first_pass = srv.request_count
        responses = run(many(srv.base_url, cache))
        assert srv.request_count == first_pass  # the second pass is all hits
        assert len(cache) == 40 and cache.integrity_ok()
    assert 40 <= first_pass <= 80  # duplicates in flight at once may both reach the server
    assert all(r.cache_hit for r in responses)


_WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from mapgpt_cli.llm.cache import ResponseCache
    path, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    cache = ResponseCache(path)
    # Start writing together with the other process, so the writes really interleave.
    Path(path + f".ready-{tag}").touch()
    deadline = time.monotonic() + 30
    while not Path(path + ".go").exists() and time.monotonic() < deadline:
        time.sleep(0.005)
    started = time.monotonic()
    for i in range(n):
        key = f"{tag}-{i:05d}"
        raw = {"choices": [{"message": {"role": "assistant", "content": "x" * 200 + key}}], "usage": {}}
        cache.put(key, model="m", base_url="http://127.0.0.1/v1", response_format_used="text",
                  request_json="{}", raw=raw)
        # read back someone's entry to interleave reads and writes
        assert cache.get(key) is not None
    cache.close()
    print(f"{started} {time.monotonic()}")
    """
)


def test_two_processes_write_concurrently_without_damage(tmp_path):
    path = tmp_path / "shared.sqlite"
    n = 1000
    writers = [
        subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(path), tag, str(n)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        for tag in ("a", "b")
    ]
    deadline = time.monotonic() + 30
    while not all(Path(f"{path}.ready-{t}").exists() for t in "ab") and time.monotonic() < deadline:
        time.sleep(0.005)
    Path(f"{path}.go").touch()
    spans = []
    for writer in writers:
        stdout, stderr = writer.communicate(timeout=60)
        assert writer.returncode == 0, stderr.decode()
        spans.append(tuple(float(x) for x in stdout.split()))
    (a_start, a_end), (b_start, b_end) = spans
    assert a_start < b_end and b_start < a_end  # the two writers overlapped in time
    with ResponseCache(path) as cache:
        assert cache.integrity_ok()
        assert len(cache) == 2 * n
        entry = cache.get("b-00299")
        assert entry is not None and entry.raw["choices"][0]["message"]["content"].endswith("b-00299")


def test_a_file_that_is_not_sqlite_is_a_data_error(tmp_path):
    path = tmp_path / "c.sqlite"
    path.write_bytes(b"this is not a database, just some text that is long enough" * 50)
    with pytest.raises(DataError, match="not a usable SQLite file"):
        ResponseCache(path)


def test_default_cache_path_is_per_user():
    path = default_cache_path()
    assert path.name == "responses.sqlite" and path.parent.name == "mapgpt"


def test_the_suite_never_touches_the_users_response_cache():
    # tests/conftest.py points the session at a cache folder of its own (see pytest_configure)
    assert default_cache_path().is_relative_to(os.environ["XDG_CACHE_HOME"])
    assert "mapgpt-tests-cache-" in os.environ["XDG_CACHE_HOME"]


def test_opening_without_create_needs_an_existing_file(tmp_path):
    with pytest.raises(DataError, match="no response cache at .*read-write"):
        ResponseCache(tmp_path / "missing.sqlite", create=False)
    assert not (tmp_path / "missing.sqlite").exists()
    ResponseCache(tmp_path / "made.sqlite").close()
    with ResponseCache(tmp_path / "made.sqlite", create=False) as cache:
        assert len(cache) == 0
