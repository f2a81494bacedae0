"""How close `mapgpt run` comes to ideal concurrency against a model server with a fixed latency.

Runs the same episodes (R2R val_unseen from $MAPGPT_DATA or --data-dir; else the 60 demo
episodes) through MapGPT at each K of --k, `--cache off`, against a loopback scripted Chat
Completions server in its own process that waits --latency seconds per request and picks an
option by hashing the prompt (so every K sees the very same calls). Per K it prints the wall
time of the episode loop next to the ideal max(critical path, calls x latency / K), where the
critical path is the longest episode's calls x latency, plus the server's peak in-flight count.
Each K also runs once at zero latency: that wall time is the client's own floor (building
prompts, parsing, HTTP), which no amount of concurrency can hide.

Usage: python scripts/bench_concurrency.py [--episodes 200] [--latency 0.05] [--k 1,32] [--json OUT]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.config import AgentConfig, CacheMode, ClientConfig, Dataset, RunConfig
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.runs.store import load_run

MODEL = "openai:bench"
SERVER_READY = "serving "


# -- the server side (runs in a child process, so it never competes with the client for the GIL)


def hashed_choice_responder(request: dict[str, Any]) -> str:
    """Pick an action option by the sha256 of the prompt; GPT-style text reply."""
    from mapgpt_cli.testing import parse_action_options

    def text(content: Any) -> str:
        if isinstance(content, str):
            return content
        return "\n".join(p.get("text", "") for p in content or [] if isinstance(p, dict) and p.get("type") == "text")

    messages = [m for m in request.get("messages", []) if isinstance(m, dict)]
    prompt = "\n".join(text(m.get("content")) for m in messages)
    options = parse_action_options("\n".join(text(m.get("content")) for m in messages if m.get("role") == "user"))
    label = options[int(hashlib.sha256(prompt.encode()).hexdigest(), 16) % len(options)][0] if options else "A"
    return f"Thought: Option {label} looks right.\nNew Planning: Keep following the instruction.\nAction: {label}"


def serve(latency_s: float, nodelay: bool) -> int:
    """Serve until stdin closes; answer a 'stats' line with the request count and peak in-flight."""
    from mapgpt_cli.testing import http_server, scripted_server

    if nodelay:
        # The stdlib handler writes headers and body in two sends; with Nagle on, the body waits
        # for the client's delayed ACK (about 40 ms on Linux) on every keep-alive request.
        http_server._Handler.disable_nagle_algorithm = True
    server = scripted_server.ScriptedChatServer(hashed_choice_responder, latency_s=latency_s).start()
    print(f"{SERVER_READY}{server.base_url}", flush=True)
    try:
        for line in sys.stdin:
            if line.strip() == "stats":
                print(json.dumps({"requests": server.request_count, "max_in_flight": server.max_in_flight}), flush=True)
    finally:
        server.stop()
    return 0


class ServerProcess:
    """The scripted server in a child process: `with ServerProcess(latency) as srv: srv.base_url`."""

    def __init__(self, latency_s: float, nodelay: bool) -> None:
        args = [sys.executable, __file__, "--serve", "--latency", str(latency_s)]
        if not nodelay:
            args.append("--keep-nagle")
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()
        if not line.startswith(SERVER_READY):
            self.close()
            raise SystemExit(f"error: the scripted server did not start (it said {line!r})")
        self.base_url = line[len(SERVER_READY) :].strip()

    def stats(self) -> dict[str, int]:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write("stats\n")
        self._proc.stdin.flush()
        return json.loads(self._proc.stdout.readline())

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- the client side ------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchRow:
    k: int
    latency_s: float
    episodes: int
    calls: int
    longest_episode_calls: int
    wall_s: float
    ideal_s: float
    max_in_flight: int

    @property
    def efficiency(self) -> float:
        """ideal / wall: 1.0 is perfect overlap of the server's waiting."""
        return self.ideal_s / self.wall_s if self.wall_s > 0 else 0.0


def ideal_wall_s(calls_per_episode: list[int], latency_s: float, k: int) -> float:
    """The wall time with free clients: the longest episode, or all calls spread over K slots."""
    critical = max(calls_per_episode, default=0) * latency_s
    return max(critical, sum(calls_per_episode) * latency_s / k)


def bench_one(
    k: int, latency_s: float, *, split: str, data_dir: Path | None, episodes: int | None, work: Path, nodelay: bool
) -> BenchRow:
    out = work / f"k{k}-lat{latency_s:g}"
    with ServerProcess(latency_s, nodelay) as server:
        options = RunConfig(
            agent=AgentConfig(llm=MODEL),
            client=ClientConfig(base_url=server.base_url, cache_mode=CacheMode.OFF),
            dataset=Dataset.R2R,
            split=split,
            data_dir=data_dir,
            limit=episodes,
            out=out,
            max_concurrency=k,
        )
        started: list[float] = []
        result = execute_run(options, on_start=lambda progress, run_dir: started.append(time.perf_counter()))
        wall_s = time.perf_counter() - started[0]
        stats = server.stats()
    lines = load_run(out).episodes
    calls = [len(line["steps"]) for line in lines]
    if result.summary["run"]["api_errors"] or sum(calls) != stats["requests"]:
        raise SystemExit(
            f"error: K={k}: {result.summary['run']['api_errors']} API errors, "
            f"{sum(calls)} steps but {stats['requests']} requests; the benchmark is not clean"
        )
    return BenchRow(
        k=k,
        latency_s=latency_s,
        episodes=len(lines),
        calls=sum(calls),
        longest_episode_calls=max(calls),
        wall_s=wall_s,
        ideal_s=ideal_wall_s(calls, latency_s, k),
        max_in_flight=stats["max_in_flight"],
    )


def print_table(rows: list[BenchRow]) -> None:
    floors = {r.k: r.wall_s for r in rows if r.latency_s == 0}
    header = (
        f"{'K':>3} {'latency':>8} {'episodes':>8} {'calls':>6} {'longest':>7} {'wall s':>8} {'ideal s':>8} "
        f"{'ideal/wall':>10} {'client floor s':>14} {'peak in flight':>14}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        if r.latency_s == 0:
            continue
        floor = floors.get(r.k)
        floor_text = f"{floor:>14.2f}" if floor is not None else f"{'-':>14}"
        print(
            f"{r.k:>3} {r.latency_s * 1000:>6.0f}ms {r.episodes:>8} {r.calls:>6} {r.longest_episode_calls:>7} "
            f"{r.wall_s:>8.2f} {r.ideal_s:>8.2f} {r.efficiency:>10.2f} {floor_text} {r.max_in_flight:>14}"
        )
    for r in rows:
        if r.latency_s == 0 and r.calls:
            print(f"client time per call at K={r.k} (zero latency): {1000 * r.wall_s / r.calls:.2f} ms")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="episodes per run (default 200)")
    parser.add_argument(
        "--latency", type=float, default=0.05, help="server latency per request in seconds (default 0.05)"
    )
    parser.add_argument("--k", default="1,32", help="comma-separated concurrency levels (default 1,32)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="real data folder (default: $MAPGPT_DATA; without it the demo house)",
    )
    parser.add_argument("--keep-nagle", action="store_true", help="leave the scripted server's Nagle delay in place")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        return serve(args.latency, nodelay=not args.keep_nagle)
    ks = [int(k) for k in args.k.split(",") if k.strip()]
    if not ks or min(ks) < 1 or args.latency < 0 or args.episodes < 1:
        parser.error("--k needs positive integers, --latency >= 0 and --episodes >= 1")
    data_dir = args.data_dir or (Path(os.environ["MAPGPT_DATA"]) if os.environ.get("MAPGPT_DATA") else None)
    split = "val_unseen" if data_dir is not None else "demo"
    print(
        f"R2R {split} ({data_dir or 'packaged demo house'}), {args.episodes} episodes max, "
        f"latency {args.latency * 1000:g} ms, cache off"
    )
    rows = []
    with tempfile.TemporaryDirectory(prefix="mapgpt-bench-") as tmp:
        plan = [(k, latency) for k in ks for latency in dict.fromkeys((args.latency, 0.0))]
        for k, latency in plan:
            rows.append(
                bench_one(
                    k,
                    latency,
                    split=split,
                    data_dir=data_dir,
                    episodes=args.episodes,
                    work=Path(tmp),
                    nodelay=not args.keep_nagle,
                )
            )
            print(f"  K={k:<3} latency {latency * 1000:g} ms: {rows[-1].wall_s:.2f} s", flush=True)
    print()
    print_table(rows)
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) | {"efficiency": r.efficiency} for r in rows], indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
