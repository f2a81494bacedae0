"""`mapgpt run` as an importable function: resolve data and episodes, build the agent, run, summarise."""

from __future__ import annotations

import asyncio
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from mapgpt_cli.agent.factory import AgentHandle, AgentOptions, build_agent
from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED, load_episodes, select_episodes
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.summary import summarize_lines
from mapgpt_cli.runs.manifest import build_manifest, config_digest, data_checksums, now_iso
from mapgpt_cli.runs.runner import RunProgress, run_episodes
from mapgpt_cli.runs.store import RunStore, load_run

SUBSET_SOURCES = {"72scenes": ["train", "val_unseen"], "val_unseen_500": ["val_unseen"]}


@dataclass(frozen=True)
class RunOptions:
    """Everything `mapgpt run` takes. `agent` holds what defines the agent's behaviour."""

    agent: AgentOptions = field(default_factory=AgentOptions)
    dataset: str = "r2r"
    split: str = "demo"
    data_dir: Path | None = None
    subset_seed: int = DEFAULT_SUBSET_SEED
    limit: int | None = None
    episode_ids: tuple[str, ...] = ()
    out: Path | None = None
    max_concurrency: int = 8
    max_steps: int = 15
    cost_limit_usd: float | None = None
    retry_failed: bool = False


@dataclass
class RunResult:
    run_dir: Path
    progress: RunProgress
    summary: dict[str, Any]
    retried: int = 0


def run_config(options: RunOptions) -> dict[str, Any]:
    """The part of the options a resumed run must repeat exactly (never a key, never a selection)."""
    return {
        "dataset": options.dataset,
        "split": options.split,
        "subset_seed": options.subset_seed,
        "max_steps": options.max_steps,
        **options.agent.identity(),
    }


def default_run_dir(options: RunOptions, config: dict[str, Any]) -> Path:
    agent = re.sub(r"[^A-Za-z0-9_.-]+", "-", options.agent.llm)
    return Path("runs") / f"{options.dataset}-{options.split}-{agent}-{config_digest(config)}"


def _validate(options: RunOptions) -> None:
    if options.max_concurrency <= 0:
        raise ConfigError(f"--max-connections must be at least 1, got {options.max_concurrency}")
    if options.max_steps <= 0:
        raise ConfigError(f"--max-steps must be at least 1, got {options.max_steps}")
    if options.cost_limit_usd is not None and options.cost_limit_usd <= 0:
        raise ConfigError(f"--cost-limit must be a positive number of US dollars, got {options.cost_limit_usd}")


FAILED_STATUSES = ("api_error", "parse_fallback")


def execute_run(options: RunOptions, on_episode: Callable[[dict[str, Any], RunProgress], None] | None = None,
                on_start: Callable[[RunProgress, Path], None] | None = None) -> RunResult:
    """Run (or resume) an evaluation and write its run directory."""
    _validate(options)
    data_dir = resolve_data_dir(options.data_dir, split=options.split)
    episodes = load_episodes(data_dir, options.dataset, options.split, seed=options.subset_seed)
    episodes = select_episodes(episodes, list(options.episode_ids) or None, options.limit)
    config = run_config(options)
    run_dir = options.out or default_run_dir(options, config)
    splits = SUBSET_SOURCES.get(options.split, [options.split])
    manifest = build_manifest(
        config,
        selection={"limit": options.limit, "episodes": list(options.episode_ids), "count": len(episodes)},
        data_dir=data_dir,
        data_files=data_checksums(data_dir, options.dataset, splits, episodes),
    )
    store = RunStore.open(run_dir, manifest)
    retried = 0
    if options.retry_failed:
        failed = {iid for iid, line in store.finished.items() if line.get("status") in FAILED_STATUSES}
        store.rewrite_without(failed)
        retried = len(failed)
    handle = build_agent(options.agent, data_dir=data_dir, dataset=options.dataset, max_concurrency=options.max_concurrency)
    try:
        progress = RunProgress(total=len(episodes))
        if on_start is not None:
            on_start(progress, run_dir)
        outcome = asyncio.run(
            _run(handle, episodes, store, data_dir, options, on_episode)
        )
    finally:
        store.close()
    lines = [store.finished[ep.instr_id] for ep in episodes if ep.instr_id in store.finished]
    summary = summarize_lines(lines)
    summary["run"] = {
        "episodes_requested": len(episodes),
        "episodes_finished": len(lines),
        "stopped_by_cost_limit": outcome.progress.stopped_by_cost_limit,
        "api_errors": outcome.progress.api_errors,
        "parse_fallbacks": outcome.progress.parse_fallbacks,
        "retries": sum(line.get("retries", 0) for line in lines),
        "prompt_tokens": outcome.progress.prompt_tokens,
        "completion_tokens": outcome.progress.completion_tokens,
        "cost_usd": outcome.progress.cost_usd,
        **handle.stats(),
    }
    store.finish(summary, now_iso())
    return RunResult(run_dir=run_dir, progress=outcome.progress, summary=summary, retried=retried)


async def _run(handle: AgentHandle, episodes, store, data_dir, options: RunOptions, on_episode):
    try:
        return await run_episodes(
            handle.agent,
            episodes,
            store,
            data_dir=data_dir,
            max_concurrency=options.max_concurrency,
            max_steps=options.max_steps,
            cost_limit_usd=options.cost_limit_usd,
            reverie_spl=options.agent.reverie_spl,
            on_episode=on_episode,
        )
    finally:
        if handle.aclose is not None:
            await handle.aclose()


def read_run_options(run_dir: Path) -> dict[str, Any]:
    """The configuration stored in a run directory (for `--retry-failed RUN`)."""
    return load_run(run_dir).manifest.get("config", {})
