"""A sweep against a loopback model server: its cells are the runs they stand for, sharing one K, one budget, one cache."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.runner import interleave
from mapgpt_cli.sweep.scheduling import execute_sweep
from mapgpt_cli.sweep.sweep_spec import build_spec
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import HashedModel, behaviour, lines_by_id

GRID = ["map=none,coordinate,topological", "planning=none,adaptive"]


@pytest.fixture()
def server():
    with ScriptedChatServer(HashedModel(no_action_every=13), latency_s=0.005) as srv:
        yield srv


def _flags(server, out, **extra):
    return {"llm": "openai:any", "base_url": server.base_url, "cache_mode": "off", "out": str(out), **extra}


def test_each_cell_equals_the_run_of_its_configuration_and_in_flight_never_exceeds_k(server, tmp_path):
    spec = build_spec(None, _flags(server, tmp_path / "sweep", limit=8, max_concurrency=3), GRID)
    result = execute_sweep(spec)
    assert server.max_in_flight <= 3
    assert [c.cell.name for c in result.cells][:2] == ["map-none__planning-none", "map-none__planning-adaptive"]
    for cell in result.cells:
        execute_run(replace(cell.cell.config, out=tmp_path / cell.cell.name))
        alone, swept = lines_by_id(tmp_path / cell.cell.name), lines_by_id(cell.cell.run_dir)
        assert swept.keys() == alone.keys()
        for instr_id, line in alone.items():
            assert behaviour(swept[instr_id]) == behaviour(line), cell.cell.name
        # An ordinary run directory: the manifest is the one `mapgpt run` writes for that configuration.
        manifest = json.loads((cell.cell.run_dir / "manifest.json").read_text())
        assert manifest["config"] == json.loads((tmp_path / cell.cell.name / "manifest.json").read_text())["config"]
        assert cell.summary["run"]["episodes_finished"] == 8


def test_cells_take_turns_so_every_cell_progresses_together(server, tmp_path):
    # One connection: episodes finish in queue order, which is one episode of each cell in turn.
    spec = build_spec(None, _flags(server, tmp_path / "sweep", limit=3, max_concurrency=1), GRID)
    order: list[int] = []
    execute_sweep(spec, on_episode=lambda index, line, progress: order.append(index))
    assert order == [0, 1, 2, 3, 4, 5] * 3
    assert interleave([[1, 2, 3], [4], [5, 6]]) == [(0, 1), (1, 4), (2, 5), (0, 2), (2, 6), (0, 3)]


def test_one_cost_limit_across_the_sweep(server, tmp_path):
    # gpt-4o has a price: the scripted server's usage makes each step cost something.
    flags = _flags(server, tmp_path / "sweep", limit=10, max_concurrency=1, cost_limit_usd=0.08)
    flags["llm"] = "gpt-4o"
    flags["observations"] = "text"
    result = execute_sweep(build_spec(None, flags, ["planning=none,adaptive"]))
    lines = [line for c in result.cells for line in lines_by_id(c.cell.run_dir).values()]
    spent = sum(line["cost_usd"] for line in lines)
    assert result.stopped_by_cost_limit and all(c.summary["run"]["stopped_by_cost_limit"] for c in result.cells)
    assert 0 < len(lines) < 20
    # With one connection the sweep stops at the first episode that takes the total over the limit.
    assert spent >= 0.08 and spent - max(line["cost_usd"] for line in lines) < 0.08
    assert all(lines_by_id(c.cell.run_dir) for c in result.cells)  # both cells progressed before the stop


def test_identical_requests_of_two_cells_are_asked_once(server, tmp_path):
    # --seed is not part of a model agent's identity: both cells send the very same requests.
    flags = _flags(server, tmp_path / "sweep", limit=6, max_concurrency=4, cache_mode="read-write")
    flags["cache_dir"] = str(tmp_path / "cache")
    result = execute_sweep(build_spec(None, flags, ["seed=0,1"]))
    bodies = [json.dumps(r.body, sort_keys=True) for r in server.requests]
    assert len(bodies) == len(set(bodies))
    first, second = (lines_by_id(c.cell.run_dir) for c in result.cells)
    assert {k: behaviour(v) for k, v in first.items()} == {k: behaviour(v) for k, v in second.items()}
    steps = sum(len(line["steps"]) for line in first.values())
    # Each step was asked once: the other cell had it from the cache or shared the answer in flight.
    assert len(bodies) == steps
