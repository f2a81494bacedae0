"""mapgpt against a real inference server: llama-cpp-python 0.3.38 serving Gemma 3 270M (GGUF Q4_K_M).

What a user meets on a first local run: the server refuses json_schema with a 500 (the client
steps down to json_object once), takes no images (it ignores image parts), and reports usage.
The base model's replies mostly do not parse; that ends in the paper's fallback, never in an
API error. Runs are module fixtures: each costs a few minutes of CPU.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.data import DEMO_DATA_DIR
from mapgpt_cli.data.captions import SceneCaption, read_captions, write_captions
from mapgpt_cli.llm.tokens import count_request_tokens
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.views.select import select_views

REPO = Path(__file__).resolve().parents[2]
DEMO_IMAGES = REPO / "examples" / "scripted-gpt" / "images"
MODEL = "openai:gemma3-270m"
# Demo episodes of at most four decisions, short replies: the whole module stays within minutes.
RUN_FLAGS = ("--split", "demo", "--max-steps", "4", "--max-tokens", "96", "--observations", "text")
# Two episodes in text mode; one in JSON mode, where llama.cpp's grammar-constrained sampling makes
# each reply cost about twice as much CPU and one episode already shows every JSON-mode behaviour.
EPISODES = {"text_run": 2, "json_run": 1}


def mapgpt(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "mapgpt_cli", *args]
    return subprocess.run(command, capture_output=True, text=True, env={**os.environ, **env}, timeout=1500)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("llama")


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return {"OPENAI_API_KEY": "", "OPENAI_BASE_URL": ""}


def _run(llama_url: str, work: Path, env: dict[str, str], out: str, *extra: str) -> dict[str, Any]:
    result = mapgpt(
        "run", *RUN_FLAGS, "--llm", MODEL, "--base-url", llama_url, "--cache-dir", str(work / "cache"),
        "--out", str(work / out), "--quiet", *extra,
        env=env,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads((work / out / "summary.json").read_text())
    return {"summary": summary["run"], "run": load_run(work / out), "stdout": result.stdout}


@pytest.fixture(scope="module")
def text_run(llama_url: str, work: Path, env: dict[str, str]) -> dict[str, Any]:
    return _run(llama_url, work, env, "text", "--output", "text", "--limit", str(EPISODES["text_run"]))


@pytest.fixture(scope="module")
def json_run(llama_url: str, work: Path, env: dict[str, str]) -> dict[str, Any]:
    return _run(llama_url, work, env, "json", "--output", "json", "--limit", str(EPISODES["json_run"]))


def _requests(run: dict[str, Any]) -> int:
    return sum(1 for line in run["run"].episodes for step in line["steps"] if step.get("raw_reply") is not None)


@pytest.mark.parametrize("mode", ["text_run", "json_run"])
def test_every_request_is_answered_and_counted(mode: str, request: pytest.FixtureRequest) -> None:
    run = request.getfixturevalue(mode)
    lines = run["run"].episodes
    assert len(lines) == EPISODES[mode]
    assert {line["status"] for line in lines} <= {"ok", "parse_fallback"}, [line["error"] for line in lines]
    summary = run["summary"]
    assert summary["api_errors"] == 0
    # Token counts are the server's own `usage`, step by step.
    steps = [step for line in lines for step in line["steps"] if step.get("raw_reply") is not None]
    assert steps and all(step["prompt_tokens"] and step["completion_tokens"] for step in steps)
    assert summary["prompt_tokens"] == sum(step["prompt_tokens"] for step in steps)
    assert summary["llm"]["http_calls"] == len(steps) + summary["llm"]["refused_requests"]


def test_text_mode_sends_no_response_format_and_nothing_is_refused(text_run: dict[str, Any]) -> None:
    assert text_run["summary"]["llm"]["refused_requests"] == 0
    assert "request" not in text_run["summary"]


def test_json_mode_costs_exactly_one_refused_json_schema_request(json_run: dict[str, Any]) -> None:
    summary = json_run["summary"]
    assert summary["llm"]["refused_requests"] == 1 and summary["llm"]["fallbacks_response_format"] == 1
    assert summary["request"]["adapted"] == ["response_format: json_schema -> json_object"]
    steps = [step for line in json_run["run"].episodes for step in line["steps"] if step.get("raw_reply")]
    # json_object is grammar-constrained by llama.cpp: every reply is a JSON object.
    assert all(step["raw_reply"].lstrip().startswith("{") for step in steps)


def test_read_only_replay_sends_nothing_and_repeats_the_run(
    json_run: dict[str, Any], llama_url: str, work: Path, env: dict[str, str]
) -> None:
    replay = _run(
        llama_url, work, env, "json-replay", "--output", "json", "--cache", "read-only",
        "--limit", str(EPISODES["json_run"]),
    )  # fmt: skip
    assert replay["summary"]["llm"]["http_calls"] == 0
    assert replay["summary"]["llm"]["cache_hits"] == _requests(json_run)
    trajectories = {line["instr_id"]: line["trajectory"] for line in json_run["run"].episodes}
    assert {line["instr_id"]: line["trajectory"] for line in replay["run"].episodes} == trajectories


def test_views_caption_on_a_text_only_server_neither_crashes_nor_stops(
    llama_url: str, work: Path, env: dict[str, str]
) -> None:
    out = work / "captions.json"
    # Two views are left for the server; the others are already captioned (a rerun asks only what is missing).
    keys = [
        (vp.scan, vp.viewpoint, ix)
        for vp in select_views(DEMO_DATA_DIR, ("demo_house",), "needed")
        for ix in vp.view_indices
    ]
    present = [k for k in keys if (DEMO_IMAGES / k[0] / k[1] / f"{k[2]}.jpg").is_file()][:2]
    assert len(present) == 2
    write_captions(out, {f"{s}_{v}_{i}": SceneCaption("a room", ()) for (s, v, i) in keys if (s, v, i) not in present})
    result = mapgpt(
        "views", "caption", "--split", "demo", "--images", str(DEMO_IMAGES), "--llm", MODEL, "--base-url", llama_url,
        "--max-tokens", "48", "--cache-dir", str(work / "cache"), "--out", str(out), "--quiet",
        env=env,
    )  # fmt: skip
    assert "Traceback" not in result.stderr
    captions = read_captions(out)
    asked = [f"{s}_{v}_{i}" for (s, v, i) in present]
    if result.returncode == 0:
        assert all(key in captions for key in asked)
    else:
        # A view whose reply cannot be read is named in one line; the others are kept.
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and any(key in lines[0] for key in asked), result.stderr
        assert len(captions) == len(keys) - len(present) + sum(key in captions for key in asked)


def _prompt_token_ratios(cache_file: Path, *, base_url: str) -> list[float]:
    """Per cached text answer of `base_url`: its reported prompt tokens over mapgpt's own count of the request."""
    with sqlite3.connect(cache_file) as db:
        rows = db.execute(
            "SELECT request_json, response_json FROM responses WHERE base_url = ?", (base_url.rstrip("/"),)
        ).fetchall()
    ratios = []
    for request_json, response_json in rows:
        messages = json.loads(request_json)["messages"]
        if any(isinstance(m["content"], list) for m in messages):
            continue  # a caption request's image: this server takes no images
        reported = json.loads(response_json)["usage"]["prompt_tokens"]
        ratios.append(reported / count_request_tokens(messages))
    return ratios


def test_the_server_reads_the_whole_prompt_system_message_included(
    text_run: dict[str, Any], llama_url: str, work: Path
) -> None:
    # The GGUF's own chat template keeps the system message: the server counts what mapgpt counts.
    ratios = _prompt_token_ratios(work / "cache" / "responses.sqlite", base_url=llama_url)
    assert len(ratios) >= _requests(text_run)
    assert all(0.85 <= r <= 1.15 for r in ratios), ratios


@pytest.fixture(scope="module")
def gemma_format_url(llama_python: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A second server, started with `--chat_format gemma`: a chat format that drops the system message."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = str(sock.getsockname()[1])
    env = {
        **os.environ,
        "PYTHON": llama_python,
        "MAPGPT_LLAMA_STATE": str(tmp_path_factory.mktemp("gemma-format")),
        "MAPGPT_LLAMA_CHAT_FORMAT": "gemma",
    }
    script = [str(REPO / "scripts" / "llama_server.sh")]
    started = subprocess.run([*script, "start", port], capture_output=True, text=True, env=env, timeout=600)
    assert started.returncode == 0, started.stderr
    try:
        yield started.stdout.strip()
    finally:
        subprocess.run([*script, "stop", port], env=env, timeout=60, check=False)


def test_a_chat_format_that_drops_the_system_message_stops_the_run_at_its_first_answer(
    gemma_format_url: str, work: Path, env: dict[str, str]
) -> None:
    result = mapgpt(
        "run", *RUN_FLAGS, "--llm", MODEL, "--base-url", gemma_format_url, "--cache", "off", "--limit", "1",
        "--out", str(work / "dropped"), "--quiet",
        env=env,
    )  # fmt: skip
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "dropped the system message" in lines[0], result.stderr
    assert "--system-message as-user" in lines[0]


def test_system_message_as_user_makes_that_server_read_the_whole_prompt(
    gemma_format_url: str, work: Path, env: dict[str, str]
) -> None:
    run = _run(
        gemma_format_url, work, env, "as-user", "--output", "text", "--limit", "1", "--max-steps", "2",
        "--system-message", "as-user",
    )  # fmt: skip
    assert {line["status"] for line in run["run"].episodes} <= {"ok", "parse_fallback"}
    ratios = _prompt_token_ratios(work / "cache" / "responses.sqlite", base_url=gemma_format_url)
    assert ratios and all(0.85 <= r <= 1.15 for r in ratios), ratios
