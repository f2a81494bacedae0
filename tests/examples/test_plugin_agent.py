"""examples/plugin-agent, installed with pip, gets the whole harness: listed, run, cached, resumed, estimated, swept, shown.

The package must be installed (`pip install ./examples/plugin-agent`, as .ci/run does); without
it these tests skip with one reason, unless MAPGPT_REQUIRE_PLUGIN=1 (CI), where they fail.
The model is a ScriptedChatServer on 127.0.0.1 whose replies pick an offered letter by the
prompt's hash, so episodes wander and stop at different steps, the same way every time.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.llm import message_text
from mapgpt_cli.plugins import agent_entries, forget_agents
from mapgpt_cli.testing import ScriptedChatServer

REPO = Path(__file__).resolve().parents[2]
REQUIRE_ENV = "MAPGPT_REQUIRE_PLUGIN"
DISTRIBUTION = "mapgpt-direction-agent"
EPISODES = 20
OPTION = re.compile(r"^([A-Z])\. (.*)$", re.MULTILINE)


def _installed() -> None:
    forget_agents()
    entry = agent_entries().get("direction")
    if entry is not None and entry.package == DISTRIBUTION:
        return
    reason = "the example plug-in is not installed: pip install ./examples/plugin-agent"
    if os.environ.get(REQUIRE_ENV, "") not in ("", "0"):
        pytest.fail(f"{reason} and {REQUIRE_ENV} is set")
    pytest.skip(reason)


def hashed_letter(request: dict[str, Any]) -> str:
    """A reply naming one offered letter, chosen by the prompt's hash; "stop" (A) is taken one time in four."""
    text = "\n".join(message_text(m.get("content")) for m in request["messages"])
    options = OPTION.findall(text)
    digest = int(hashlib.sha256(text.encode("utf-8")).hexdigest(), 16)
    stop = [label for label, what in options if what.startswith("stop")]
    moves = [label for label, what in options if not what.startswith("stop")]
    letter = stop[0] if stop and digest % 4 == 0 else moves[digest % len(moves)]
    return f"Thought: option {letter} fits the next part.\nAction: {letter}"


@pytest.fixture(scope="session")
def plugin() -> None:
    _installed()


@pytest.fixture(scope="module")
def server(plugin: None) -> Iterator[ScriptedChatServer]:
    with ScriptedChatServer(hashed_letter) as srv:
        yield srv


def _run_args(server: ScriptedChatServer, data_dir: Path, out: Path, *extra: str) -> list[str]:
    return [
        "run", "--agent", "direction", "--llm", "openai:scripted", "--base-url", server.base_url,
        "--data-dir", str(data_dir), "--split", "val_unseen", "--limit", str(EPISODES),
        "--out", str(out), "--quiet", *extra,
    ]  # fmt: skip


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.stdout


def _lines(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "episodes.jsonl").read_text(encoding="utf-8").splitlines() if line]


def _trajectories(run: Path) -> dict[str, list[str]]:
    return {line["instr_id"]: [entry[0] for entry in line["trajectory"]] for line in _lines(run)}


@pytest.fixture(scope="module")
def first_run(
    plugin: None, server: ScriptedChatServer, data_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    root = tmp_path_factory.mktemp("plugin")
    out = root / "first"
    _invoke(*_run_args(server, data_dir, out, "--cache-dir", str(root / "cache")))
    return out


def test_mapgpt_agents_lists_it_with_its_package_and_version(plugin: None) -> None:
    listed = _invoke("agents")
    row = next(line for line in listed.splitlines() if line.strip().startswith("direction "))
    assert DISTRIBUTION in row and metadata.version(DISTRIBUTION) in row
    shown = _invoke("agents", "show", "direction")
    assert all(name in shown for name in ("temperature", "show_distance", "max_steps"))


def test_a_run_on_the_loopback_server_finishes_every_episode(first_run: Path, server: ScriptedChatServer) -> None:
    lines = _lines(first_run)
    assert len(lines) == EPISODES and {line["status"] for line in lines} == {"ok"}
    steps = [step for line in lines for step in line["steps"]]
    asked = [step for step in steps if "offered" in step["extra"]]  # its own max_steps stop asks nothing
    assert len(server.requests) == len(asked) > EPISODES  # one request a step that asked (no other test ran yet)
    assert all(set(step["extra"]) == {"offered", "reason"} and step["extra"]["reason"] != "" for step in asked)
    last = [line["steps"][-1] for line in lines]
    assert {step["action"] for step in last} == {"stop"}
    said_stop = [step for step in last if step["action_label"] == "A"]  # the model chose "A. stop"
    capped = [step for step in last if step["extra"] == {"reason": "max_steps reached"}]
    assert said_stop and len(said_stop) + len(capped) == EPISODES and all(step["step"] == 10 for step in capped)
    manifest = json.loads((first_run / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["agent"]["package"] == DISTRIBUTION and manifest["agent"]["options"]["max_steps"] == 10


def test_the_cache_read_only_sends_nothing_and_walks_the_same(
    first_run: Path, server: ScriptedChatServer, data_dir: Path
) -> None:
    before = len(server.requests)
    again = first_run.parent / "cached"
    cache = ("--cache", "read-only", "--cache-dir", str(first_run.parent / "cache"))
    _invoke(*_run_args(server, data_dir, again, *cache))
    assert len(server.requests) == before
    assert _trajectories(again) == _trajectories(first_run)


def test_kill_9_mid_run_loses_nothing(first_run: Path, data_dir: Path) -> None:
    # A server of its own with a delay per answer, so the kill lands mid-run.
    with ScriptedChatServer(hashed_letter, latency_s=0.05) as slow:
        out = first_run.parent / "killed"
        args = [*_run_args(slow, data_dir, out, "--cache", "off", "--max-connections", "2")]
        proc = subprocess.Popen([sys.executable, "-m", "mapgpt_cli", *args], stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "episodes.jsonl").is_file() and len(_lines(out)) >= 3:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # Lines are whole or torn; the torn last one is dropped on resume, the whole ones kept.
        kept = [line for line in (out / "episodes.jsonl").read_text(encoding="utf-8").splitlines()[:-1] if line]
        assert 2 <= len(kept) < EPISODES
        asked = len(slow.requests)
        _invoke(*args)
        resumed = (out / "episodes.jsonl").read_text(encoding="utf-8").splitlines()
        assert resumed[: len(kept)] == kept  # the finished episodes, untouched
        lines = _lines(out)
        assert len(lines) == EPISODES and {line["status"] for line in lines} == {"ok"}
        total = sum(len(line["steps"]) for line in _lines(first_run))
        assert len(slow.requests) - asked < total  # the kept episodes were not asked again
    assert _trajectories(out) == _trajectories(first_run)


def test_dry_run_like_a_finished_run_estimates_it(first_run: Path, server: ScriptedChatServer, data_dir: Path) -> None:
    out = first_run.parent / "never"
    shown = _invoke(*_run_args(server, data_dir, out, "--dry-run", "--like", str(first_run)))
    assert f"dry run: {EPISODES} episodes on scripted" in shown and not out.exists()
    calls = next(line for line in shown.splitlines() if "calls" in line)
    asked = sum(1 for line in _lines(first_run) for step in line["steps"] if "offered" in step["extra"])
    low, expected, high = (int(n.replace(",", "")) for n in re.findall(r"\d[\d,]*", calls))
    assert 0 < low <= expected <= high and asked * 0.5 <= expected <= asked * 1.5


def test_a_sweep_runs_it_beside_mapgpt_and_prints_the_paired_table(
    first_run: Path, server: ScriptedChatServer, data_dir: Path
) -> None:
    out = first_run.parent / "sweep"
    sweep = [
        "sweep", "--out", str(out), "--grid", "agent=mapgpt,direction", "--baseline", "agent=mapgpt",
        "--llm", "openai:scripted", "--base-url", server.base_url, "--data-dir", str(data_dir),
        "--split", "val_unseen", "--limit", str(EPISODES), "--objects", "annotations",
        "--cache-dir", str(first_run.parent / "cache"), "--quiet",
    ]  # fmt: skip
    _invoke(*sweep)
    table = _invoke(*sweep, "--table", "--resamples", "200")
    rows = [line for line in table.splitlines() if " mapgpt " in line or " direction " in line]
    assert len(rows) == 2 and all(str(EPISODES) in row for row in rows)
    assert "Δ" in table or "delta" in table.lower()
    # The sweep's direction cell asked what the first run asked: the shared cache answered it.
    assert _trajectories(out / "agent-direction") == _trajectories(first_run)


def test_replay_and_report_show_its_own_step_fields(first_run: Path, data_dir: Path) -> None:
    episode = _lines(first_run)[0]
    shown = _invoke("replay", episode["instr_id"], "--run", str(first_run), "--data-dir", str(data_dir))
    assert "offered" in shown and episode["steps"][0]["extra"]["reason"] in shown
    page = first_run.parent / "report.html"
    _invoke("report", str(first_run), "--out", str(page), "--data-dir", str(data_dir), "--resamples", "200")
    html = page.read_text(encoding="utf-8")
    assert '"ex":{"offered"' in html.replace(" ", "") and episode["steps"][0]["extra"]["reason"] in html


def test_score_reads_its_run(first_run: Path, data_dir: Path) -> None:
    shown = _invoke("score", str(first_run), "--data-dir", str(data_dir))
    assert str(EPISODES) in shown and "SR" in shown


def test_the_policy_stops_on_its_own_max_steps_and_hides_distances_when_asked(plugin: None, data_dir: Path) -> None:
    from mapgpt_direction_agent.agent import DirectionOptions, DirectionPolicy

    from mapgpt_cli.agent.api import ChatRequest, ChatResponse, Model, Simulator
    from mapgpt_cli.data import load_episodes
    from mapgpt_cli.llm import resolve_model
    from mapgpt_cli.sim import load_scan

    sent: list[ChatRequest] = []

    class Always:
        async def complete(self, request: ChatRequest) -> ChatResponse:
            sent.append(request)
            return ChatResponse("Thought: onwards\nAction: B", 10, 2, False, 0.0, 0, "text", {})

    episode = load_episodes(data_dir, "r2r", "val_unseen")[0]
    scan = load_scan(data_dir, episode.scan)
    options = DirectionOptions(show_distance=False, max_steps=2, temperature=0.5)
    policy = DirectionPolicy(episode, Model(resolve_model("openai:scripted"), Always()), options)
    sim = Simulator(scan, episode.start_viewpoint, episode.start_heading_rad)
    decisions = []
    for step in range(3):
        decision = asyncio.run(policy.decide(sim, step))
        decisions.append(decision)
        for viewpoint in decision.path:
            sim.move_to(viewpoint)
    assert [d.stop for d in decisions] == [False, False, True] and len(sent) == 2
    assert decisions[2].record is not None and decisions[2].record.extra == {"reason": "max_steps reached"}
    assert sent[0].temperature == 0.5 and " m)" not in message_text(sent[0].messages[-1]["content"])
    assert decisions[1].record is not None and decisions[1].record.action_label == "B"  # A is stop from step 1


def test_nothing_in_mapgpt_cli_names_the_plugin() -> None:
    sources = (REPO / "mapgpt_cli").rglob("*.py")
    assert not [p for p in sources if "mapgpt_direction_agent" in p.read_text(encoding="utf-8")]


def test_it_grounds_on_reverie_through_the_spec_hook(plugin: None, data_dir: Path, tmp_path: Path) -> None:
    """--grounding with no code of mapgpt's for it: the plug-in's `ground` names a visible object by letter."""
    from mapgpt_cli.data.objects import visible_objects

    out = tmp_path / "grounding"
    with ScriptedChatServer(hashed_letter) as srv:
        _invoke(
            "run", "--agent", "direction", "--llm", "openai:scripted", "--base-url", srv.base_url,
            "--data-dir", str(data_dir), "--dataset", "reverie", "--split", "val_unseen", "--limit", "12",
            "--grounding", "--cache", "off", "--out", str(out), "--quiet",
        )  # fmt: skip
        texts = ["\n".join(message_text(m.get("content")) for m in r.body["messages"]) for r in srv.requests if r.body]
    lines = _lines(out)
    stopped = [line for line in lines if any(step["action"] == "stop" for step in line["steps"])]
    assert len(stopped) == len(lines) == 12 and all(line["status"] == "ok" for line in lines)
    asked = 0
    for line in stopped:
        ground = line["steps"][-1]
        assert ground["action"] == "ground"
        visible = {o.obj_id for o in visible_objects(data_dir, line["scan"], line["trajectory"][-1][0])}
        if visible:
            asked += 1
            assert str(line["pred_obj_id"]) in visible and ground["raw_reply"] and ground["extra"]["object"]
        else:
            assert line["pred_obj_id"] is None and ground["raw_reply"] is None
    assert asked > 0 and sum("Objects in view:" in text for text in texts) == asked
    assert '"rgs"' in _invoke("score", str(out), "--format", "json")
    submission = tmp_path / "submission.json"
    _invoke("export", str(out), "--out", str(submission), "--data-dir", str(data_dir))
    exported = {entry["instr_id"]: entry["predObjId"] for entry in json.loads(submission.read_text())}
    assert exported == {line["instr_id"]: line["pred_obj_id"] for line in lines}
