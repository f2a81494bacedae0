"""The scripted server speaks Chat Completions, records requests and injects each fault as told."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import httpx
import pytest

from mapgpt_cli.testing import (
    FAULT_KINDS,
    TRANSIENT_FAULTS,
    FaultPlan,
    ScriptedChatServer,
    estimate_usage,
    first_move_responder,
    parse_action_options,
)
from tests.llm._support import OPTIONS_PROMPT

CHAT = {"model": "m", "messages": [{"role": "user", "content": OPTIONS_PROMPT}]}


def _post(srv: ScriptedChatServer, body=CHAT, timeout_s: float = 5.0, **kwargs) -> httpx.Response:
    return httpx.post(f"{srv.base_url}/chat/completions", json=body, timeout=timeout_s, **kwargs)


def test_answers_a_chat_completion_with_usage_and_records_it():
    replies = []

    def responder(request):
        replies.append(request)
        return "Thought: fine.\nAction: C"

    with ScriptedChatServer(responder) as srv:
        assert srv.base_url.startswith("http://127.0.0.1:") and srv.base_url.endswith("/v1")
        response = _post(srv, headers={"Authorization": "Bearer sk-x"})
        (record,) = srv.requests
    body = response.json()
    assert response.status_code == 200 and body["object"] == "chat.completion" and body["model"] == "m"
    assert body["choices"][0]["message"] == {"role": "assistant", "content": "Thought: fine.\nAction: C"}
    usage = body["usage"]
    assert (usage["prompt_tokens"], usage["completion_tokens"]) == estimate_usage(CHAT, "Thought: fine.\nAction: C")
    assert usage["total_tokens"] == usage["prompt_tokens"] + usage["completion_tokens"]
    assert replies == [CHAT]
    assert record.body == CHAT and record.status == 200 and record.fault is None
    assert record.headers["authorization"] == "Bearer sk-x"
    assert record.finished_at >= record.received_at


def test_usage_estimate_follows_text_length_and_images():
    short = {"messages": [{"role": "user", "content": "a" * 40}]}
    long = {"messages": [{"role": "user", "content": "a" * 400}]}
    with_image = {
        "messages": [
            {
                "role": "user",
                "content": [
                    {"type": "text", "text": "a" * 40},
                    {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,AA=="}},
                ],
            }
        ]
    }
    assert estimate_usage(short, "b" * 8) == (4 + 10, 2)
    assert estimate_usage(long, "")[0] == 4 + 100
    assert estimate_usage(with_image, "x")[0] == 4 + 10 + 85


def test_parse_action_options():
    assert parse_action_options(OPTIONS_PROMPT) == [
        ("A", "stop"),
        ("B", "turn left to Place 1: a hallway with a rug"),
        ("C", "go forward to Place 2: a kitchen with a table"),
    ]
    assert parse_action_options("Action options:\n\n(A) stop\nB) go up to Place 4\nThought: x\nC. not one") == [
        ("A", "stop"),
        ("B", "go up to Place 4"),
    ]
    assert parse_action_options("A. stop\nB. go") == []  # no "Action options" line
    prose_first = "'Action options' are the moves you may take.\nRead them all.\n" + OPTIONS_PROMPT
    assert [label for label, _ in parse_action_options(prose_first)] == ["A", "B", "C"]


def test_first_move_responder_picks_the_first_non_stop_option():
    def request(*texts, response_format=None):
        body = {
            "messages": [{"role": "system", "content": "Action options:\nA. go nowhere"}]
            + [{"role": "user", "content": t} for t in texts]
        }
        if response_format:
            body["response_format"] = response_format
        return body

    assert first_move_responder(request(OPTIONS_PROMPT)).splitlines()[-1] == "Action: B"
    only_stop = "Action options:\nA. stop"
    assert first_move_responder(request(only_stop)).endswith("Action: A")
    later = "Action options:\nA. stop\nB. stop here\nC. turn around to Place 7: a bedroom"
    assert first_move_responder(request(OPTIONS_PROMPT, later)).endswith("Action: C")  # the last user message wins
    multimodal = [
        {"type": "text", "text": "Image 1:"},
        {"type": "image_url", "image_url": {"url": "data:,"}},
        {"type": "text", "text": OPTIONS_PROMPT},
    ]
    assert first_move_responder(request(multimodal)).endswith("Action: B")
    assert first_move_responder(request("no options at all")).endswith("Action: A")  # falls back to the system text
    assert (
        json.loads(first_move_responder(request(OPTIONS_PROMPT, response_format={"type": "json_object"})))["action"]
        == "B"
    )
    schema = {
        "type": "object",
        "properties": {"Thought": {"type": "string"}, "Action": {"type": "string"}, "distance": {"type": "number"}},
    }
    reply = json.loads(
        first_move_responder(
            request(
                OPTIONS_PROMPT,
                response_format={"type": "json_schema", "json_schema": {"name": "reply", "schema": schema}},
            )
        )
    )
    assert set(reply) == {"Thought", "Action", "distance"} and reply["Action"] == "B" and reply["distance"] == 0


def test_fault_plan_is_seeded_and_scripted():
    plan = FaultPlan(rate=0.3, seed=7, script=("html", None, "429"))
    draws = [plan.fault_for(i) for i in range(2000)]
    assert draws[:3] == ["html", None, "429"]
    assert draws == [FaultPlan(rate=0.3, seed=7, script=("html", None, "429")).fault_for(i) for i in range(2000)]
    assert draws != [FaultPlan(rate=0.3, seed=8).fault_for(i) for i in range(2000)]
    faulted = [d for d in draws[3:] if d is not None]
    assert 0.25 < len(faulted) / len(draws[3:]) < 0.35
    assert set(faulted) == set(TRANSIENT_FAULTS)
    assert all(FaultPlan().fault_for(i) is None for i in range(50))
    with pytest.raises(ValueError, match="unknown fault"):
        FaultPlan(script=("teapot",))
    with pytest.raises(ValueError, match="rate"):
        FaultPlan(rate=1.5)


def test_each_fault_kind_is_injected():
    plan = FaultPlan(script=FAULT_KINDS, retry_after_s=2.5, timeout_sleep_s=1.0)
    seen = {}
    with ScriptedChatServer(faults=plan) as srv:
        for kind in FAULT_KINDS:
            try:
                seen[kind] = _post(srv, timeout_s=0.3)
            except httpx.HTTPError as exc:
                seen[kind] = exc
    faults = [r.fault for r in sorted(srv.requests, key=lambda r: r.index)]  # after stop: all finished
    assert faults == list(FAULT_KINDS)
    assert seen["429"].status_code == 429 and seen["429"].headers["retry-after"] == "2.5"
    assert seen["429"].json()["error"]["code"] == "rate_limit_exceeded"
    for status in ("500", "502", "503"):
        assert seen[status].status_code == int(status) and "error" in seen[status].json()
    assert seen["503"].headers["retry-after"] == "2.5"
    assert isinstance(seen["drop"], httpx.RemoteProtocolError)
    assert isinstance(seen["timeout"], httpx.ReadTimeout)
    with pytest.raises(json.JSONDecodeError):
        json.loads(seen["truncated"].text)
    assert seen["truncated"].text.startswith('{"id": "chatcmpl-scripted')
    with pytest.raises(json.JSONDecodeError):
        seen["not_json"].json()
    assert "choices" not in seen["no_choices"].json()
    assert seen["empty_choices"].json()["choices"] == []
    assert seen["html"].headers["content-type"].startswith("text/html")


def test_retry_after_can_be_an_http_date():
    with ScriptedChatServer(faults=FaultPlan(script=("429",), retry_after_s=3, retry_after_as_date=True)) as srv:
        header = _post(srv).headers["retry-after"]
    assert header.endswith("GMT")


def test_response_formats_can_be_rejected():
    plan = FaultPlan(reject_json_schema=True)
    with ScriptedChatServer(faults=plan) as srv:
        schema_body = {**CHAT, "response_format": {"type": "json_schema", "json_schema": {"name": "r", "schema": {}}}}
        rejected = _post(srv, schema_body)
        accepted = _post(srv, {**CHAT, "response_format": {"type": "json_object"}})
        formats = [r.response_format for r in sorted(srv.requests, key=lambda r: r.index)]
    assert rejected.status_code == 400 and rejected.json()["error"]["param"] == "response_format"
    assert (
        accepted.status_code == 200 and json.loads(accepted.json()["choices"][0]["message"]["content"])["action"] == "B"
    )
    assert formats == ["json_schema", "json_object"]


def test_latency_and_in_flight_maximum():
    n, latency_s = 6, 0.4
    ready = threading.Barrier(n + 1)

    def post(base_url: str) -> None:
        with httpx.Client(timeout=5) as client:  # building a client is slow on a busy machine: do it first
            ready.wait()
            client.post(f"{base_url}/chat/completions", json=CHAT)

    with ScriptedChatServer(latency_s=latency_s) as srv:
        threads = [threading.Thread(target=post, args=(srv.base_url,)) for _ in range(n)]
        for thread in threads:
            thread.start()
        ready.wait()
        for thread in threads:
            thread.join()
        records = srv.requests
        assert srv.max_in_flight == n and srv.request_count == n
    assert all(r.finished_at - r.received_at >= latency_s for r in records)
    # All n were being answered at once: each arrived before any had finished.
    assert max(r.received_at for r in records) < min(r.finished_at for r in records)


def test_other_paths_are_not_chat_completions():
    with ScriptedChatServer() as srv:
        root = f"http://127.0.0.1:{srv.port}"
        missing = httpx.post(f"{root}/chat/completions", json=CHAT)
        models = httpx.get(f"{srv.base_url}/models")
        bad_json = httpx.post(
            f"{srv.base_url}/chat/completions", content=b"{not json", headers={"Content-Type": "application/json"}
        )
    assert missing.status_code == 404 and missing.headers["content-type"].startswith("text/html")
    assert models.json()["data"][0]["id"] == "scripted"
    assert bad_json.status_code == 400 and "parse" in bad_json.json()["error"]["message"]


def test_responder_errors_become_500s():
    def broken(_request):
        raise KeyError("messages")

    with ScriptedChatServer(broken, fail_on_responder_errors=False) as srv:
        response = _post(srv)
    assert response.status_code == 500 and "responder failed: KeyError" in response.json()["error"]["message"]
    assert srv.responder_errors == ["KeyError: 'messages'"]
    # By default the `with` block that ran the server fails, so a test cannot pass on retried-away 500s.
    with pytest.raises(AssertionError, match="responder raised 1 times"):
        with ScriptedChatServer(broken) as srv:
            _post(srv)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_runs_as_a_module_until_interrupted(signum):
    process = subprocess.Popen(
        [sys.executable, "-m", "mapgpt_cli.testing.scripted_server", "--port", "0", "--latency", "0.01"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()
        assert line.startswith("serving Chat Completions on http://127.0.0.1:"), line
        base_url = line.split(" on ")[1].split(" ")[0]
        reply = httpx.post(f"{base_url}/chat/completions", json=CHAT, timeout=5).json()
        assert reply["choices"][0]["message"]["content"].endswith("Action: B")
    finally:
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=10)
    assert process.returncode == 0 and "Traceback" not in stderr


def test_module_rejects_bad_flags():
    result = subprocess.run(
        [sys.executable, "-m", "mapgpt_cli.testing.scripted_server", "--latency", "-1"],
        capture_output=True,
        text=True,
        timeout=20,
        env={**os.environ},
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr and "--latency" in result.stderr
