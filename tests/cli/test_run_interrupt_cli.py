"""Ctrl-C during `mapgpt run` says what was kept: the folder of finished episodes, or that nothing was saved."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any

from mapgpt_cli.testing import ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel, cli_env, run_cli, start_cli, stderr_lines


class HeldModel:
    """A responder that holds every request until released, and says when the first one has arrived."""

    def __init__(self) -> None:
        self.arrived = threading.Event()
        self.release = threading.Event()
        self.answer = HashedModel()

    def __call__(self, request: dict[str, Any]) -> str:
        self.arrived.set()
        self.release.wait(timeout=300)
        return self.answer(request)


def _interrupt_run(tmp_path: Path, run_dir: Path, limit: int) -> list[str]:
    model = HeldModel()
    with ScriptedChatServer(model) as server:
        args = ["run", "--llm", "openai:any", "--base-url", server.base_url, "--cache", "off", "--quiet"]
        proc = start_cli([*args, "--limit", str(limit), "--out", str(run_dir)], cli_env(**FAST_BACKOFF), tmp_path)
        try:
            assert model.arrived.wait(timeout=300), "the run never reached the server"
            proc.send_signal(signal.SIGINT)
            _, stderr = proc.communicate(timeout=300)
        finally:
            model.release.set()
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 130, stderr
    return [line for line in stderr.splitlines() if line.strip()]


def test_ctrl_c_before_the_first_episode_finishes_says_nothing_was_saved(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    lines = _interrupt_run(tmp_path, run_dir, limit=3)
    assert lines == ["interrupted before any episode finished: nothing was saved; run the same command to start again"]
    assert not run_dir.exists()


def test_ctrl_c_after_finished_episodes_names_the_folder_that_holds_them(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    with ScriptedChatServer(HashedModel()) as server:
        args = ["run", "--llm", "openai:any", "--base-url", server.base_url, "--cache", "off", "--quiet"]
        first = run_cli([*args, "--limit", "1", "--out", str(run_dir)], cli_env(**FAST_BACKOFF), tmp_path)
    assert first.returncode == 0, stderr_lines(first)
    # The same folder, widened to three episodes: the first is kept while the others are in flight.
    lines = _interrupt_run(tmp_path, run_dir, limit=3)
    assert lines == [f"interrupted: finished episodes are saved in {run_dir}; run the same command to resume"]
