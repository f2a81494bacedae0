"""Issue 27's done-when: NavGPT on 30 val_unseen episodes against the loopback server, then score,
replay, report, and a sweep `--grid agent=mapgpt,navgpt` printing the paired comparison.

The captions file is made here (a scene and objects for every horizon view and a place caption
per viewpoint of the episodes' scans), so the run exercises the obs_summarizer step and
`--objects captions`; the loopback responder answers summaries too, walks three viewpoints and,
in one episode of three, names an unknown ID once (navgpt_responder.wants_invalid).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.agent.navgpt.template import load_template
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.testing import ScriptedChatServer
from mapgpt_cli.testing.navgpt_responder import INVALID_ID, is_summary_prompt
from tests.support.cli import clean_env, run_mapgpt

EPISODES = 30
ROOMS = ("hallway", "kitchen", "bedroom", "staircase", "lounge", "bathroom")


def _captions(data_dir: Path, path: Path) -> Path:
    scans = sorted({e.scan for e in load_episodes(data_dir, "r2r", "val_unseen")[:EPISODES]})
    captions: dict[str, Any] = {}
    for scan_id in scans:
        for i, vp in enumerate(load_scan(data_dir, scan_id).viewpoints):
            captions[f"{scan_id}_{vp}"] = {"scene": f"{ROOMS[i % 6]} near a door", "objects": []}
            for view in range(12, 24):
                room = ROOMS[(i + view) % 6]
                scene = f"a {room} with door {vp[:6]}-{view}"  # each view's own text: one summary prompt each
                captions[f"{scan_id}_{vp}_{view}"] = {"scene": scene, "objects": ["door", "lamp"]}
    path.write_text(json.dumps(captions), encoding="utf-8")
    return path


def _flags(captions: Path, base_url: str) -> list[str]:
    return [
        *("--split", "val_unseen", "--limit", str(EPISODES), "--observations", "text"),
        *("--captions", str(captions), "--objects", "captions", "--llm", "openai:scripted"),
        *("--base-url", base_url, "--cache", "off", "--quiet"),
    ]


@pytest.fixture(scope="module")
def navgpt_run(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = tmp_path_factory.mktemp("navgpt30")
    captions = _captions(data_dir, work / "captions.json")
    out = work / "run"
    env = clean_env(MAPGPT_DATA=str(data_dir))
    with ScriptedChatServer() as server:
        result = run_mapgpt("run", "--agent", "navgpt", *_flags(captions, server.base_url), "--out", out, env=env)
        bodies = [r.body for r in server.requests if r.body is not None]
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    return {"work": work, "captions": captions, "out": out, "env": env, "bodies": bodies, "lines": lines}


def test_every_episode_is_ok_and_every_request_is_navgpts(navgpt_run) -> None:
    lines, bodies = navgpt_run["lines"], navgpt_run["bodies"]
    assert len(lines) == EPISODES and {line["status"] for line in lines} == {"ok"}
    texts = [b["messages"][0]["content"] for b in bodies]
    assert all(len(b["messages"]) == 1 and b["messages"][0]["role"] == "user" for b in bodies)
    steps = [t for t in texts if not is_summary_prompt(t)]
    summaries = [t for t in texts if is_summary_prompt(t)]
    # NavGPT's structure: the ReAct format block, the instruction, the 8 directions of the observation.
    for text in steps:
        assert "Action Input:" in text and "Final Answer: Finished!" in text and "\nInstruction: " in text
        assert "Front Left, range (" in text and "Rear, range (" in text
    assert len(steps) == sum(1 for line in lines for s in line["steps"] if s["raw_reply"] is not None)
    # Summaries: each episode asks its own (a fork replays a step's logged calls), at most 8
    # directions and the place for every viewpoint it stood on (tests/agent/test_navgpt_summary.py
    # checks once each); with --cache off the server hears every episode's.
    walked = sum(len({vp for vp, _, _ in line["trajectory"]}) for line in lines)
    assert 0 < len(summaries) <= 9 * walked
    # The summaries reached the prompts in place of the captions.
    assert all("'This direction shows a " in text for text in steps)


def test_actions_are_parsed_and_unknown_ids_get_navgpts_message(navgpt_run) -> None:
    lines = navgpt_run["lines"]
    template = load_template(None)
    refused = template.messages["invalid_observation"].split("{choices}")[0].format(viewpoint=INVALID_ID)
    invalid = 0
    for line in lines:
        steps = line["steps"]
        assert steps[-1]["action"] == "stop"
        for number, step in enumerate(steps):
            assert step["parse_status"] in ("ok", "invalid_id"), step["parse_status"]
            assert step["action"] == "stop" or step["action"].startswith("action_maker ")
            if step["parse_status"] == "invalid_id":
                invalid += 1
                assert step["action"] == f"action_maker {INVALID_ID}" and step["moved_to"] == []
                # The next request carries NavGPT's answer to the unknown ID.
                assert refused in steps[number + 1]["prompt"]["prompt"]
            elif step["action"] != "stop":
                assert len(step["moved_to"]) == 1
    assert 0 < invalid < EPISODES


def test_score_replay_and_report_work_on_the_run(navgpt_run) -> None:
    out, env, work = navgpt_run["out"], navgpt_run["env"], navgpt_run["work"]
    score = run_mapgpt("score", out, "--format", "json", env=env)
    assert score.returncode == 0, score.stderr
    assert json.loads(score.stdout)["summary"]["episodes"] == EPISODES
    episode = next(
        line for line in navgpt_run["lines"] if any(s["parse_status"] == "invalid_id" for s in line["steps"])
    )
    replay = run_mapgpt("replay", episode["instr_id"], "--run", out, env=env)
    assert replay.returncode == 0, replay.stderr
    assert "invalid_id" in replay.stdout and INVALID_ID[:8] in replay.stdout
    page = work / "report.html"
    report = run_mapgpt("report", out, "--out", page, "--resamples", "200", env=env)
    assert report.returncode == 0, report.stderr
    assert episode["instr_id"] in page.read_text(encoding="utf-8")


def test_a_sweep_of_mapgpt_and_navgpt_prints_the_paired_comparison(navgpt_run) -> None:
    env, work, captions = navgpt_run["env"], navgpt_run["work"], navgpt_run["captions"]
    sweep = ["sweep", "--grid", "agent=mapgpt,navgpt", "--baseline", "agent=mapgpt", "--out", work / "sweep"]
    with ScriptedChatServer() as server:
        ran = run_mapgpt(*sweep, *_flags(captions, server.base_url), env=env)
    assert ran.returncode == 0, ran.stderr
    # The grid, baseline and fixed flags come back from the sweep's own record.
    table = run_mapgpt("sweep", "--out", work / "sweep", "--table", "--resamples", "200", env=env)
    assert table.returncode == 0, table.stderr
    rows = {line.split("│")[1].strip(): line for line in table.stdout.splitlines() if line.startswith("│")}
    assert set(rows) == {"mapgpt", "navgpt"} and "baseline" in rows["mapgpt"]
    assert "ΔSR" in table.stdout and "McNemar" in table.stdout and f"│       {EPISODES} │" in rows["navgpt"]
    as_json = run_mapgpt("sweep", "--out", work / "sweep", "--table", "--format", "json", "--resamples", "200", env=env)
    cells = {c["name"]: c for c in json.loads(as_json.stdout)["cells"]}
    assert cells["agent-navgpt"]["vs_baseline"]["episodes"] == EPISODES
