"""This round's agent paths against the real llama-cpp-python server: NavGPT's ReAct loop and REVERIE grounding.

The loopback servers prove the requests are what we meant; this proves a real server takes them
(one user message of NavGPT's whole prompt; MapGPT's grounding question after a stop) and that a
small base model's replies, which mostly do not parse, end in the agents' own fallbacks, never in
an API error. Each run is a handful of requests on the CPU: a minute at most.
"""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.objects import visible_objects
from mapgpt_cli.runs.store import load_run
from tests.support.cli import clean_env, run_mapgpt

REPO = Path(__file__).resolve().parents[2]
NAVGPT_CAPTIONS = REPO / "examples" / "navgpt-scripted" / "captions.json"
MODEL = "openai:gemma3-270m"
SHORT = ("--max-tokens", "96", "--observations", "text", "--quiet")


def test_navgpt_runs_on_the_real_server_and_every_step_is_read(llama_url: str, tmp_path: Path) -> None:
    out = tmp_path / "navgpt"
    result = run_mapgpt(
        "run", "--agent", "navgpt", "--split", "demo", "--episodes", "9001_0", "--llm", MODEL,
        "--base-url", llama_url, "--captions", NAVGPT_CAPTIONS, "--agent-option", "summarize=false",
        "--max-steps", "2", "--cache", "off", "--out", out, *SHORT,
        env=clean_env(),
        cwd=REPO,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    (line,) = load_run(out).episodes
    assert line["status"] in ("ok", "parse_fallback"), line.get("error")
    asked = [step for step in line["steps"] if step.get("raw_reply") is not None]
    assert asked and all(step["prompt_tokens"] > 0 for step in asked)
    # NavGPT's whole prompt goes as one user message: the server's count is near mapgpt's own.
    summary = json.loads((out / "summary.json").read_text())["run"]
    assert summary["api_errors"] == 0 and summary["llm"]["http_calls"] == len(asked)


def _episode_with_objects_at_its_start(data_dir: Path) -> str:
    for episode in load_episodes(data_dir, "reverie", "val_unseen"):
        if visible_objects(data_dir, episode.scan, episode.start_viewpoint):
            return episode.instr_id
    raise AssertionError("no REVERIE val_unseen episode starts where an object is visible")


def test_a_grounding_run_asks_the_real_server_which_object_and_exports_it(
    llama_url: str, data_dir: Path, tmp_path: Path
) -> None:
    # Stop is offered from the first step and an unreadable reply falls back to it, so the episode
    # stops where objects are in view and the grounding question is sent.
    episode = _episode_with_objects_at_its_start(data_dir)
    out = tmp_path / "grounding"
    result = run_mapgpt(
        "run", "--dataset", "reverie", "--split", "val_unseen", "--episodes", episode, "--llm", MODEL,
        "--base-url", llama_url, "--grounding", "--stop-after", "0", "--max-steps", "3",
        "--objects", "annotations", "--cache", "off", "--out", out, *SHORT,
        env=clean_env(MAPGPT_DATA=str(data_dir)),
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    (line,) = load_run(out).episodes
    assert line["status"] in ("ok", "parse_fallback"), line.get("error")
    steps = line["steps"]
    if steps[-1]["action"] != "ground":  # the model moved at every step and never stopped
        assert all(step["action"] != "stop" for step in steps) and "pred_obj_id" in line
        return
    ground = steps[-1]
    visible = {o.obj_id for o in visible_objects(data_dir, line["scan"], line["trajectory"][-1][0])}
    if visible:
        assert ground["raw_reply"] is not None and ground["prompt_tokens"] > 0
        assert ground["parse_status"] == "ok" or ground["parse_status"].startswith("fallback")
    assert line["pred_obj_id"] is None or str(line["pred_obj_id"]) in visible
    exported = tmp_path / "submission.json"
    done = run_mapgpt("export", out, "--out", exported, env=clean_env(MAPGPT_DATA=str(data_dir)), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    (entry,) = json.loads(exported.read_text())
    assert entry["predObjId"] == line["pred_obj_id"]
    scored = run_mapgpt("score", out, "--format", "json", env=clean_env(MAPGPT_DATA=str(data_dir)), cwd=tmp_path)
    assert scored.returncode == 0, scored.stderr
    assert "rgs" in scored.stdout
