"""An interrupted `mapgpt run --retry-failed` loses no episode: each old record stays until its new one is written.

A first run (in-process, against a server that answers six of eight episodes without an action)
leaves six `parse_fallback` episodes. Their retry, against a slow healthy server, is killed with
SIGKILL at random moments: after every kill the run scores with all eight episodes, each in its old
state or its new one, and the same command then finishes the retry. Ctrl-C says how far the retry
got and summary.json agrees; the closing lines of a finished retry agree with each other.
"""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from mapgpt_cli.config import AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.retry_failed import retry_config
from mapgpt_cli.runs.scoring import score_path
from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import (
    FAST_BACKOFF,
    HashedModel,
    cli_env,
    raw_lines,
    run_cli,
    start_cli,
    stderr_lines,
    user_text,
)

LIMIT = 8
KILLS = 4


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    return load_episodes(DEMO_DATA_DIR, "r2r", "demo")[:LIMIT]


@pytest.fixture(scope="module")
def failed_run(episodes: list[Episode], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run of eight episodes, six of them ended with an unparseable reply."""
    out = tmp_path_factory.mktemp("failed") / "run"
    model = HashedModel(fail_instructions={ep.instruction: "no-action" for ep in episodes[2:]})
    with ScriptedChatServer(model) as server:
        client = ClientConfig(base_url=server.base_url, cache_mode="off")
        execute_run(RunConfig(agent=AgentConfig(llm="openai:any"), client=client, split="demo", limit=LIMIT, out=out))
    statuses = {json.loads(raw)["instr_id"]: json.loads(raw)["status"] for raw in raw_lines(out)}
    assert [statuses[ep.instr_id] for ep in episodes] == ["ok"] * 2 + ["parse_fallback"] * 6
    return out


def _copy(run_dir: Path, where: Path) -> Path:
    copy = where / "run"
    shutil.copytree(run_dir, copy)
    return copy


def _retry_command(run_dir: Path, server: ScriptedChatServer, connections: int = 1) -> list[str]:
    args = ["run", "--retry-failed", str(run_dir), "--base-url", server.base_url, "--cache", "off"]
    return [*args, "--max-connections", str(connections), "--quiet"]


def _current(run_dir: Path) -> dict[str, bytes]:
    """The line that counts for each episode (the last one), as a reader sees the file now."""
    out: dict[str, bytes] = {}
    for raw in raw_lines(run_dir):
        out[json.loads(raw)["instr_id"]] = raw
    return out


def _scored(run_dir: Path) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a torn last line is dropped with a warning: that is fine here
        return len(score_path(run_dir).metrics)  # no --allow-partial: every selected episode must be there


def _replaced(run_dir: Path, before: dict[str, bytes]) -> set[str]:
    now = _current(run_dir)
    return {iid for iid in now if now[iid] != before[iid]}


def _wait_until(proc: subprocess.Popen, condition: Callable[[], bool]) -> None:
    while not condition() and proc.poll() is None:
        time.sleep(0.005)


def test_kill_9_during_a_retry_keeps_every_episode_and_the_same_command_finishes(failed_run, tmp_path):
    run_dir = _copy(failed_run, tmp_path)
    before = _current(run_dir)
    failed = {iid for iid, raw in before.items() if json.loads(raw)["status"] == "parse_fallback"}
    rng = random.Random(4711)
    replaced_so_far: set[str] = set()
    with ScriptedChatServer(HashedModel(), latency_s=0.05) as slow:
        command = _retry_command(run_dir, slow, connections=2)
        for kill in range(KILLS):
            proc = start_cli(command, cli_env(**FAST_BACKOFF), tmp_path)
            if kill % 2:  # every other kill lands just after a new record, the rest anywhere from start-up on
                done = len(replaced_so_far)
                _wait_until(proc, lambda: len(_replaced(run_dir, before)) > done)  # noqa: B023 (called at once)
            target = slow.request_count + rng.randint(0, 8)
            _wait_until(proc, lambda: slow.request_count >= target)  # noqa: B023 (called at once)
            assert proc.poll() is None, "the retry finished before it was killed; lower the randint bounds"
            proc.kill()
            proc.communicate(timeout=30)
            now = _current(run_dir)
            assert set(now) == set(before)  # every episode has a record
            for iid, raw in now.items():
                if raw != before[iid]:  # a new record only where the old one failed, and a finished one
                    assert iid in failed and json.loads(raw)["status"] == "ok", iid
            replaced = _replaced(run_dir, before)
            assert replaced >= replaced_so_far  # a replacement is never undone
            replaced_so_far = replaced
            assert _scored(run_dir) == LIMIT
        assert 2 <= len(replaced_so_far) < len(failed), "the kills fell outside the retry; change the seed"
        left = len(failed) - len(replaced_so_far)
        final = run_cli(command, cli_env(**FAST_BACKOFF), tmp_path)
    assert final.returncode == 0, final.stderr
    after = _current(run_dir)
    assert len(raw_lines(run_dir)) == LIMIT  # the finished retry compacted the file: one record per episode
    assert {json.loads(raw)["status"] for raw in after.values()} == {"ok"}
    assert all(after[iid] == before[iid] for iid in set(before) - failed)
    summary = json.loads((run_dir / "summary.json").read_text())["run"]
    assert summary["retry"] == {"failed": left, "re_ran": left, "failed_again": 0, "left": 0, "unfinished_run": 0}
    assert summary["parse_fallback_episodes"] == 0 and summary["episodes_finished"] == LIMIT
    lines = stderr_lines(final)
    done = "it now ends cleanly" if left == 1 else "all now end cleanly"
    assert f"re-ran {left} failed episode{'s' if left > 1 else ''}: {done}" in lines, lines
    assert not any("nothing to re-run" in line or "episodes ended" in line for line in lines)


class HoldOne:
    """A healthy model that holds every request about one instruction until released."""

    def __init__(self, instruction: str) -> None:
        self.instruction = instruction
        self.arrived = threading.Event()
        self.release = threading.Event()
        self.answer = HashedModel()

    def __call__(self, request: dict[str, Any]) -> str:
        if self.instruction in user_text(request):
            self.arrived.set()
            self.release.wait(timeout=60)
        return self.answer(request)


def test_ctrl_c_during_a_retry_says_how_far_it_got_and_summary_json_agrees(failed_run, episodes, tmp_path):
    run_dir = _copy(failed_run, tmp_path)
    before = _current(run_dir)
    # One connection, so the failed episodes are re-run in order: the first is done when the second is held.
    model = HoldOne(episodes[3].instruction)
    with ScriptedChatServer(model) as server:
        command = _retry_command(run_dir, server)
        proc = start_cli(command, cli_env(**FAST_BACKOFF), tmp_path)
        try:
            assert model.arrived.wait(timeout=60), "the retry never reached the second failed episode"
            proc.send_signal(signal.SIGINT)
            _, stderr = proc.communicate(timeout=60)
        finally:
            model.release.set()
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 130, stderr
        assert [line for line in stderr.splitlines() if line.strip()] == [
            f"interrupted: re-ran 1 of the 6 failed episodes; every other episode keeps its earlier record in "
            f"{run_dir}; run the same command to finish the retry"
        ]
        now = _current(run_dir)
        assert [iid for iid in now if now[iid] != before[iid]] == [episodes[2].instr_id]
        summary = json.loads((run_dir / "summary.json").read_text())["run"]
        assert summary["interrupted"] is True
        assert summary["retry"] == {"failed": 6, "re_ran": 1, "failed_again": 0, "left": 5, "unfinished_run": 0}
        assert summary["parse_fallback_episodes"] == 5 and summary["episodes_finished"] == LIMIT
        assert "finished_at" not in json.loads((run_dir / "manifest.json").read_text())
        assert _scored(run_dir) == LIMIT
        again = run_cli(command, cli_env(**FAST_BACKOFF), tmp_path)
    assert again.returncode == 0, again.stderr
    assert "re-ran 5 failed episodes: all now end cleanly" in again.stderr
    assert {json.loads(raw)["status"] for raw in raw_lines(run_dir)} == {"ok"}


def test_the_closing_lines_of_a_retry_that_fails_again_agree(failed_run, episodes, tmp_path):
    run_dir = _copy(failed_run, tmp_path)
    # Two of the six still get no action: the retry says so, and points at a further retry for those two.
    still = HashedModel(fail_instructions={ep.instruction: "no-action" for ep in episodes[6:]})
    with ScriptedChatServer(still) as server:
        result = run_cli(_retry_command(run_dir, server), cli_env(**FAST_BACKOFF), tmp_path)
    assert result.returncode == 0, result.stderr
    lines = stderr_lines(result)
    assert "re-ran 6 failed episodes: 4 now end cleanly, 2 failed again" in lines
    assert (
        "episodes ended: 2 with an unparseable reply (the paper's fallback was taken); "
        f"re-run them with `mapgpt run --retry-failed {run_dir}`"
    ) in lines
    assert not any("nothing to re-run" in line for line in lines)
    summary = json.loads((run_dir / "summary.json").read_text())["run"]
    assert summary["retry"] == {"failed": 6, "re_ran": 6, "failed_again": 2, "left": 0, "unfinished_run": 0}


def test_a_retry_killed_before_its_summary_is_finished_by_the_same_command_without_a_server(
    failed_run, episodes, tmp_path
):
    # The state kill -9 leaves after the last re-run record was appended, before compaction and summary.json.
    run_dir = _copy(failed_run, tmp_path)
    redone = tmp_path / "redone"
    shutil.copytree(failed_run, redone)
    with ScriptedChatServer(HashedModel()) as server:
        execute_run(
            retry_config(RunConfig(client=ClientConfig(base_url=server.base_url)), redone, flags_given=["base_url"])
        )
    new = [raw for raw in raw_lines(redone) if raw not in raw_lines(failed_run)]
    assert len(new) == 6
    with open(run_dir / "episodes.jsonl", "ab") as handle:
        handle.write(b"".join(new))
    manifest = json.loads((run_dir / "manifest.json").read_text())
    del manifest["finished_at"]
    (run_dir / "manifest.json").write_text(json.dumps(manifest))
    assert json.loads((run_dir / "summary.json").read_text())["run"]["parse_fallback_episodes"] == 6  # stale
    # Nothing is left to re-run, so no request is sent (the server is a closed port) and no key is needed.
    result = execute_run(retry_config(RunConfig(client=ClientConfig(base_url="http://127.0.0.1:9/v1")), run_dir))
    assert result.retry is None and result.summary["run"]["parse_fallback_episodes"] == 0
    assert json.loads((run_dir / "summary.json").read_text()) == result.summary
    assert "finished_at" in json.loads((run_dir / "manifest.json").read_text())
    assert sorted(raw_lines(run_dir)) == sorted(raw_lines(redone))  # compacted: one record per episode
