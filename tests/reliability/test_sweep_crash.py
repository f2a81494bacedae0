"""Killing `mapgpt sweep` with SIGKILL twice loses nothing and asks nothing twice.

The loopback model server answers through a gate the test controls. After a chosen number of
answers the gate closes: every later request is held unanswered, and once as many are held as the
sweep has connections, every episode in flight waits at the gate, so every answer given so far
has reached the sweep's response cache. Then the sweep process is killed (SIGKILL), the held
requests are refused (the dead process never reads them), and the same command starts again.
Afterwards every cell's episodes equal those of an uninterrupted sweep, and the server answered
every request body once: the killed process's answered requests came from the cache, and only
the ones held unanswered at the kills were asked again.
"""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.sweep.scheduling import execute_sweep
from mapgpt_cli.sweep.sweep_spec import build_spec
from mapgpt_cli.testing import ScriptedChatServer, ScriptedHTTPError
from tests.reliability._support import FAST_BACKOFF, HashedModel, behaviour, cli_env, lines_by_id, run_cli, start_cli

CONNECTIONS = 4
GRID = ["map=none,topological", "planning=none,adaptive"]
LIMIT = 12  # episodes per cell: 48 in the sweep
KILL_AFTER = (25, 45)  # answers before the first kill, then after the first resume's start


class GatedModel:
    """HashedModel behind a gate: `close_after(n)` holds every request after the n-th answer."""

    def __init__(self) -> None:
        self.model = HashedModel(no_action_every=13)
        self.cond = threading.Condition()
        self.answered = 0
        self.limit: int | None = None
        self.held = 0
        self.refusing = False

    def close_after(self, answers: int | None) -> None:
        with self.cond:
            self.limit = answers
            self.refusing = False
            self.cond.notify_all()

    def _closed(self) -> bool:
        return self.limit is not None and self.answered >= self.limit

    def wait_held(self, count: int, timeout_s: float = 120) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: self.held >= count, timeout=timeout_s)

    def refuse_held(self) -> None:
        """Answer the held requests with an error (their asker is dead) and wait until none is held."""
        with self.cond:
            self.refusing = True
            self.cond.notify_all()
            assert self.cond.wait_for(lambda: self.held == 0, timeout=60)

    def __call__(self, body: dict[str, Any]) -> str:
        with self.cond:
            if self._closed():
                self.held += 1
                self.cond.notify_all()
                self.cond.wait_for(lambda: self.refusing or not self._closed())
                self.held -= 1
                self.cond.notify_all()
                if self.refusing:
                    raise ScriptedHTTPError(503, "the asker of this request was killed")
            self.answered += 1
        return self.model(body)


def _spec_args(server: ScriptedChatServer, work: Path) -> list[str]:
    return [
        "sweep",
        "--llm",
        "openai:any",
        "--base-url",
        server.base_url,
        "--limit",
        str(LIMIT),
        *(arg for g in GRID for arg in ("--grid", g)),
        "--max-connections",
        str(CONNECTIONS),
        "--cache-dir",
        str(work / "cache"),
        "--out",
        str(work / "sweep"),
        "--quiet",
    ]


def _bodies(server: ScriptedChatServer, status: int | None = 200) -> list[str]:
    return [json.dumps(r.body, sort_keys=True) for r in server.requests if r.status == status and r.body]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The uninterrupted sweep, in-process, without a cache: each cell's lines and every body asked."""
    out = tmp_path_factory.mktemp("reference") / "sweep"
    with ScriptedChatServer(HashedModel(no_action_every=13)) as server:
        flags = {"llm": "openai:any", "base_url": server.base_url, "limit": LIMIT, "cache_mode": "off"}
        flags.update(max_concurrency=CONNECTIONS, out=str(out))
        result = execute_sweep(build_spec(None, flags, GRID))
        bodies = _bodies(server)
    lines = {c.cell.name: lines_by_id(c.cell.run_dir) for c in result.cells}
    assert all(len(cell) == LIMIT for cell in lines.values())
    # No two cells ask the same: each episode in flight then has its own request at the gate.
    assert len(bodies) == len(set(bodies))
    return lines, bodies


def test_sigkill_twice_then_the_same_command_finishes_every_cell_asking_nothing_twice(reference, tmp_path):
    expected, reference_bodies = reference
    gate = GatedModel()
    with ScriptedChatServer(gate) as server:
        command = _spec_args(server, tmp_path)
        env = cli_env(**FAST_BACKOFF)
        kept: list[int] = []
        for answers in KILL_AFTER:
            gate.close_after(gate.answered + answers)
            proc = start_cli(command, env, tmp_path)
            reached = gate.wait_held(CONNECTIONS)
            assert proc.poll() is None and reached, proc.communicate(timeout=30)
            proc.send_signal(signal.SIGKILL)
            proc.communicate(timeout=30)
            assert proc.returncode == -signal.SIGKILL
            gate.refuse_held()
            kept.append(sum(len(lines_by_id(d)) for d in (tmp_path / "sweep").iterdir() if d.is_dir()))
        refused = _bodies(server, status=503)
        gate.close_after(None)
        final = run_cli(command, env, tmp_path, timeout_s=300)
        assert final.returncode == 0, final.stderr
        answered = _bodies(server)
    assert 0 < kept[0] < kept[1] < LIMIT * 4  # both kills fell inside the sweep, after some episodes
    assert f"resumed: {kept[1]} episodes were already finished" in final.stderr
    for name, lines in expected.items():
        finished = lines_by_id(tmp_path / "sweep" / name)
        assert finished.keys() == lines.keys(), name
        for instr_id, line in lines.items():
            assert behaviour(finished[instr_id]) == behaviour(line), (name, instr_id)
    # Every question answered exactly once over the three processes, and they are the uninterrupted sweep's.
    assert len(answered) == len(set(answered))
    assert sorted(answered) == sorted(reference_bodies)
    assert len(refused) == 2 * CONNECTIONS and set(refused) <= set(answered)
