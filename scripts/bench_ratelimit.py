"""How close `mapgpt run` comes to a provider's rate limit without a 429 costing any episode.

Runs R2R val_unseen episodes (from $MAPGPT_DATA or --data-dir) through MapGPT in text mode
(`--observations text --objects annotations`, `--cache off`, `--max-connections 16`) against a
loopback scripted server in its own process that enforces a tokens-per-minute limit the way
OpenAI does (testing/limits.ProviderLimits: a minute's token bucket, a request costs its prompt
characters / 4 plus max_tokens, 429 with Retry-After and retry-after-ms, x-ratelimit-* headers).
Three setups: the limit's headers only (no --tpm), headers plus `--tpm` at the limit, and a
headerless server whose 429s carry only Retry-After. Each prints the episodes that ended with an
API error, the share of requests answered 429, and wall time / limit-bound time, where the
limit-bound time is the tokens served beyond the first minute's bucket divided by the rate.

Usage: python scripts/bench_ratelimit.py [--episodes 30] [--tpm 60000] [--latency 0.5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from mapgpt_cli.config import AgentConfig, CacheMode, ClientConfig, Dataset, RunConfig
from mapgpt_cli.runs.execute import execute_run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_concurrency import hashed_choice_responder  # noqa: E402 - the other benchmark's policy, reused

MODEL = "openai:bench"
SERVER_READY = "serving "
K = 16


def serve(tpm: int, latency_s: float, headers: bool) -> int:
    """Serve until stdin closes; answer a 'stats' line with the limit's counters."""
    from mapgpt_cli.testing import ProviderLimits, ScriptedChatServer

    limits = ProviderLimits(tpm=tpm, headers=headers)
    server = ScriptedChatServer(hashed_choice_responder, latency_s=latency_s, limits=limits).start()
    print(f"{SERVER_READY}{server.base_url}", flush=True)
    try:
        for line in sys.stdin:
            if line.strip() == "stats":
                print(json.dumps(asdict(limits.counters)), flush=True)
    finally:
        server.stop()
    return 0


class ServerProcess:
    """The limited server in a child process (it never competes with the client for the GIL)."""

    def __init__(self, tpm: int, latency_s: float, headers: bool) -> None:
        args = [sys.executable, __file__, "--serve", "--tpm", str(tpm), "--latency", str(latency_s)]
        if not headers:
            args.append("--no-headers")
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()
        if not line.startswith(SERVER_READY):
            self.close()
            raise SystemExit(f"error: the limited server did not start (it said {line!r})")
        self.base_url = line[len(SERVER_READY) :].strip()

    def stats(self) -> dict[str, float]:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write("stats\n")
        self._proc.stdin.flush()
        return dict(json.loads(self._proc.stdout.readline()))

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


@dataclass(frozen=True)
class BenchRow:
    setup: str
    episodes: int
    api_error_episodes: int
    requests: int  # answered and refused
    refused: int
    tokens_served: int
    wall_s: float
    limit_bound_s: float
    waited_s: float  # seconds the client held requests back

    @property
    def share_429(self) -> float:
        return self.refused / self.requests if self.requests else 0.0

    @property
    def ratio(self) -> float:
        return self.wall_s / self.limit_bound_s if self.limit_bound_s > 0 else float("nan")


def bench_one(
    setup: str, *, tpm: int, flag_tpm: bool, headers: bool, latency_s: float, data_dir: Path, episodes: int, work: Path
) -> BenchRow:
    with ServerProcess(tpm, latency_s, headers) as server:
        config = RunConfig(
            agent=AgentConfig(llm=MODEL, observations="text", objects="annotations"),  # type: ignore[arg-type]
            client=ClientConfig(base_url=server.base_url, cache_mode=CacheMode.OFF, tpm=tpm if flag_tpm else None),
            dataset=Dataset.R2R,
            split="val_unseen",
            data_dir=data_dir,
            limit=episodes,
            out=work / setup.replace(" ", "-"),
            max_concurrency=K,
        )
        started: list[float] = []
        result = execute_run(config, on_start=lambda progress, run_dir: started.append(time.perf_counter()))
        wall_s = time.perf_counter() - started[0]
        stats = server.stats()
    run = result.summary["run"]
    tokens = int(stats["tokens_admitted"])
    return BenchRow(
        setup=setup,
        episodes=run["episodes_finished"],
        api_error_episodes=run["api_errors"],
        requests=int(stats["admitted"] + stats["refused"]),
        refused=int(stats["refused"]),
        tokens_served=tokens,
        wall_s=wall_s,
        limit_bound_s=max(0.0, (tokens - tpm) / (tpm / 60.0)),
        waited_s=float(run["llm"].get("rate_limit_wait_s", 0.0)),
    )


def print_table(rows: list[BenchRow]) -> None:
    header = (
        f"{'setup':<24} {'episodes':>8} {'API errors':>10} {'requests':>8} {'429s':>5} {'429 share':>9} "
        f"{'tokens':>8} {'wall s':>7} {'bound s':>7} {'ratio':>6} {'held s':>7}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r.setup:<24} {r.episodes:>8} {r.api_error_episodes:>10} {r.requests:>8} {r.refused:>5} "
            f"{100 * r.share_429:>8.1f}% {r.tokens_served:>8} {r.wall_s:>7.1f} {r.limit_bound_s:>7.1f} "
            f"{r.ratio:>6.2f} {r.waited_s:>7.1f}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30, help="val_unseen episodes per run (default 30)")
    parser.add_argument("--tpm", type=int, default=60_000, help="the server's tokens-per-minute limit (default 60000)")
    parser.add_argument("--latency", type=float, default=0.5, help="server seconds per answer (default 0.5)")
    parser.add_argument("--setups", default="headers,headers+tpm,headerless", help="which setups to run")
    parser.add_argument("--data-dir", type=Path, default=None, help="real data folder (default: $MAPGPT_DATA)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--no-headers", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        return serve(args.tpm, args.latency, headers=not args.no_headers)
    if args.episodes < 1 or args.tpm < 1 or args.latency < 0:
        parser.error("--episodes and --tpm must be positive, --latency 0 or more")
    data_dir = args.data_dir or (Path(os.environ["MAPGPT_DATA"]) if os.environ.get("MAPGPT_DATA") else None)
    if data_dir is None:
        parser.error("needs the real data: --data-dir or $MAPGPT_DATA")
    setups = {
        "headers": {"flag_tpm": False, "headers": True},
        "headers+tpm": {"flag_tpm": True, "headers": True},
        "headerless": {"flag_tpm": False, "headers": False},
    }
    chosen = [s.strip() for s in args.setups.split(",") if s.strip()]
    unknown = [s for s in chosen if s not in setups]
    if unknown:
        parser.error(f"unknown setups {unknown}; choose from {', '.join(setups)}")
    print(
        f"R2R val_unseen ({data_dir}), {args.episodes} episodes, text mode, --max-connections {K}, "
        f"a {args.tpm:,}-TPM server answering in {args.latency:g} s, cache off"
    )
    rows = []
    with tempfile.TemporaryDirectory(prefix="mapgpt-bench-ratelimit-") as tmp:
        for name in chosen:
            label = f"{name} (--tpm {args.tpm})" if setups[name]["flag_tpm"] else name
            rows.append(
                bench_one(
                    label,
                    tpm=args.tpm,
                    latency_s=args.latency,
                    data_dir=data_dir,
                    episodes=args.episodes,
                    work=Path(tmp),
                    **setups[name],
                )
            )
            print(f"  {label}: {rows[-1].wall_s:.1f} s", flush=True)
    print()
    print_table(rows)
    if args.json is not None:
        args.json.write_text(
            json.dumps([asdict(r) | {"share_429": r.share_429, "ratio": r.ratio} for r in rows], indent=2) + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
