"""Rate limits over real runs: the provider's headers or --tpm keep a limited server from refusing,
429s never end an episode, a quota stops the run in one line and the same command resumes it.

The limits are enforced where they matter, at the server (testing/limits.ProviderLimits, a
token bucket as OpenAI keeps one): it counts what it admitted and what it refused. Runs go
through the CLI against a loopback server. The exact waits are measured on a virtual clock in
tests/llm/test_ratelimit.py.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.config import AgentConfig, CacheMode, ClientConfig, RunConfig
from mapgpt_cli.llm import RateLimiter, connect
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing import FaultPlan, ProviderLimits, RecordedRequest, ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel, cli_env, run_cli, stderr_lines

K = 8
LIMITED_RUN = ("--limit", str(K), "--max-steps", "3", "--max-tokens", "400")
# A bucket holds a minute's worth: a limit whose bucket is all but this many seconds of the run's
# tokens makes the run wait that long, so the limit binds and the test stays short.
PACED_S = 4.0


def _args(base_url: str, out: Path, *extra: str) -> list[str]:
    return [
        "run",
        "--llm",
        "openai:any",
        "--base-url",
        base_url,
        "--cache",
        "off",
        "--out",
        str(out),
        "--max-connections",
        str(K),
        "--quiet",
        *extra,
    ]


def _run(base_url: str, out: Path, *extra: str, printed: list[str] | None = None) -> dict:
    env = {"OPENAI_API_KEY": "", "OPENAI_BASE_URL": "", **FAST_BACKOFF}
    result = CliRunner().invoke(app, _args(base_url, out, *extra), env=env, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    if printed is not None:
        printed.extend(result.output.splitlines())
    return json.loads((out / "summary.json").read_text())


def _by_arrival(requests: list[RecordedRequest]) -> list[RecordedRequest]:
    return sorted(requests, key=lambda r: r.received_at)


@pytest.fixture(scope="module")
def tpm(tmp_path_factory: pytest.TempPathFactory) -> int:
    """A tokens-per-minute limit that the limited run exceeds by PACED_S seconds of its rate."""
    limits = ProviderLimits(tpm=10**9)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        _run(srv.base_url, tmp_path_factory.mktemp("calibrate") / "run", *LIMITED_RUN)
    return math.ceil(limits.counters.tokens_admitted * 60 / (60 + PACED_S))


def test_the_servers_headers_pace_a_run_without_flags(tmp_path, tpm):
    limits = ProviderLimits(tpm=tpm)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        summary = _run(srv.base_url, tmp_path / "run", *LIMITED_RUN)
    run, counters = summary["run"], limits.counters
    assert run["api_errors"] == 0 and run["episodes_finished"] == K
    assert counters.tokens_admitted > tpm  # the bucket alone could not serve the run
    # Held back before the server would refuse, however late each request reaches it: no 429.
    assert counters.refused == 0
    assert run["llm"]["rate_limited"] == counters.refused
    assert run["llm"]["rate_limit_wait_s"] > 0


def test_tpm_paces_a_server_that_sends_no_headers_loosely_at_the_rate(tmp_path, tpm):
    limits = ProviderLimits(tpm=tpm, headers=False)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        summary = _run(srv.base_url, tmp_path / "run", *LIMITED_RUN, "--tpm", str(tpm))
    counters = limits.counters
    assert summary["run"]["api_errors"] == 0 and counters.refused == 0
    # The one real-time bound: not much slower than the limit allows (the first minute's bucket is free).
    assert counters.first_admitted_at is not None and counters.last_admitted_at is not None
    bound_s = (counters.tokens_admitted - tpm) / (tpm / 60)
    assert counters.last_admitted_at - counters.first_admitted_at <= 1.2 * bound_s + 1.0


def test_429s_with_only_retry_after_end_no_episode(tmp_path, tpm):
    limits = ProviderLimits(tpm=tpm, headers=False)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        # The usual retry budget would not outlast these waits: 429s must not spend it.
        printed: list[str] = []
        summary = _run(srv.base_url, tmp_path / "run", *LIMITED_RUN, "--max-attempts", "2", printed=printed)
    run = summary["run"]
    assert run["api_errors"] == 0 and run["episodes_finished"] == K
    assert limits.counters.refused > 0 and run["llm"]["rate_limited"] == limits.counters.refused
    (note,) = [line for line in printed if line.startswith("rate limits: ")]
    refused = limits.counters.refused
    said = "1 answer was 429" if refused == 1 else f"{refused} answers were 429"
    assert note.startswith(f"rate limits: {said} ("), note


def test_a_quota_error_stops_the_run_in_one_line_and_the_same_command_resumes(tmp_path):
    limits = ProviderLimits(quota_exhausted=True)
    env = cli_env(**FAST_BACKOFF)
    run_dir = tmp_path / "run"
    args = _args("", run_dir, "--limit", str(K), "--max-steps", "3")
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        args[args.index("--base-url") + 1] = srv.base_url
        refused = run_cli(args, env, tmp_path)
        assert srv.request_count == 1  # one request, not one per episode in flight
        # Credit added: the same command runs the whole selection.
        limits.quota_exhausted = False
        resumed = run_cli(args, env, tmp_path)
    assert refused.returncode == 1
    (line,) = stderr_lines(refused)
    assert "insufficient_quota" in line and "the same command" in line, line
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((run_dir / "summary.json").read_text())["run"]["episodes_finished"] == K


def test_a_quota_mid_run_keeps_the_finished_episodes(tmp_path):
    limits = ProviderLimits()
    model = HashedModel()
    answered = {"n": 0}

    def responder(request):
        answered["n"] += 1
        if answered["n"] == 12:  # the account runs dry partway through the run
            limits.quota_exhausted = True
        return model(request)

    env = cli_env(**FAST_BACKOFF)
    run_dir = tmp_path / "run"
    with ScriptedChatServer(responder, limits=limits) as srv:
        args = _args(srv.base_url, run_dir, "--limit", str(2 * K), "--max-steps", "3")
        stopped = run_cli(args, env, tmp_path)
        limits.quota_exhausted = False
        resumed = run_cli(args, env, tmp_path)
    assert stopped.returncode == 1
    (line,) = stderr_lines(stopped)
    assert "insufficient_quota" in line and "finished episodes are saved" in line, line
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed: " in resumed.stderr
    summary = json.loads((run_dir / "summary.json").read_text())["run"]
    assert summary["episodes_finished"] == 2 * K and summary["api_errors"] == 0


def _in_flight_at_arrivals(requests: list[RecordedRequest]) -> list[int]:
    """For each request (in arrival order), how many requests the server was handling once it arrived."""
    return [sum(1 for o in requests if o.received_at <= r.received_at < o.finished_at) for r in requests]


class TracedLimiter(RateLimiter):
    """The run's limiter, noting the concurrency it allows each time a request asks for a permit."""

    traces: list[list[int]] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.trace: list[int] = []
        TracedLimiter.traces.append(self.trace)

    def permit(self, estimated_tokens: int = 0):
        self.trace.append(self.concurrency_limit)
        return super().permit(estimated_tokens)


def test_429s_halve_concurrency_which_then_recovers(tmp_path, monkeypatch):
    first_429, burst = 60, 12
    plan = FaultPlan(script=(None,) * first_429 + ("429",) * burst, retry_after_s=0.1)
    monkeypatch.setattr(connect, "RateLimiter", TracedLimiter)
    TracedLimiter.traces.clear()
    # A latency far above the client's own time per call, even on a loaded machine, so that the
    # concurrency the server sees is the limiter's and not how fast this machine builds prompts.
    with ScriptedChatServer(HashedModel(), latency_s=0.25, faults=plan) as srv:
        summary = _run(srv.base_url, tmp_path / "run", "--max-steps", "8")
        requests = _by_arrival(srv.requests)
    (trace,) = TracedLimiter.traces
    assert len(trace) == len(requests) == summary["run"]["llm"]["http_calls"]
    limited = [r for r in sorted(requests, key=lambda r: r.index) if r.status == 429]
    assert len(limited) == burst and summary["run"]["llm"]["rate_limited"] == burst
    assert summary["run"]["api_errors"] == 0 and summary["run"]["retries"] == burst
    # The limiter: full concurrency, cut by the wave of 429s, then won back one slot at a time.
    assert trace[:first_429] == [K] * first_429
    low = trace.index(min(trace))
    assert min(trace) <= K // 2 and low >= first_429
    assert trace[-1] == K
    climb = trace[low : trace.index(K, low)]
    assert climb == sorted(climb) and len(set(climb)) >= 3
    # The server saw it: K requests at once before, at most K/2 right after, well above that
    # later (not always K: once episodes drift apart, prompt building between calls takes turns).
    in_flight = _in_flight_at_arrivals(requests)
    position = {r.index: k for k, r in enumerate(requests)}
    last = position[limited[-1].index]
    assert max(in_flight[: position[limited[0].index]]) == K
    assert max(in_flight[last + 1 : last + 9]) <= K // 2
    assert max(in_flight[last + 9 :]) >= 3 * K // 4
    # Each 429 was retried (the same body again) no sooner than its Retry-After of 0.1 s.
    for r in limited:
        retry = next(o for o in requests if o.received_at > r.finished_at and o.body == r.body)
        assert retry.received_at - r.finished_at >= 0.1


def test_a_run_reports_when_a_limit_holds_requests_back(tmp_path, tpm):
    heard: list[float] = []
    limits = ProviderLimits(tpm=tpm)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        config = RunConfig(
            agent=AgentConfig(llm="openai:any", max_tokens=400),
            client=ClientConfig(base_url=srv.base_url, cache_mode=CacheMode.OFF),
            limit=K,
            max_steps=3,
            max_concurrency=K,
            out=tmp_path / "run",
        )
        execute_run(config, on_hold=heard.append)
    # What the progress bar shows: a hold of a second or more when it starts, 0 once requests flow.
    assert any(wait >= 1.0 for wait in heard) and heard[-1] == 0.0


def test_past_rate_limit_wait_the_run_stops_in_one_line(tmp_path):
    plan = FaultPlan(script=(None,) * 10 + ("429",), retry_after_s=30.0)
    with ScriptedChatServer(HashedModel(), faults=plan) as srv:
        args = _args(srv.base_url, tmp_path / "run", "--limit", str(K), "--max-steps", "3")
        stopped = run_cli([*args, "--rate-limit-wait", "20"], cli_env(**FAST_BACKOFF), tmp_path)
        assert srv.request_count <= 10 + K  # no request after the 429 but those already in flight
    assert stopped.returncode == 1
    (line,) = stderr_lines(stopped)
    assert "429" in line and "--rate-limit-wait" in line and "30 s" in line, line


# A headerless limit that binds nearly from the start: a bucket of one second's worth, and a rate
# that makes the run's tokens take about PACED_RUN_S, so most requests go at the learnt pace.
PACED_RUN = ("--limit", str(K), "--max-steps", "6", "--max-tokens", "400")
PACED_RUN_S = 5.0


def test_without_headers_the_learnt_pace_keeps_429s_rare_and_loses_nothing(tmp_path):
    unlimited = ProviderLimits(tpm=10**9)
    with ScriptedChatServer(HashedModel(), limits=unlimited) as srv:
        _run(srv.base_url, tmp_path / "calibrate", *PACED_RUN)
    rate = unlimited.counters.tokens_admitted / PACED_RUN_S
    limits = ProviderLimits(tpm=math.ceil(rate * 60), headers=False, burst_s=1.0)
    with ScriptedChatServer(HashedModel(), limits=limits) as srv:
        summary = _run(srv.base_url, tmp_path / "run", *PACED_RUN)
    run, counters = summary["run"], limits.counters
    assert run["api_errors"] == 0 and run["episodes_finished"] == K
    assert counters.tokens_admitted == unlimited.counters.tokens_admitted
    # The first wave is every request in flight when the first 429 came. Halving concurrency
    # alone had 20 and 23 of 65 and 68 requests refused here (12 and 15 beyond that wave); the
    # pace learnt between the first 429s holds them back instead (7 to 9 refused in all).
    requests = counters.admitted + counters.refused
    assert counters.refused - K <= 0.1 * requests, (counters.refused, requests)
    assert run["llm"]["rate_limited"] == counters.refused
