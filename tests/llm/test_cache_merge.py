"""Merging the response caches of sharded runs: every reply once, nothing overwritten, a merged cache replays."""

from __future__ import annotations

import sqlite3

import pytest

from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.llm import ChatRequest
from mapgpt_cli.llm.cache import ResponseCache, request_key
from mapgpt_cli.llm.cache_merge import merge_caches
from mapgpt_cli.testing import ScriptedChatServer
from tests.llm._support import fast_client, run
from tests.support.cli import run_mapgpt


def _request(text: str) -> ChatRequest:
    return ChatRequest(model="scripted-model", messages=({"role": "user", "content": text},))


async def _ask(base_url: str, cache: ResponseCache, texts: list[str]) -> None:
    async with fast_client(base_url, cache=cache, cache_mode="read-write") as client:
        for text in texts:
            await client.complete(_request(text))


def _record(tmp_path, name: str, base_url: str, texts: list[str]):
    path = tmp_path / name / "responses.sqlite"
    with ResponseCache(path) as cache:
        run(_ask(base_url, cache, texts))
    return path


def test_shard_caches_merge_into_one_that_replays_every_request_without_http(tmp_path):
    with ScriptedChatServer() as srv:
        a = _record(tmp_path, "a", srv.base_url, ["one", "two", "shared"])
        b = _record(tmp_path, "b", srv.base_url, ["three", "shared"])
        base_url = srv.base_url
    report = merge_caches([a.parent, b], tmp_path / "merged")  # a folder and a file both work
    assert (report.sources, report.rows_read, report.added, report.already_present) == (2, 5, 4, 1)
    assert report.conflicting == 0
    merged = ResponseCache(tmp_path / "merged" / "responses.sqlite", create=False)
    with merged:
        assert len(merged) == 4
        for text in ("one", "two", "three", "shared"):
            assert merged.get(request_key(_request(text), base_url)) is not None

    async def replay() -> int:
        async with fast_client(base_url, cache=merged2, cache_mode="read-only") as client:
            for text in ("one", "two", "three", "shared"):
                assert (await client.complete(_request(text))).cache_hit
            return client.stats.http_calls

    with ResponseCache(tmp_path / "merged" / "responses.sqlite", create=False) as merged2:
        assert run(replay()) == 0  # the server is gone: a single HTTP call would have failed


def test_merging_again_adds_nothing_and_a_different_reply_never_overwrites(tmp_path):
    with ScriptedChatServer() as srv:
        a = _record(tmp_path, "a", srv.base_url, ["one"])
        base_url = srv.base_url
    target = tmp_path / "t.sqlite"
    merge_caches([a], target)
    again = merge_caches([a], target)
    assert (again.added, again.already_present) == (0, 1)
    key = request_key(_request("one"), base_url)
    conn = sqlite3.connect(a)
    conn.execute("UPDATE responses SET response_json = ? WHERE key = ?", ('{"choices": []}', key))
    conn.commit()
    conn.close()
    before = sqlite3.connect(target).execute("SELECT response_json FROM responses").fetchall()
    report = merge_caches([a], target)
    assert report.conflicting == 1 and report.added == 0
    assert sqlite3.connect(target).execute("SELECT response_json FROM responses").fetchall() == before


def test_bad_sources_are_refused_before_the_destination_is_touched(tmp_path):
    target = tmp_path / "t.sqlite"
    with pytest.raises(DataError, match="no response cache at .*missing"):
        merge_caches([tmp_path / "missing"], target)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(DataError, match="junk.sqlite is not a mapgpt response cache"):
        merge_caches([junk], target)
    assert not target.exists()
    ResponseCache(target).close()
    with pytest.raises(ConfigError, match="both a source and the destination"):
        merge_caches([target], target)


def test_cli_merges_and_reports_in_one_line(tmp_path):
    with ScriptedChatServer() as srv:
        a = _record(tmp_path, "a", srv.base_url, ["one", "two"])
        b = _record(tmp_path, "b", srv.base_url, ["two"])
    out = run_mapgpt("cache", "merge", str(a), str(b), "--into", str(tmp_path / "m"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith("merged 3 replies from 2 caches into")
    assert "2 new, 1 already there" in out.stdout
    bad = run_mapgpt("cache", "merge", str(tmp_path / "nope"), "--into", str(tmp_path / "m"))
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1 and bad.stderr.startswith("error: no response cache")
