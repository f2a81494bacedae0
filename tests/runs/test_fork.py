"""`mapgpt fork` in-process: 20 val_unseen episodes forked at K=2 onto a second loopback server.

The parent runs on server A; the fork on server B. Its first K steps must be the parent's, B
must hear nothing of steps before K, and B's first request of each episode must carry the
parent's K steps as its history. The refusals (old logs, sampled replies, API errors, a request
or a move the log does not answer) are one-line ConfigErrors.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.agent.call_replay import ReplayMismatch
from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.fork import ForkChoice, execute_fork, fork_config, load_parent, plan_fork
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.testing import ScriptedChatServer, parse_action_options
from tests.reliability._support import HashedModel, user_text

AT = 2
EPISODES = 20
# NavGPT's planner (once, at step 0) and its history rewrite (after every move): three calls in a step.
NAVGPT_EXTRA_CALLS = (("history_chain", True), ("planner", True))


def first_option(request: dict[str, Any]) -> str:
    """Server B's policy: always the first option that is not stop (another model than A's)."""
    options = parse_action_options(user_text(request))
    label = next((label for label, text in options if text != "stop"), options[0][0])
    return f"Thought: Option {label} looks right.\nNew Planning: Keep going.\nAction: {label}"


def _step_of(request: dict[str, Any]) -> int:
    found = re.search(r"Action options \(step (\d+)\)", user_text(request))
    assert found, "a MapGPT prompt names its step"
    return int(found.group(1))


@pytest.fixture(scope="module")
def parent(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("parent") / "run"
    with ScriptedChatServer(HashedModel()) as server_a:
        config = RunConfig(
            agent=AgentConfig(llm="openai:model-a", objects="annotations"),
            client=ClientConfig(base_url=server_a.base_url, cache_mode="off"),
            split="val_unseen",
            limit=EPISODES,
            data_dir=data_dir,
            out=out,
        )
        execute_run(config)
    return out


def _fork(parent: Path, out: Path, base_url: str, *, at: int = AT, **agent: Any) -> Any:
    given = RunConfig(
        agent=AgentConfig(llm="openai:model-b", **agent),
        client=ClientConfig(base_url=base_url, cache_mode="off"),
        out=out,
    )
    loaded = load_parent(parent)
    config = fork_config(given, loaded, ["llm", "base_url", "cache_mode", "out", *agent])
    return plan_fork(config, loaded, ForkChoice(all=True), at)


def test_fork_replays_k_steps_then_asks_the_new_server(parent: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(first_option) as server_b:
        result = execute_fork(_fork(parent, tmp_path / "fork", server_b.base_url))
        requests = [r.body for r in server_b.requests if r.body is not None]
    parents = {line["instr_id"]: line for line in load_run(parent).episodes}
    forks = {line["instr_id"]: line for line in load_run(result.run_dir).episodes}  # as a reader sees them
    assert len(forks) == EPISODES and set(forks) == set(parents)
    for instr_id, line in forks.items():
        mine, theirs = line["steps"], parents[instr_id]["steps"]
        keep = min(AT, len(theirs))
        assert [(s["action"], s["moved_to"]) for s in mine[:keep]] == [
            (s["action"], s["moved_to"]) for s in theirs[:keep]
        ]
        assert [s.get("replayed") for s in mine[:keep]] == [True] * keep
        assert line["trajectory"][: keep + 1] == parents[instr_id]["trajectory"][: keep + 1] or keep < AT
        assert line["fork"] == {
            "parent_run": str(parent),
            "parent_config_digest": result.run.manifest["fork"]["parent_config_digest"],
            "at_step": AT,
        }
    # B never heard of a step before K; it heard of every episode that lasted past K.
    assert requests and min(_step_of(r) for r in requests) == AT
    lasted = [i for i, line in parents.items() if all(s["action"] != "stop" for s in line["steps"][:AT])]
    firsts: dict[str, dict[str, Any]] = {}
    for request in requests:
        text = " ".join(user_text(request).split())
        instr_id = next(i for i in lasted if " ".join(parents[i]["instruction"].split()) in text)
        firsts.setdefault(instr_id, request)
    assert set(firsts) == set(lasted)
    for instr_id, request in firsts.items():
        # Its first request is step K, carrying the parent's state after K steps as the parent's step K showed it.
        assert _step_of(request) == AT
        text = user_text(request)
        shown = parents[instr_id]["steps"][AT]["prompt"]
        for section in ("history", "trajectory", "map", "previous_planning"):
            assert shown[section] and shown[section] in text, section
        assert shown["history"].count("step ") == AT
    manifest = json.loads((tmp_path / "fork" / "manifest.json").read_text())
    assert manifest["config"]["fork"]["at_step"] == AT and manifest["config"]["llm"] == "openai:model-b"


def test_a_resumed_fork_keeps_its_episodes_and_asks_only_for_the_rest(parent: Path, tmp_path: Path) -> None:
    out = tmp_path / "fork"
    with ScriptedChatServer(first_option) as server_b:
        first = execute_fork(_fork(parent, out, server_b.base_url))
        lines = (out / "episodes.jsonl").read_text().splitlines()
        (out / "episodes.jsonl").write_text("\n".join(lines[:5]) + "\n")  # as if killed after five episodes
        asked = server_b.request_count
        again = execute_fork(_fork(parent, out, server_b.base_url))
        assert again.progress.skipped == 5 and server_b.request_count < 2 * asked
    assert {line["instr_id"]: line["trajectory"] for line in again.run.episodes} == {
        line["instr_id"]: line["trajectory"] for line in first.run.episodes
    }
    with pytest.raises(ConfigError, match="config"):
        execute_fork(_fork(parent, out, "http://127.0.0.1:9/v1", at=3))  # another fork step is another fork


def test_a_changed_prompt_flag_that_moves_the_options_is_refused(parent: Path, tmp_path: Path) -> None:
    """--stop-after 0 puts "stop" among step 0's options, so the parent's letters name other moves."""
    with pytest.raises(ReplayMismatch, match="leads the agent") as caught:
        execute_fork(_fork(parent, tmp_path / "fork", "http://127.0.0.1:9/v1", stop_after=0))
    assert "\n" not in str(caught.value)


def _tampered(parent: Path, tmp_path: Path, change: Any) -> Path:
    copy = tmp_path / "parent"
    copy.mkdir()
    for name in ("manifest.json", "summary.json"):
        (copy / name).write_text((parent / name).read_text())
    lines = [json.loads(line) for line in (parent / "episodes.jsonl").read_text().splitlines()]
    change(lines[0])
    (copy / "episodes.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return copy


def _unsent(line: dict[str, Any]) -> None:
    line["steps"][0]["model_calls"][0]["request_sha256"] = "0" * 64


def _old(line: dict[str, Any]) -> None:
    for step in line["steps"]:
        step.pop("model_calls", None)


def _sampled(line: dict[str, Any]) -> None:
    line["steps"][1]["model_calls"][0]["temperature"] = 0.7


def _api_error(line: dict[str, Any]) -> None:
    line["steps"][1] = {**line["steps"][1], "action": "error", "error": "HTTP 500"}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (_unsent, "asks the model something the parent run did not"),
        (_old, "before mapgpt logged each model call"),
        (_sampled, "sampled at temperature 0.7"),
        (_api_error, "API error at step 1"),
    ],
    ids=["request-differs", "old-log", "sampled", "api-error"],
)
def test_a_log_that_cannot_be_replayed_is_refused_with_one_line(
    parent: Path, tmp_path: Path, change: Any, match: str
) -> None:
    copy = _tampered(parent, tmp_path, change)
    with pytest.raises(ConfigError, match=match) as caught:
        execute_fork(_fork(copy, tmp_path / "fork", "http://127.0.0.1:9/v1"))
    assert "\n" not in str(caught.value)
    assert not (tmp_path / "fork" / "episodes.jsonl").exists() or not (tmp_path / "fork" / "episodes.jsonl").read_text()


def test_a_fork_at_zero_replays_nothing(parent: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(first_option) as server_b:
        result = execute_fork(_fork(parent, tmp_path / "fork", server_b.base_url, at=0))
        assert min(_step_of(r.body) for r in server_b.requests if r.body is not None) == 0
    assert not any(step.get("replayed") for line in result.run.episodes for step in line["steps"])


def test_choices_and_bad_arguments_are_one_line_errors(parent: Path, tmp_path: Path) -> None:
    loaded = load_parent(parent)
    config = replace(RunConfig.from_json(loaded.manifest, base=RunConfig(out=tmp_path / "f")), episode_ids=())
    for choice, match in [
        (ForkChoice(), "one of --episodes"),
        (ForkChoice(all=True, outcome="lost"), "one of --episodes"),
        (ForkChoice(outcome="nowhere"), "--class must be one of"),
        (ForkChoice(episodes=("no_such_0",)), "not among the 20 finished"),
    ]:
        with pytest.raises(ConfigError, match=match):
            plan_fork(config, loaded, choice, AT)
    with pytest.raises(ConfigError, match="--at must be 0 or more"):
        plan_fork(config, loaded, ForkChoice(all=True), -1)
    with pytest.raises(ConfigError, match="needs --out"):
        plan_fork(replace(config, out=None), loaded, ForkChoice(all=True), AT)
    with pytest.raises(ConfigError, match="is the parent run"):
        plan_fork(replace(config, out=parent), loaded, ForkChoice(all=True), AT)
    with pytest.raises(ConfigError, match="not a run directory"):
        load_parent(tmp_path)
    lost = plan_fork(config, loaded, ForkChoice(outcome="lost"), AT) if _has_lost(loaded) else None
    assert lost is None or all(ep.instr_id in {line["instr_id"] for line in loaded.episodes} for ep in lost.episodes)


def _has_lost(loaded: Any) -> bool:
    from mapgpt_cli.eval.outcomes import classify_episode
    from mapgpt_cli.runs.lookup import run_episodes
    from mapgpt_cli.sim.scan import load_scan

    folder, episodes = run_episodes(loaded, None)
    lines = {line["instr_id"]: line for line in loaded.episodes}
    return any(
        classify_episode(load_scan(folder, ep.scan), ep, lines[ep.instr_id]).outcome == "lost"
        for ep in episodes
        if ep.instr_id in lines
    )


def test_a_model_free_parent_forks_onto_a_model_and_onto_itself(tmp_path: Path) -> None:
    """The heuristic logs its replies without a model: they answer a model agent's first K calls."""
    parent = tmp_path / "heuristic"
    execute_run(RunConfig(agent=AgentConfig(agent="heuristic"), split="demo", limit=8, out=parent))
    loaded = load_parent(parent)
    theirs = {line["instr_id"]: line for line in loaded.episodes}
    with ScriptedChatServer(first_option) as server_b:
        given = RunConfig(
            agent=AgentConfig(agent="mapgpt", llm="openai:model-b"),
            client=ClientConfig(base_url=server_b.base_url, cache_mode="off"),
            out=tmp_path / "onto-mapgpt",
        )
        config = fork_config(given, loaded, ["agent", "llm", "base_url", "cache_mode", "out"])
        onto_model = execute_fork(plan_fork(config, loaded, ForkChoice(all=True), AT))
        assert server_b.requests and min(_step_of(r.body) for r in server_b.requests if r.body) == AT
    same = execute_fork(
        plan_fork(fork_config(RunConfig(out=tmp_path / "same"), loaded, ["out"]), loaded, ForkChoice(all=True), AT)
    )
    for result in (onto_model, same):
        for line in load_run(result.run_dir).episodes:
            parent_steps = theirs[line["instr_id"]]["steps"][:AT]
            assert [s["moved_to"] for s in line["steps"][: len(parent_steps)]] == [s["moved_to"] for s in parent_steps]
    # The heuristic forked onto itself is its own run again: the same walk everywhere.
    assert {line["instr_id"]: line["trajectory"] for line in load_run(same.run_dir).episodes} == {
        i: line["trajectory"] for i, line in theirs.items()
    }


def test_navgpt_steps_of_several_calls_are_replayed_call_by_call(tmp_path: Path) -> None:
    """NavGPT asks its planner and its history prompt besides the step: every call is logged and replayed."""
    parent = tmp_path / "navgpt"
    with ScriptedChatServer() as server_a:  # its default responder answers NavGPT's prompts
        client = ClientConfig(base_url=server_a.base_url, cache_mode="off")
        execute_run(
            RunConfig(
                agent=AgentConfig(agent="navgpt", llm="openai:a", agent_options=NAVGPT_EXTRA_CALLS),
                client=client,
                split="demo",
                limit=6,
                out=parent,
            )
        )
    loaded = load_parent(parent)
    assert any(len(step.get("model_calls", [])) > 1 for line in loaded.episodes for step in line["steps"][:AT])
    with ScriptedChatServer() as server_b:
        given = RunConfig(
            agent=AgentConfig(llm="openai:b"),
            client=ClientConfig(base_url=server_b.base_url, cache_mode="off"),
            out=tmp_path / "fork",
        )
        config = fork_config(given, loaded, ["llm", "base_url", "cache_mode", "out"])
        result = execute_fork(plan_fork(config, loaded, ForkChoice(all=True), AT))
        asked = server_b.request_count
    forks = load_run(result.run_dir).episodes
    theirs = {line["instr_id"]: line for line in loaded.episodes}
    for line in forks:
        parent_steps = theirs[line["instr_id"]]["steps"][:AT]
        assert [s["moved_to"] for s in line["steps"][: len(parent_steps)]] == [s["moved_to"] for s in parent_steps]
        for mine, logged in zip(line["steps"], parent_steps, strict=False):
            assert [c["reply"] for c in mine["model_calls"]] == [c["reply"] for c in logged["model_calls"]]
    # Server B answered exactly the calls of the steps from K on: none of the replayed ones.
    assert asked == sum(len(s.get("model_calls", [])) for line in forks for s in line["steps"] if not s.get("replayed"))


def test_fork_config_takes_the_flags_given_and_keeps_the_parents_others(parent: Path) -> None:
    loaded = load_parent(parent)
    recorded_url = loaded.manifest["server"]["base_url"]
    given = RunConfig(
        agent=AgentConfig(agent="navgpt", llm="openai:b", agent_options=()),
        client=ClientConfig(base_url="http://127.0.0.1:9/v1"),
        max_steps=7,
    )
    kept = fork_config(given, loaded, ["llm"])
    assert kept.agent.agent_name == "mapgpt" and kept.agent.llm == "openai:b" and kept.max_steps == 15
    assert kept.split == "val_unseen" and kept.agent.objects.value == "annotations"
    assert kept.client.base_url == recorded_url  # the parent's server unless --base-url is given
    changed = fork_config(given, loaded, ["agent", "llm", "base_url", "max_steps"])
    assert changed.agent.agent_name == "navgpt" and changed.max_steps == 7
    assert changed.client.base_url == "http://127.0.0.1:9/v1"
