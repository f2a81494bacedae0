"""`mapgpt run` as an importable function: resolve data and episodes, build the agent, run, summarise."""

from __future__ import annotations

import asyncio
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.factory import AgentHandle, AgentOptions, build_agent
from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED, Episode, load_episodes, select_episodes
from mapgpt_cli.data.paths import connectivity_file, resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError, FatalLLMError
from mapgpt_cli.eval.summary import summarize_lines
from mapgpt_cli.runs.manifest import build_manifest, config_digest, data_checksums, now_iso
from mapgpt_cli.runs.runner import RunProgress, run_episodes
from mapgpt_cli.runs.store import LoadedRun, RunStore, read_manifest
from mapgpt_cli.sim.scan import load_scan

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
    run: LoadedRun  # the finished episodes of the selection, in memory, as load_run would read them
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
    options.agent.validate()
    if options.limit is not None and options.limit <= 0:
        raise ConfigError(f"--limit must be a positive number of episodes, got {options.limit}")
    if options.max_concurrency <= 0:
        raise ConfigError(f"--max-connections must be at least 1, got {options.max_concurrency}")
    if options.max_steps <= 0:
        raise ConfigError(f"--max-steps must be at least 1, got {options.max_steps}")
    if options.cost_limit_usd is not None and options.cost_limit_usd <= 0:
        raise ConfigError(f"--cost-limit must be a positive number of US dollars, got {options.cost_limit_usd}")


FAILED_STATUSES = ("api_error", "parse_fallback")


def check_episodes_in_graphs(data_dir: Path, episodes: list[Episode]) -> None:
    """Fail before a run starts when an episode names a scan or viewpoint its graph does not have."""
    for ep in episodes:
        scan = load_scan(data_dir, ep.scan)
        for role, viewpoints in (
            ("start viewpoint", (ep.start_viewpoint,)),
            ("annotated path", ep.gt_path),
            ("goal viewpoints", ep.goal_viewpoints),
        ):
            stray = next((vp for vp in viewpoints if vp not in scan), None)
            if stray is not None:
                raise DataError(
                    f"episode {ep.instr_id}: {role} {stray} is not in the graph of scan {ep.scan} "
                    f"({connectivity_file(data_dir, ep.scan)}); the annotation and connectivity files do not match"
                )


def _counters(lines: list[dict[str, Any]]) -> RunProgress:
    counted = RunProgress(total=len(lines))
    for line in lines:
        counted.add(line)
    return counted


def execute_run(
    options: RunOptions,
    on_episode: Callable[[dict[str, Any], RunProgress], None] | None = None,
    on_start: Callable[[RunProgress, Path], None] | None = None,
) -> RunResult:
    """Run (or resume) an evaluation and write its run directory.

    With `retry_failed`, the episodes that ended with an API error or a parse fallback are dropped
    and run again, asking the model afresh (as are any the run has not finished yet); every other
    line stays as it is.
    """
    _validate(options)
    data_dir = resolve_data_dir(options.data_dir, split=options.split)
    episodes = load_episodes(data_dir, options.dataset, options.split, seed=options.subset_seed)
    episodes = select_episodes(episodes, list(options.episode_ids) or None, options.limit)
    check_episodes_in_graphs(data_dir, episodes)
    config = run_config(options)
    run_dir = options.out or default_run_dir(options, config)
    splits = SUBSET_SOURCES.get(options.split, [options.split])
    manifest = build_manifest(
        config,
        selection={"limit": options.limit, "episodes": list(options.episode_ids), "count": len(episodes)},
        data_dir=data_dir,
        data_files=data_checksums(data_dir, options.dataset, splits, episodes),
    )
    agent_options = replace(options.agent, cache_refresh=True) if options.retry_failed else options.agent
    # Built before the run directory is touched, so a missing key or image folder leaves nothing behind.
    handle = build_agent(
        agent_options, data_dir=data_dir, dataset=options.dataset, max_concurrency=options.max_concurrency
    )
    manifest["model"] = handle.model  # the name sent, e.g. gpt-4o-2024-08-06 for --llm gpt-4o
    try:
        store = RunStore.open(run_dir, manifest)
    except BaseException:
        if handle.aclose is not None:
            asyncio.run(handle.aclose())
        raise
    # The store holds the run directory's lock until the summary is written.
    try:
        retried = 0
        if options.retry_failed:
            failed = {iid for iid, line in store.finished.items() if line.get("status") in FAILED_STATUSES}
            # Dropped lines are unfinished episodes now, so an interrupted retry resumes like any run.
            store.rewrite_without(failed)
            retried = sum(1 for ep in episodes if ep.instr_id in failed)
        try:
            if on_start is not None:
                on_start(RunProgress(total=len(episodes)), run_dir)
            outcome = asyncio.run(_run(handle, episodes, store, data_dir, options, on_episode))
        except FatalLLMError as exc:
            saved = sum(1 for ep in episodes if ep.instr_id in store.finished)
            if not saved:
                raise
            # Same class, one line: what failed, then where the finished work is.
            raise type(exc)(
                f"{exc} (run stopped; {saved} finished episodes are saved in {run_dir}; the same command resumes)"
            ) from None
        lines = [store.finished[ep.instr_id] for ep in episodes if ep.instr_id in store.finished]
        counted = _counters(lines)
        summary = summarize_lines(lines)
        summary["run"] = {
            "episodes_requested": len(episodes),
            "episodes_finished": len(lines),
            "stopped_by_cost_limit": outcome.progress.stopped_by_cost_limit,
            "api_errors": counted.api_errors,
            "parse_fallbacks": counted.parse_fallbacks,
            "parse_fallback_episodes": sum(1 for line in lines if line["status"] == "parse_fallback"),
            "retries": sum(line.get("retries", 0) for line in lines),
            "prompt_tokens": counted.prompt_tokens,
            "completion_tokens": counted.completion_tokens,
            "cached_prompt_tokens": counted.cached_prompt_tokens,
            "cost_usd": counted.cost_usd,
            **handle.stats(),
        }
        store.finish(summary, now_iso())
    finally:
        store.close()
    run = LoadedRun(path=Path(run_dir), manifest=store.manifest, episodes=lines)
    return RunResult(run_dir=run_dir, progress=outcome.progress, summary=summary, run=run, retried=retried)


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
    return read_manifest(run_dir).get("config", {})
