"""`mapgpt views caption` end to end: real HTTP to a scripted captioner on 127.0.0.1, the demo house's views.

The view images are small JPEGs made here, one per view an agent is shown (different pixels, so
different bytes and captions); the scripted captioner answers from the sha256 of the image it
receives and records every request.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from PIL import Image
from typer.testing import CliRunner

from mapgpt_cli.agent.observations import ObservationSource
from mapgpt_cli.cli.app import app
from mapgpt_cli.data.captions import read_captions
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.llm.cache import ResponseCache
from mapgpt_cli.llm.messages import message_text
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import panorama_candidates
from mapgpt_cli.testing import FaultPlan, RecordedRequest, ScriptedChatServer, ScriptedHTTPError
from mapgpt_cli.testing.scripted_captions import caption_for_digest, caption_responder, image_digest
from mapgpt_cli.views.select import needed_views
from tests.reliability._support import MAPGPT, cli_env, default_sigint, stderr_lines
from tests.support.cli import run_mapgpt

SCAN = "demo_house"
MODEL = "openai:scripted-vision"
runner = CliRunner()


@pytest.fixture(scope="module")
def images(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """JPEGs for every needed view of the demo house: {"dir": Path, "digests": {key: sha256 of the file}}."""
    root = tmp_path_factory.mktemp("views")
    digests = {}
    for n, (vp, indices) in enumerate(needed_views(DEMO_DATA_DIR, SCAN).items()):
        for ix in indices:
            path = root / SCAN / vp / f"{ix}.jpg"
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.new("RGB", (16, 12), ((n * 53) % 256, (ix * 7) % 256, (n * 11 + ix) % 256)).save(path, "JPEG")
            digests[f"{SCAN}_{vp}_{ix}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    assert len(set(digests.values())) == len(digests)  # every view's bytes differ
    return {"dir": root, "digests": digests}


@pytest.fixture
def server() -> Iterator[ScriptedChatServer]:
    with ScriptedChatServer(caption_responder) as srv:
        yield srv


def caption(images: dict[str, Any], srv: ScriptedChatServer, out: Path, *extra: str) -> Any:
    args = ["views", "caption", "--images", str(images["dir"]), "--llm", MODEL, "--base-url", srv.base_url]
    args += ["--split", "demo", "--out", str(out), *extra]
    result = runner.invoke(app, args, env={"OPENAI_API_KEY": "", "OPENAI_BASE_URL": ""}, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def expected_caption(digest: str) -> dict[str, Any]:
    return caption_for_digest(digest)


def image_parts(request: RecordedRequest) -> list[dict[str, Any]]:
    body = request.body or {}
    return [
        part
        for message in body.get("messages", [])
        if isinstance(message.get("content"), list)
        for part in message["content"]
        if part.get("type") == "image_url"
    ]


def test_one_request_per_view_and_every_needed_key_written(images, tmp_path):
    out = tmp_path / "captions.json"
    with ScriptedChatServer(caption_responder, latency_s=0.02) as srv:
        result = caption(images, srv, out, "--cache", "off", "--max-connections", "4")
        requests = srv.requests
        max_in_flight = srv.max_in_flight
    digests = images["digests"]
    assert len(requests) == len(digests) == 114
    sent = []
    for request in requests:
        (part,) = image_parts(request)  # one image per request
        assert part["image_url"]["detail"] == "low"
        sent.append(image_digest(part["image_url"]["url"]))
        assert request.response_format == "json_schema"
    assert sorted(sent) == sorted(digests.values())  # every view asked once
    assert 1 < max_in_flight <= 4
    written = json.loads(out.read_text())
    assert list(written) == sorted(digests)
    assert all(written[key] == expected_caption(digest) for key, digest in digests.items())
    tokens = sum(r.prompt_tokens + r.completion_tokens for r in requests)
    assert f"captioned 114 views (0 from the cache), 0 failed; {tokens:,} tokens, $0.0000; {out}" in result.output


def test_a_rerun_asks_only_for_the_missing_keys(images, server, tmp_path):
    out = tmp_path / "captions.json"
    digests = images["digests"]
    kept = sorted(digests)[::3]
    partial = {key: {"scene": "kept from before", "objects": ["x"]} for key in kept}
    partial["otherScan_0123abcd_5"] = "a view of another scan, kept as it is"
    out.write_text(json.dumps(partial))
    result = caption(images, server, out, "--cache", "off")
    asked = {image_digest(image_parts(r)[0]["image_url"]["url"]) for r in server.requests}
    assert len(server.requests) == len(digests) - len(kept)
    assert asked == {digests[k] for k in digests if k not in kept}
    written = read_captions(out)
    assert all(written[k].scene == "kept from before" for k in kept)
    assert written["otherScan_0123abcd_5"].scene == "a view of another scan, kept as it is"
    assert len(written) == len(digests) + 1
    assert f"{len(kept)} already in the file" in result.output
    # Everything there: nothing is asked.
    again = caption(images, server, out, "--cache", "off")
    assert len(server.requests) == len(digests) - len(kept)
    assert "captioned 0 views (0 from the cache), 114 already in the file, 0 failed; 0 tokens" in again.output


def test_a_second_run_from_the_cache_sends_nothing(images, server, tmp_path):
    first, second = tmp_path / "first.json", tmp_path / "second.json"
    caption(images, server, first, "--cache-dir", str(tmp_path / "cache"))
    recorded = len(server.requests)
    assert recorded == 114
    result = caption(images, server, second, "--cache", "read-only", "--cache-dir", str(tmp_path / "cache"))
    assert len(server.requests) == recorded  # zero requests
    assert first.read_text() == second.read_text()
    assert "captioned 114 views (114 from the cache), 0 failed; 0 tokens, $0.0000" in result.output


def test_the_cost_limit_stops_new_requests_and_a_higher_one_continues(images, server, tmp_path):
    prices = tmp_path / "prices.json"
    prices.write_text(json.dumps({"scripted-vision": {"input_per_1m": 1000, "output_per_1m": 2000}}))
    out = tmp_path / "captions.json"
    limit = 1.0
    common = ("--cache", "off", "--prices", str(prices), "--max-connections", "1")
    result = caption(images, server, out, *common, "--cost-limit", str(limit))
    costs = [(r.prompt_tokens * 1000 + r.completion_tokens * 2000) / 1e6 for r in server.requests]
    n = len(costs)
    # One request at a time: requests went out while the spend was under the limit, then none.
    assert 1 < n < 114 and sum(costs[:-1]) < limit <= sum(costs)
    assert len(read_captions(out)) == n
    assert f"${sum(costs):.4f}" in result.output and f"{114 - n} views left" in result.output
    assert "stopped sending requests at the cost limit" in result.output
    caption(images, server, out, *common, "--cost-limit", "1000")
    assert len(server.requests) == 114 and len(read_captions(out)) == 114


def test_a_server_that_refuses_json_formats_gets_text_replies_read_as_captions(images, tmp_path):
    out = tmp_path / "captions.json"
    plan = FaultPlan(reject_json_schema=True, reject_json_object=True)
    with ScriptedChatServer(caption_responder, faults=plan) as srv:
        caption(images, srv, out, "--cache", "off", "--max-connections", "1")
        formats = [r.response_format for r in srv.requests]
    assert formats[:3] == ["json_schema", "json_object", "text"] and set(formats[3:]) == {"text"}
    written = json.loads(out.read_text())
    assert all(written[key] == expected_caption(d) for key, d in images["digests"].items())


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_an_interrupted_run_keeps_what_it_received_and_the_rerun_asks_for_the_rest(images, tmp_path, how):
    out, cache_dir = tmp_path / "captions.json", tmp_path / "cache"
    args = ["views", "caption", "--images", str(images["dir"]), "--llm", MODEL, "--split", "demo"]
    args += ["--out", str(out), "--max-connections", "2", "--cache-dir", str(cache_dir)]
    with ScriptedChatServer(caption_responder, latency_s=0.05) as srv:
        args += ["--base-url", srv.base_url]
        command = [*MAPGPT, *args]  # a real process: the signal is what this test sends
        proc = subprocess.Popen(
            command, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
        )
        deadline = time.monotonic() + 60
        while srv.request_count < 40 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        os.kill(proc.pid, getattr(signal, how))
        _, stderr = proc.communicate(timeout=30)
        assert srv.wait_idle(30)  # requests still in the server's hands finish (into a closed connection)
        answered = len(srv.requests)
        assert answered == srv.request_count
        if how == "SIGINT":
            assert proc.returncode == 130 and "Traceback" not in stderr
            assert stderr_lines(subprocess.CompletedProcess(command, 130, "", stderr)) == [
                f"interrupted: the captions received so far are saved in {out}; run the same command to resume"
            ]
        else:
            assert proc.returncode == -signal.SIGKILL
        saved = read_captions(out) if out.exists() else {}  # an atomic file: whole or absent, never torn
        assert 38 <= answered < 114
        if how == "SIGINT":
            # Only the requests in flight when Ctrl-C came are lost.
            assert answered - 2 <= len(saved) <= answered
        with ResponseCache(cache_dir / "responses.sqlite") as cache:
            cached = len(cache)
        assert set(saved) <= set(images["digests"]) and len(saved) <= cached
        rerun = run_mapgpt(*args, env=cli_env())  # the rerun needs no process of its own
        assert rerun.returncode == 0, rerun.stderr
        # The rerun sends a request only for a view neither in the file nor in the cache.
        assert len(srv.requests) - answered == 114 - cached
    assert json.loads(out.read_text()) == {k: expected_caption(d) for k, d in images["digests"].items()}


def test_mapgpt_run_with_the_captions_shows_scene_and_objects(images, server, tmp_path):
    captions_file = tmp_path / "captions.json"
    caption(images, server, captions_file, "--cache", "off")
    captions = read_captions(captions_file)
    episodes = load_episodes(DEMO_DATA_DIR, "r2r", "demo")[:3]
    with ScriptedChatServer() as nav:  # the first-move responder
        args = ["run", "--split", "demo", "--llm", "openai:scripted-gpt", "--base-url", nav.base_url, "--quiet"]
        args += ["--observations", "text", "--captions", str(captions_file), "--objects", "captions", "--cache", "off"]
        args += ["--episodes", ",".join(e.instr_id for e in episodes), "--out", str(tmp_path / "run")]
        result = runner.invoke(app, args, env={"OPENAI_API_KEY": ""}, catch_exceptions=False)
        assert result.exit_code == 0, result.output
        prompts = [message_text(m.get("content")) for r in nav.requests for m in (r.body or {})["messages"]]
    source = ObservationSource(DEMO_DATA_DIR, SCAN, captions=captions, objects="captions")
    scan = load_scan(DEMO_DATA_DIR, SCAN)
    for episode in episodes:
        start = episode.start_viewpoint
        for cand in panorama_candidates(scan, start):
            seen = captions[f"{SCAN}_{start}_{cand.view_index}"]
            text = source.observe(start, cand.view_index, cand.viewpoint).text
            assert text == f"{seen.scene}, which also includes {', '.join(seen.objects)}"
            assert any(text in prompt for prompt in prompts), text
    steps = [step for line in load_run(tmp_path / "run").episodes for step in line["steps"]]
    assert steps and all("which also includes" in json.dumps(step["prompt"]) for step in steps)


def test_failed_views_are_counted_left_out_and_asked_again_by_the_rerun(images, tmp_path):
    out = tmp_path / "captions.json"
    broken = {"on": True}

    def flaky(request: dict[str, Any]) -> str:
        digest = image_digest(
            image_parts(RecordedRequest(0, "POST", "", {}, request, 0, 0, 200, None))[0]["image_url"]["url"]
        )
        if broken["on"] and digest[-1] in "01":
            return "I cannot help with that." if digest[-1] == "0" else ""
        if broken["on"] and digest[-1] == "2":
            raise ScriptedHTTPError(400, "This image was rejected by the scripted moderation filter.")
        return caption_responder(request)

    bad = {k for k, d in images["digests"].items() if d[-1] in "012"}
    assert {d[-1] for k, d in images["digests"].items() if k in bad} == set("012")
    with ScriptedChatServer(flaky) as srv:
        result = caption(images, srv, out, "--cache", "off")
        failed = len(bad)
        assert f"{failed} failed" in result.output and "first failure: demo_house_" in result.output
        written = read_captions(out)
        assert not set(written) & bad and len(written) == 114 - failed
        broken["on"] = False
        asked = len(srv.requests)
        caption(images, srv, out, "--cache", "off")
        assert len(srv.requests) - asked == failed
    assert len(read_captions(out)) == 114
