"""How long `mapgpt run --dry-run` takes, against the obvious way to learn a run's token bill.

The obvious way is to run the episodes against a zero-latency loopback server that counts
tokens (what the estimate is tested against). The dry run builds the same prompts offline
along three walks instead. Both are timed in CPU seconds of this process plus wall seconds,
over the same episodes; then the dry run alone over the 216-episode 72scenes GPT-4o setting.

    python scripts/bench_estimate.py --data-dir ../shared/data --episodes 30
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from mapgpt_cli.config import RunConfig
from mapgpt_cli.llm.tokens import count_text_tokens
from mapgpt_cli.runs.dry_run import estimate_run
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.testing.scripted_server import ScriptedChatServer
from mapgpt_cli.testing.token_usage import TokenUsage


def timed(label: str, fn):  # type: ignore[no-untyped-def]
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"{label:<52} {wall:8.2f} s wall {cpu:8.2f} s cpu")
    return result, wall, cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=Path(os.environ.get("MAPGPT_DATA", "../shared/data")))
    parser.add_argument("--episodes", type=int, default=30)
    args = parser.parse_args(argv)
    count_text_tokens("warm up")  # the tokenizer tables load once (about 1.5 s), for both sides alike
    flags = {
        "llm": "openai:scripted-gpt",
        "observations": "text",
        "cache_mode": "off",
        "split": "val_unseen",
        "data_dir": args.data_dir,
        "limit": args.episodes,
    }
    with tempfile.TemporaryDirectory() as tmp, ScriptedChatServer(usage=TokenUsage()) as server:
        served = RunConfig.from_flags({**flags, "base_url": server.base_url, "out": Path(tmp) / "run"})
        _, run_wall, run_cpu = timed(f"loopback run, {args.episodes} val_unseen episodes", lambda: execute_run(served))
        dry = RunConfig.from_flags(flags)
        _, dry_wall, dry_cpu = timed(f"dry run, the same {args.episodes} episodes", lambda: estimate_run(dry))
    print(f"dry run / loopback run: {dry_wall / run_wall:.2f}x wall, {dry_cpu / max(run_cpu, 1e-9):.2f}x cpu")
    big = RunConfig.from_flags({"llm": "gpt-4o", "split": "72scenes", "data_dir": args.data_dir})
    estimate, _, _ = timed("dry run, 72scenes gpt-4o (216 episodes, images by rule)", lambda: estimate_run(big))
    print(
        f"  expected ${estimate.cost_usd.expected:.2f} (low ${estimate.cost_usd.low:.2f}, high ${estimate.cost_usd.high:.2f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
