"""The loopback Batch API server over plain HTTP: multipart uploads, validation, expiry, the standalone entry point."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import httpx

from mapgpt_cli.testing.batch_server import BatchAPIServer, LineFaultPlan


def _line(custom_id: str, **overrides: object) -> str:
    line = {
        "custom_id": custom_id,
        "method": "POST",
        "url": "/v1/chat/completions",
        "body": {"model": "m", "messages": [{"role": "user", "content": "Action options:\nA. stop\nB. go left"}]},
    }
    line.update(overrides)
    return json.dumps(line)


def _create(client: httpx.Client, content: str) -> dict:
    upload = client.post("/files", data={"purpose": "batch"}, files={"file": ("in.jsonl", content.encode())})
    assert upload.status_code == 200, upload.text
    assert upload.json()["bytes"] == len(content.encode())
    body = {"input_file_id": upload.json()["id"], "endpoint": "/v1/chat/completions", "completion_window": "24h"}
    created = client.post("/batches", json=body)
    assert created.status_code == 200, created.text
    return created.json()


def test_lines_are_checked_and_bad_ones_fail_the_batch():
    with BatchAPIServer() as server, httpx.Client(base_url=server.base_url) as client:
        bad = _create(client, "\n".join([_line("a"), "not json", _line("b", url="/v1/embeddings")]))
        assert bad["status"] == "failed"
        assert [(e["code"], e["line"]) for e in bad["errors"]["data"]] == [
            ("invalid_json_line", 2),
            ("invalid_request", 3),
        ]
        assert (
            client.post("/batches", json={"input_file_id": "file-x", "endpoint": "/v1/chat/completions"}).status_code
            == 400
        )
        assert client.get("/files/file-nope/content").status_code == 404
        assert client.get("/batches/batch-nope").json()["error"]["message"] == "No such Batch object: batch-nope"


def test_an_expiring_batch_answers_half_and_a_line_fault_repeats_only_for_its_attempts():
    plan = LineFaultPlan(rate=1.0, fail_attempts=1, status=502)
    assert plan.fails("x", 0) and not plan.fails("x", 1)
    with BatchAPIServer(expire_batches=(0,)) as server, httpx.Client(base_url=server.base_url) as client:
        batch = _create(client, "\n".join(_line(f"id-{n}") for n in range(4)))
        expired = client.get(f"/batches/{batch['id']}").json()
        assert expired["status"] == "expired" and expired["expired_at"]
        assert expired["request_counts"] == {"total": 4, "completed": 2, "failed": 2}
        errors = client.get(f"/files/{expired['error_file_id']}/content").text.splitlines()
        assert [json.loads(e)["error"]["code"] for e in errors] == ["batch_expired", "batch_expired"]
        assert server.line_attempts == {"id-0": 1, "id-1": 1}


def test_the_standalone_server_serves_until_interrupted():
    proc = subprocess.Popen(
        [sys.executable, "-m", "mapgpt_cli.testing.batch_server", "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline() if proc.stdout else ""
        assert first.startswith("serving the Batch API on http://127.0.0.1:")
        base_url = first.split(" on ", 1)[1].split(" ", 1)[0]
        assert httpx.get(f"{base_url}/batches").json()["data"] == []
    finally:
        proc.terminate()
        deadline = time.monotonic() + 10
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    assert proc.returncode == 0
