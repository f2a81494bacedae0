"""--rpm and --tpm hold over real runs, and 429s make concurrency back off, then recover.

The limits are measured where they matter, at the server: arrival times and the tokens it
counted for each request. Runs go through the CLI in-process against a loopback server.
"""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.llm import RateLimiter, connect
from mapgpt_cli.testing import FaultPlan, RecordedRequest, ScriptedChatServer
from tests.reliability._support import FAST_BACKOFF, HashedModel

# Arrival times carry loopback and scheduling jitter the limiter cannot see.
JITTER_S = 0.03
K = 8


def _run(base_url: str, out: Path, *extra: str) -> dict:
    env = {"OPENAI_API_KEY": "", "OPENAI_BASE_URL": "", **FAST_BACKOFF}
    result = CliRunner().invoke(
        app,
        [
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
        ],
        env=env,
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text())


def _by_arrival(requests: list[RecordedRequest]) -> list[RecordedRequest]:
    return sorted(requests, key=lambda r: r.received_at)


def test_rpm_spaces_requests_evenly(tmp_path):
    rpm = 600  # one request every 0.1 s
    with ScriptedChatServer(HashedModel()) as srv:
        summary = _run(srv.base_url, tmp_path / "run", "--rpm", str(rpm), "--limit", str(K), "--max-steps", "3")
        times = [r.received_at for r in _by_arrival(srv.requests)]
    gap_s = 60.0 / rpm
    assert len(times) == summary["run"]["llm"]["http_calls"] >= 2 * K
    # Without the limit the K episodes would send their first requests in the same instant.
    for i in range(1, len(times)):
        assert times[i] - times[0] >= i * gap_s - JITTER_S, i
        assert times[i] - times[i - 1] >= gap_s - JITTER_S, i
    # ...and the limiter does not hold back more than it must.
    assert times[-1] - times[0] < (len(times) - 1) * gap_s + 0.5


def test_tpm_books_tokens_against_the_minute(tmp_path):
    with ScriptedChatServer(HashedModel()) as srv:
        # Calibrate: the tokens one request costs at this server, then allow about 6 of them per second.
        _run(srv.base_url, tmp_path / "probe", "--limit", "1", "--max-steps", "1")
        per_request = srv.requests[0].prompt_tokens + srv.requests[0].completion_tokens
        tpm = per_request * 6 * 60
        before = srv.request_count
        _run(
            srv.base_url,
            tmp_path / "run",
            "--tpm",
            str(tpm),
            "--max-tokens",
            "200",
            "--limit",
            str(K),
            "--max-steps",
            "2",
        )
        requests = _by_arrival(srv.requests[before:])
    assert len(requests) >= K + 2
    tokens = [r.prompt_tokens + r.completion_tokens for r in requests]
    seconds_per_token = 60.0 / tpm
    # Between any two arrivals, the tokens of the requests in between fit the rate.
    for i in range(len(requests)):
        for j in range(i + 1, len(requests)):
            spent = sum(tokens[i:j]) * seconds_per_token
            assert requests[j].received_at - requests[i].received_at >= spent - JITTER_S, (i, j)
    total_s = requests[-1].received_at - requests[0].received_at
    assert total_s < sum(tokens) * seconds_per_token * 2.5 + 0.5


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
    with ScriptedChatServer(HashedModel(), latency_s=0.04, faults=plan) as srv:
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
