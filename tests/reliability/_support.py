"""Shared pieces of the reliability tests: the CLI as a subprocess, a deterministic model, run files.

The scripted model picks an action option by hashing the whole prompt, so the same prompt always
gets the same answer (a run with faults can be compared to one without) while episodes still
wander and stop at different steps. Optionally a share of replies names no action at all.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from mapgpt_cli.llm import message_text
from mapgpt_cli.testing import ScriptedHTTPError, parse_action_options
from tests.support.cli import CliResult, run_mapgpt

# `python -m mapgpt_cli` is the console script without depending on where pip put it.
MAPGPT = (sys.executable, "-m", "mapgpt_cli")
# Retries back off from 10 ms instead of 1 s, so fault-heavy runs stay short.
FAST_BACKOFF = {"MAPGPT_BACKOFF_BASE_S": "0.01"}
NO_ACTION_REPLY = "Thought: The corridor splits and I cannot tell which way the instruction means."
# Fields that measure one execution (time, cache, retries) rather than what the agent did.
EPISODE_TIMING_FIELDS = ("duration_s", "retries")
STEP_TIMING_FIELDS = ("latency_s", "cache_hit", "retries")


def user_text(request: dict[str, Any]) -> str:
    return "\n".join(message_text(m.get("content")) for m in request.get("messages", []) if m.get("role") == "user")


def _digest(request: dict[str, Any]) -> int:
    prompt = "\n".join(message_text(m.get("content")) for m in request.get("messages", []) if isinstance(m, dict))
    return int(hashlib.sha256(prompt.encode("utf-8")).hexdigest(), 16)


class HashedModel:
    """A responder: option chosen by the prompt's hash; every `no_action_every`-th prompt (by hash) gets no action.

    `fail_instructions` maps instruction text -> "400" (answer HTTP 400) or "no-action" (a reply
    without an action) for requests whose prompt contains it, while `broken` is True.
    """

    def __init__(self, no_action_every: int = 0, fail_instructions: dict[str, str] | None = None) -> None:
        self.no_action_every = no_action_every
        self.fail_instructions = dict(fail_instructions or {})
        self.broken = True

    def __call__(self, request: dict[str, Any]) -> str:
        user = user_text(request)
        if self.broken:
            for text, how in self.fail_instructions.items():
                if text in user:
                    if how == "400":
                        raise ScriptedHTTPError(400, "This request was rejected by the scripted moderation filter.")
                    return NO_ACTION_REPLY
        digest = _digest(request)
        if self.no_action_every and digest % self.no_action_every == 0:
            return NO_ACTION_REPLY
        options = parse_action_options(user)
        assert options, "the prompt carries no action options"
        label, text = options[(digest // 7) % len(options)]
        fmt = request.get("response_format")
        thought = f"Option {label} ({text[:50]}) matches the next part of the instruction."
        if isinstance(fmt, dict) and fmt.get("type") in ("json_schema", "json_object"):
            return json.dumps({"thought": thought, "new_planning": "Follow the instruction.", "action": label})
        return f"Thought: {thought}\nNew Planning: Follow the instruction.\nAction: {label}"


def cli_env(**extra: str) -> dict[str, str]:
    """The environment for a `mapgpt` subprocess: no OpenAI settings leaking in from the caller."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OPENAI_", "MAPGPT_"))}
    env.update(extra)
    return env


def default_sigint() -> None:
    # A child inherits an ignored SIGINT from a parent started in the background, and Python
    # then never raises KeyboardInterrupt; a terminal's Ctrl-C always meets the default action.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_cli(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*MAPGPT, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=cwd,
        preexec_fn=default_sigint,
    )


def run_cli(args: list[str], env: dict[str, str], cwd: Path, timeout_s: float = 60) -> CliResult:
    """`mapgpt ARGS` in this process (tests/support/cli.py); `timeout_s` bounds only a real process."""
    del timeout_s  # nothing outside the process can stop an in-process run
    return run_mapgpt(*args, env=env, cwd=cwd)


def run_cli_process(
    args: list[str], env: dict[str, str], cwd: Path, timeout_s: float = 60
) -> subprocess.CompletedProcess:
    """`mapgpt ARGS` as a child process, for a test whose subject is the process itself."""
    return subprocess.run(
        [*MAPGPT, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout_s, preexec_fn=default_sigint
    )


def stderr_lines(result: CliResult | subprocess.CompletedProcess) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.strip()]


def raw_lines(run_dir: Path) -> list[bytes]:
    """The complete lines of episodes.jsonl as bytes (a torn tail excluded)."""
    path = Path(run_dir) / "episodes.jsonl"
    if not path.exists():
        return []
    data = path.read_bytes()
    return [line + b"\n" for line in data.split(b"\n")[:-1]]


def lines_by_id(run_dir: Path) -> dict[str, dict[str, Any]]:
    return {line["instr_id"]: line for line in (json.loads(raw) for raw in raw_lines(run_dir))}


def behaviour(line: dict[str, Any]) -> dict[str, Any]:
    """What the agent did in an episode: the line without its timing, cache and retry fields."""
    kept = {k: v for k, v in line.items() if k not in EPISODE_TIMING_FIELDS}
    kept["steps"] = [{k: v for k, v in step.items() if k not in STEP_TIMING_FIELDS} for step in line["steps"]]
    return kept
