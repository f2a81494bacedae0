"""A run through 10 % injected server faults ends with exactly the episodes of a fault-free run.

Both runs use the same scripted model (answers depend only on the prompt), the demo house and
no cache, so every step reaches the server; the faulty server draws a seeded mix of every fault
kind. The summary must count one retry per injected fault, and parse fallbacks (replies with no
action) must be counted and resolved the same way in both runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.agent.base import PARSE_OK
from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing import FAULT_KINDS, FaultPlan, ScriptedChatServer, parse_action_options
from tests.reliability._support import FAST_BACKOFF, HashedModel, behaviour, lines_by_id

FAULT_RATE = 0.10
# The first requests are answered normally: before a server has ever answered, an HTML page
# means a wrong URL and rightly stops the run (see test_bad_input); later it is a transient page.
CLEAN_START = 12
PLAN = FaultPlan(rate=FAULT_RATE, kinds=FAULT_KINDS, seed=11, script=(None,) * CLEAN_START, timeout_sleep_s=1.5)


def _run(base_url: str, out: Path) -> dict[str, Any]:
    options = RunConfig(
        # A timeout fault costs 1 s; a shorter limit could time out a normal answer on a busy machine,
        # and one spurious retry would spoil the exact counts checked below.
        agent=AgentConfig(llm="openai:any"),
        client=ClientConfig(base_url=base_url, cache_mode="off", timeout_s=1.0),
        split="demo",
        out=out,
        max_concurrency=8,
    )
    return execute_run(options).summary


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = tmp_path_factory.mktemp("faults")
    model = HashedModel(no_action_every=9)
    with pytest.MonkeyPatch.context() as mp:
        for name, value in FAST_BACKOFF.items():
            mp.setenv(name, value)
        with ScriptedChatServer(model) as clean_server:
            clean = _run(clean_server.base_url, work / "clean")
            clean_requests = clean_server.request_count
        with ScriptedChatServer(model, faults=PLAN) as faulty_server:
            faulty = _run(faulty_server.base_url, work / "faulty")
            faulty_requests = faulty_server.request_count
        injected = [PLAN.fault_for(i) for i in range(faulty_requests)]
    return {
        "clean": clean,
        "faulty": faulty,
        "clean_dir": work / "clean",
        "faulty_dir": work / "faulty",
        "clean_requests": clean_requests,
        "faulty_requests": faulty_requests,
        "injected": [f for f in injected if f is not None],
    }


def test_every_fault_kind_was_injected_at_about_the_planned_rate(runs):
    assert set(runs["injected"]) == set(FAULT_KINDS)
    share = len(runs["injected"]) / runs["faulty_requests"]
    assert 0.06 < share < 0.14


def test_episodes_equal_those_of_a_fault_free_run(runs):
    clean, faulty = lines_by_id(runs["clean_dir"]), lines_by_id(runs["faulty_dir"])
    assert len(clean) == 60 and set(faulty) == set(clean)
    for instr_id, line in clean.items():
        assert behaviour(faulty[instr_id]) == behaviour(line), instr_id
    assert all(line["status"] != "api_error" for line in faulty.values())
    # The walk varies between episodes, so equality above is not the same 15 steps everywhere.
    assert len({len(line["steps"]) for line in clean.values()}) > 3


def test_summary_counts_one_retry_per_injected_fault(runs):
    faulty, clean = runs["faulty"]["run"], runs["clean"]["run"]
    assert faulty["retries"] == len(runs["injected"]) > 0
    assert faulty["llm"]["retries"] == len(runs["injected"])
    assert faulty["llm"]["http_calls"] == runs["faulty_requests"] == runs["clean_requests"] + len(runs["injected"])
    assert faulty["llm"]["rate_limited"] == runs["injected"].count("429")
    assert clean["retries"] == clean["llm"]["retries"] == 0
    assert clean["llm"]["http_calls"] == runs["clean_requests"]
    per_line = sum(line["retries"] for line in lines_by_id(runs["faulty_dir"]).values())
    assert per_line == faulty["retries"]
    assert json.loads((runs["faulty_dir"] / "summary.json").read_text())["run"] == faulty


def test_replies_without_an_action_are_counted_and_take_the_papers_fallback(runs):
    lines = lines_by_id(runs["faulty_dir"])
    fallback_steps = [
        (line, step) for line in lines.values() for step in line["steps"] if step["parse_status"] != PARSE_OK
    ]
    assert fallback_steps
    assert runs["faulty"]["run"]["parse_fallbacks"] == runs["clean"]["run"]["parse_fallbacks"] == len(fallback_steps)
    fallback_episodes = {line["instr_id"] for line, _ in fallback_steps}
    assert {i for i, line in lines.items() if line["status"] == "parse_fallback"} == fallback_episodes
    assert runs["faulty"]["run"]["parse_fallback_episodes"] == len(fallback_episodes)
    for line, step in fallback_steps:
        assert step["parse_status"] == "fallback:no-action"
        # The prompt's own option list decides: stop when it is offered, else the first move.
        options = parse_action_options("Action options:\n" + step["prompt"]["action_options"])
        stops = [label for label, text in options if text == "stop"]
        moves = [label for label, text in options if text != "stop"]
        assert step["action_label"] == (stops[0] if stops else moves[0])
        if stops:
            assert line["steps"][-1] is step  # the fallback stopped the episode
