"""Score the heuristic agent against the random baseline on a split (default: the full val_unseen).

Runs every episode through the shared episode loop in one process (asyncio.gather per scan),
scores it with the official metrics and prints SR / OSR / SPL / NE / TL / steps per agent.
Usage: python scripts/eval_heuristic.py [--data-dir DIR] [--dataset r2r|reverie] [--split S]
       [--limit N] [--max-steps 15] [--agents heuristic,random] [--json OUT]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.baselines import RandomAgent
from mapgpt_cli.agent.heuristic import heuristic_agent
from mapgpt_cli.agent.loop import EpisodeRun, run_episode
from mapgpt_cli.data.episodes import Episode, load_episodes
from mapgpt_cli.eval.metrics import EpisodeMetrics, score_episode
from mapgpt_cli.eval.summary import summarize
from mapgpt_cli.sim.scan import load_scan

REPO = Path(__file__).resolve().parents[1]


def default_data_dir() -> Path:
    shared = Path(os.environ.get("MAPGPT_SHARED", REPO.parent / "shared"))
    return Path(os.environ.get("MAPGPT_DATA", shared / "data"))


def make_agent(name: str, data_dir: Path, dataset: str) -> Agent:
    if name == "heuristic":
        return heuristic_agent(data_dir, dataset)
    if name == "random":
        return RandomAgent(seed=0)
    raise SystemExit(f"unknown agent {name!r}; choose heuristic or random")


async def run_all(
    agent: Agent, episodes: Sequence[Episode], data_dir: Path, max_steps: int
) -> list[tuple[EpisodeRun, EpisodeMetrics]]:
    """Every episode through the loop, one scan at a time (its episodes gathered), each scored."""
    by_scan: dict[str, list[Episode]] = defaultdict(list)
    for episode in episodes:
        by_scan[episode.scan].append(episode)
    out: list[tuple[EpisodeRun, EpisodeMetrics]] = []
    for scan_id in sorted(by_scan):
        scan = load_scan(data_dir, scan_id)
        runs = await asyncio.gather(*(run_episode(agent, e, scan, max_steps=max_steps) for e in by_scan[scan_id]))
        out.extend((run, score_episode(scan, run.episode, run.viewpoints)) for run in runs)
    return out


def evaluate(name: str, data_dir: Path, dataset: str, episodes: Sequence[Episode], max_steps: int) -> dict[str, Any]:
    started = time.perf_counter()
    results = asyncio.run(run_all(make_agent(name, data_dir, dataset), episodes, data_dir, max_steps))
    summary = summarize([m for _, m in results])
    summary["fallback_episodes"] = sum(1 for run, _ in results if run.status != "ok")
    summary["seconds"] = time.perf_counter() - started
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=default_data_dir())
    parser.add_argument("--dataset", default="r2r", choices=("r2r", "reverie", "reverie-v2"))
    parser.add_argument("--split", default="val_unseen")
    parser.add_argument("--limit", type=int, default=None, help="first N episodes only")
    parser.add_argument("--max-steps", type=int, default=15)
    parser.add_argument("--agents", default="heuristic,random")
    parser.add_argument("--json", type=Path, default=None, help="write the summaries here")
    args = parser.parse_args()

    episodes = load_episodes(args.data_dir, args.dataset, args.split)
    if args.limit is not None:
        episodes = episodes[: args.limit]
    summaries = {}
    print(f"{args.dataset} {args.split}: {len(episodes)} episodes, max {args.max_steps} steps")
    print(f"{'agent':<10} {'SR':>6} {'OSR':>6} {'SPL':>6} {'NE':>6} {'TL':>6} {'steps':>6} {'fallback':>8} {'s':>6}")
    for name in args.agents.split(","):
        s = evaluate(name, args.data_dir, args.dataset, episodes, args.max_steps)
        summaries[name] = s
        print(
            f"{name:<10} {s['sr']:6.2f} {s['osr']:6.2f} {s['spl']:6.2f} {s['ne']:6.2f} {s['tl']:6.2f} "
            f"{s['steps']:6.2f} {s['fallback_episodes']:8d} {s['seconds']:6.1f}"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(summaries, indent=2) + "\n")


if __name__ == "__main__":
    main()
