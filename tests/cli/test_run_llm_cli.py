"""`mapgpt run --llm ...` end to end against a loopback Chat Completions server on the real data.

One scripted server (in a thread) answers like a GPT model: "Thought / New Planning / Action"
text, or a JSON object when the request asks for one, choosing an option by hashing the prompt
(so episodes wander and stop at different steps, and the same prompt always gets the same
answer). The runs are module fixtures shared by the tests below.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.llm import message_text
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.testing import ScriptedChatServer, parse_action_options

MAPGPT = str(Path(sys.executable).parent / "mapgpt")
K = 8
R2R_LIMIT = 50
REVERIE_LIMIT = 10
JSON_LIMIT = 6
# Fields that measure one execution rather than what the agent did.
STEP_TIMING_FIELDS = ("latency_s", "cache_hit")
EPISODE_TIMING_FIELDS = ("duration_s",)

runner = CliRunner()


def hashed_choice_responder(request: dict[str, Any]) -> str:
    """Pick an action option by the sha256 of the prompt; reply in the requested format."""
    messages = [m for m in request.get("messages", []) if isinstance(m, dict)]
    prompt = "\n".join(message_text(m.get("content")) for m in messages)
    user = "\n".join(message_text(m.get("content")) for m in messages if m.get("role") == "user")
    options = parse_action_options(user)
    assert options, "the prompt carries no action options"
    index = int(hashlib.sha256(prompt.encode("utf-8")).hexdigest(), 16) % len(options)
    label, text = options[index]
    thought = f"Option {label} ({text[:60]}) fits the instruction best."
    plan = f"Take option {label}, then look for the next landmark of the instruction."
    fmt = request.get("response_format")
    if isinstance(fmt, dict) and fmt.get("type") in ("json_schema", "json_object"):
        return json.dumps({"thought": thought, "distance": "unknown", "new_planning": plan, "action": label})
    return f"Thought: {thought}\nNew Planning: {plan}\nAction: {label}"


def invoke(*args: str, env: dict[str, str]) -> Any:
    result = runner.invoke(app, list(args), env=env, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def episode_lines(run_dir: Path) -> dict[str, dict[str, Any]]:
    return {line["instr_id"]: line for line in load_run(run_dir).episodes}


def without_timing(line: dict[str, Any]) -> dict[str, Any]:
    kept = {k: v for k, v in line.items() if k not in EPISODE_TIMING_FIELDS}
    kept["steps"] = [{k: v for k, v in step.items() if k not in STEP_TIMING_FIELDS} for step in line["steps"]]
    return kept


@pytest.fixture(scope="module")
def server() -> Iterator[ScriptedChatServer]:
    # Long enough that the K episodes started together are all waiting on the server at once, even
    # when a loaded machine takes tens of milliseconds to build each prompt.
    with ScriptedChatServer(hashed_choice_responder, latency_s=0.15) as srv:
        yield srv


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("llm_cli")


@pytest.fixture(scope="module")
def env(data_dir: Path) -> dict[str, str]:
    return {"MAPGPT_DATA": str(data_dir), "OPENAI_BASE_URL": "", "OPENAI_API_KEY": ""}


def _r2r_args(server: ScriptedChatServer, work: Path, out: str, *extra: str, limit: int = R2R_LIMIT) -> list[str]:
    """The R2R run of these tests: the first `limit` val_unseen episodes, K in flight, one shared cache."""
    return [
        "run",
        "--split",
        "val_unseen",
        "--objects",
        "annotations",  # these tests are about the LLM path, not captions
        "--llm",
        "openai:any",
        "--base-url",
        server.base_url,
        "--limit",
        str(limit),
        "--max-connections",
        str(K),
        "--cache-dir",
        str(work / "cache"),
        *extra,
        "--out",
        str(work / out),
        "--quiet",
    ]


@pytest.fixture(scope="module")
def r2r_run(server: ScriptedChatServer, work: Path, env: dict[str, str]) -> dict[str, Any]:
    """The first R2R run: every call reaches the server and fills the cache."""
    before = server.request_count
    result = invoke(*_r2r_args(server, work, "r2r"), env=env)
    return {
        "dir": work / "r2r",
        "output": result.output,
        "calls": server.request_count - before,
        "max_in_flight": server.max_in_flight,
    }


@pytest.fixture(scope="module")
def r2r_replayed(
    r2r_run: dict[str, Any], server: ScriptedChatServer, work: Path, env: dict[str, str]
) -> dict[str, Any]:
    """The same run again into a new directory, from the cache alone."""
    before = server.request_count
    invoke(
        *_r2r_args(server, work, "r2r_cached", "--cache", "read-only"),
        env=env,
    )
    return {"dir": work / "r2r_cached", "calls": server.request_count - before}


def test_llm_run_completes_with_one_call_per_step(r2r_run: dict[str, Any]) -> None:
    lines = episode_lines(r2r_run["dir"])
    assert len(lines) == R2R_LIMIT
    assert all(line["status"] == "ok" and line["agent"] == "mapgpt" for line in lines.values())
    steps = [step for line in lines.values() for step in line["steps"]]
    assert r2r_run["calls"] == len(steps)
    assert all(step["parse_status"] == "ok" and not step["cache_hit"] for step in steps)
    # The hashed replies make episodes end at different steps, some by choosing stop.
    lengths = {len(line["steps"]) for line in lines.values()}
    assert len(lengths) > 3
    assert any(step["action"] == "stop" for step in steps)
    summary = json.loads((r2r_run["dir"] / "summary.json").read_text())
    assert summary["episodes"] == R2R_LIMIT
    assert summary["run"]["llm"]["http_calls"] == len(steps)
    assert summary["run"]["prompt_tokens"] > 0
    assert "val_unseen" in r2r_run["output"] and "run directory:" in r2r_run["output"]


def test_episodes_in_flight_reach_max_connections(r2r_run: dict[str, Any]) -> None:
    assert r2r_run["max_in_flight"] == K


def test_score_reads_the_run(r2r_run: dict[str, Any], env: dict[str, str]) -> None:
    # A --limit run holds part of the split, so scoring it needs --allow-partial (see the report).
    result = invoke("score", str(r2r_run["dir"]), "--format", "json", "--allow-partial", env=env)
    report = json.loads(result.stdout)
    summary = json.loads((r2r_run["dir"] / "summary.json").read_text())
    assert (report["dataset"], report["split"]) == ("r2r", "val_unseen")
    assert report["summary"]["episodes"] == R2R_LIMIT
    for key in ("sr", "osr", "ne", "spl", "ndtw"):
        assert report["summary"][key] == pytest.approx(summary[key]), key


def test_read_only_rerun_makes_no_calls_and_reproduces_the_run(
    r2r_run: dict[str, Any], r2r_replayed: dict[str, Any]
) -> None:
    assert r2r_replayed["calls"] == 0
    first, second = episode_lines(r2r_run["dir"]), episode_lines(r2r_replayed["dir"])
    assert set(first) == set(second)
    for instr_id, line in first.items():
        assert without_timing(second[instr_id]) == without_timing(line), instr_id
    assert all(step["cache_hit"] for line in second.values() for step in line["steps"])
    summary = json.loads((r2r_replayed["dir"] / "summary.json").read_text())
    assert summary["run"]["llm"]["http_calls"] == 0
    assert summary["run"]["llm"]["cache_hits"] == sum(len(line["steps"]) for line in second.values())


def test_read_only_miss_stops_the_run_without_calling_the_server(
    r2r_run: dict[str, Any], server: ScriptedChatServer, work: Path, env: dict[str, str]
) -> None:
    """--stop-after 0 changes every prompt, so nothing is in the cache."""
    before = server.request_count
    result = subprocess.run(
        [MAPGPT, *_r2r_args(server, work, "miss", "--stop-after", "0", "--cache", "read-only", limit=2)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    assert server.request_count == before
    assert result.returncode == 1 and "Traceback" not in result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: cache miss in read-only mode"), result.stderr


def test_replay_shows_an_episode_and_draws_a_png(r2r_run: dict[str, Any], work: Path, env: dict[str, str]) -> None:
    instr_id = next(iter(episode_lines(r2r_run["dir"])))
    result = invoke("replay", instr_id, "--run", str(r2r_run["dir"]), env=env)
    assert instr_id in result.output
    png = work / "replay.png"
    invoke("replay", instr_id, "--run", str(r2r_run["dir"]), "--png", str(png), env=env)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reverie_success_is_object_visibility(
    server: ScriptedChatServer, work: Path, env: dict[str, str], data_dir: Path
) -> None:
    out = work / "reverie"
    invoke(
        "run",
        "--dataset",
        "reverie",
        "--split",
        "val_unseen",
        "--llm",
        "openai:any",
        "--base-url",
        server.base_url,
        "--limit",
        str(REVERIE_LIMIT),
        "--cache-dir",
        str(work / "cache"),
        "--out",
        str(out),
        "--quiet",
        env=env,
    )
    lines = episode_lines(out)
    assert len(lines) == REVERIE_LIMIT
    episodes = {ep.instr_id: ep for ep in load_episodes(data_dir, "reverie", "val_unseen")}
    oracle_hits = 0
    for instr_id, line in lines.items():
        goals = set(episodes[instr_id].goal_viewpoints)
        walked = [vp for vp, _, _ in line["trajectory"]]
        metrics = line["metrics"]
        assert metrics["final_viewpoint"] == walked[-1]
        assert metrics["success"] == int(walked[-1] in goals), instr_id
        assert metrics["oracle_success"] == int(any(vp in goals for vp in walked)), instr_id
        oracle_hits += metrics["oracle_success"]
        # The REVERIE prompt lists the objects around the agent.
        assert "surroundings" in line["steps"][0]["prompt"]
    assert oracle_hits > 0  # otherwise the check above would only ever compare zeros


def test_json_output_mode_parses(server: ScriptedChatServer, work: Path, env: dict[str, str]) -> None:
    first = len(server.requests)
    out = work / "json"
    invoke(
        "run",
        "--split",
        "val_unseen",
        "--objects",
        "annotations",  # these tests are about the LLM path, not captions
        "--llm",
        "gpt-4o",
        "--observations",
        "text",
        "--base-url",
        server.base_url,
        "--limit",
        str(JSON_LIMIT),
        "--cache",
        "off",
        "--out",
        str(out),
        "--quiet",
        env=env,
    )
    requests = server.requests[first:]
    assert requests and all(r.response_format == "json_schema" for r in requests)
    assert all(r.body["model"] == "gpt-4o-2024-08-06" for r in requests)  # the pinned snapshot
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["model"] == "gpt-4o-2024-08-06" and manifest["config"]["llm"] == "gpt-4o"
    lines = episode_lines(out)
    assert len(lines) == JSON_LIMIT
    steps = [step for line in lines.values() for step in line["steps"]]
    assert len(steps) == len(requests)
    for step in steps:
        assert step["parse_status"] == "ok"
        assert step["raw_reply"].startswith("{")
        assert step["thought"].startswith(f"Option {step['action_label']} ")
        assert step["plan"].startswith(f"Take option {step['action_label']},")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["run"]["cost_usd"] > 0  # gpt-4o has a list price; the server reports usage
