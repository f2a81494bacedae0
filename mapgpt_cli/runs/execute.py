"""`mapgpt run` as an importable function: resolve data and episodes, build the agent, run, summarise."""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from mapgpt_cli.agent.factory import build_agent
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.agent.prompt_template import template_sha256
from mapgpt_cli.config import CacheMode, RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.paths import connectivity_file, resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError, FatalLLMError
from mapgpt_cli.eval.summary import summarize_lines
from mapgpt_cli.records import (
    ENDED_BY_IMAGE_LIMIT,
    SCHEMA_VERSION,
    CaptionsRecord,
    EpisodeRecord,
    EpisodeStatus,
    Manifest,
    RunIdentity,
    RunSummary,
    RunTotals,
    Selection,
)
from mapgpt_cli.runs.caption_check import check_caption_coverage
from mapgpt_cli.runs.episode_source import resolve_episodes_file, select_run_episodes
from mapgpt_cli.runs.lookup import DEFAULT_RUNS_ROOT
from mapgpt_cli.runs.manifest import agent_record, build_manifest, config_digest, data_checksums, now_iso
from mapgpt_cli.runs.retry_failed import (
    RetryInterrupted,
    RetryStart,
    RetryTally,
    episodes_to_retry,
    server_record,
    start_retry,
)
from mapgpt_cli.runs.runner import RunOutcome, RunProgress, run_episodes
from mapgpt_cli.runs.shards import parse_shard
from mapgpt_cli.runs.store import LoadedRun, RunStore, load_run, read_summary
from mapgpt_cli.sim.scan import load_scan

if TYPE_CHECKING:
    from mapgpt_cli.llm.batching import BatchSettings, RoundStatus

SUBSET_SOURCES = {"72scenes": ["train", "val_unseen"], "val_unseen_500": ["val_unseen"]}


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    progress: RunProgress
    summary: RunSummary
    run: LoadedRun  # the finished episodes of the selection, in memory, as load_run would read them
    retried: int = 0  # failed episodes re-run by --retry-failed
    retry: RetryTally | None = None  # what --retry-failed did (None: not a retry, or nothing to re-run)


def default_run_dir(config: RunConfig) -> Path:
    """runs/<dataset>-<split>-<model or agent>[-seed<N>]-<hash of the identity>[-<selection>]: one per configuration.

    The selection is in the name so that `--limit 50` and `--limit 100` never share a folder (and
    `run` and `score` always agree on what a folder holds).
    """
    config = resolve_prompts_file(resolve_episodes_file(config))  # a list of ids names its folder as --episodes does
    agent = re.sub(r"[^A-Za-z0-9_.-]+", "-", config.agent.run_label())
    # The seed of an agent that reads --seed (random) is in the name; the other names stay as they were.
    seed = f"-seed{config.agent.seed}" if "seed" in config.agent.spec.run_flags else ""
    name = f"{config.dataset.value}-{config.split}-{agent}{seed}-{config_digest(config.identity())}"
    if config.limit is not None:
        name += f"-limit{config.limit}"
    if config.episode_ids:
        name += f"-episodes{config_digest({'episodes': list(config.episode_ids)})[:6]}"
    if config.shard is not None:
        shard = parse_shard(config.shard)
        name += f"-shard{shard.index}of{shard.count}"
    return DEFAULT_RUNS_ROOT / name


_RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def named_run_dir(name: str, *, out: Path | None = None) -> Path:
    """runs/NAME for `--name NAME`: one folder name, not a path, and not together with --out."""
    if out is not None:
        raise ConfigError("--name names the folder under runs/ and --out gives a path; use one of them")
    if not _RUN_NAME.fullmatch(name) or name.endswith("."):
        raise ConfigError(
            f"--name must be a folder name (letters, digits and . _ + -), got {name!r}; give a path with --out"
        )
    return DEFAULT_RUNS_ROOT / name


def resolve_prompts_file(config: RunConfig) -> RunConfig:
    """--prompts made absolute (the run's identity names one file wherever the command is run from)."""
    path = config.agent.prompts_file
    if path is None:
        return config
    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"--prompts {path} does not exist; give a prompt template file (TOML)")
    return replace(config, agent=replace(config.agent, prompts_file=path.resolve()))


def run_dir_of(config: RunConfig) -> Path:
    """Where the run is written: --out, else the default run directory."""
    return config.out or default_run_dir(config)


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


def check_batch(config: RunConfig) -> None:
    """Flags that do not combine with --batch."""
    if not config.batch:
        return
    if config.cost_limit_usd is not None:
        raise ConfigError(
            "--cost-limit does not combine with --batch (every episode starts in the first round); use --limit"
        )
    if config.client.cache_mode is CacheMode.OFF:
        raise ConfigError(
            "--batch needs the response cache (a restarted run replays its finished rounds from it); drop --cache off"
        )


def _batch_settings(
    config: RunConfig, run_dir: Path, on_batch: Callable[[RoundStatus], None] | None
) -> BatchSettings | None:
    if not config.batch:
        return None
    # Only batch runs load the Batch API stack.
    from mapgpt_cli.llm.batching import BatchSettings
    from mapgpt_cli.runs.batch_journal import BatchJournal, batch_run_id

    return BatchSettings(
        run_id=batch_run_id(run_dir), journal=BatchJournal(run_dir), poll_s=config.batch_poll_s, on_status=on_batch
    )


def _counters(lines: list[EpisodeRecord]) -> RunProgress:
    counted = RunProgress(total=len(lines))
    for line in lines:
        counted.add(line)
    return counted


@dataclass(frozen=True)
class RunPlan:
    """What a run will do, worked out before anything is written: its episodes, folder and manifest."""

    config: RunConfig  # with the episodes file resolved
    data_dir: Path
    episodes: list[Episode]
    run_dir: Path
    manifest: Manifest
    nothing_to_retry: bool = False  # --retry-failed found no failed or unfinished episode


def plan_run(config: RunConfig) -> RunPlan:
    """Resolve the data folder and the episodes of `config`, check them, and build its manifest."""
    check_batch(config)
    config = resolve_prompts_file(resolve_episodes_file(config))
    data_dir = resolve_data_dir(config.data_dir, split=config.split)
    episodes, source = select_run_episodes(config, data_dir)
    check_episodes_in_graphs(data_dir, episodes)
    run_dir = run_dir_of(config)
    if config.retry_failed and not episodes_to_retry(run_dir, episodes):
        # Nothing failed or unfinished: no client is built, no key asked for.
        return RunPlan(
            config=config,
            data_dir=data_dir,
            episodes=episodes,
            run_dir=run_dir,
            manifest=cast(Manifest, {}),
            nothing_to_retry=True,
        )
    captions = check_caption_coverage(config, data_dir, episodes)  # before any request, key or folder
    splits = [] if source is not None else SUBSET_SOURCES.get(config.split, [config.split])
    recorded = config.to_json()
    if source is not None:
        # In the identity, so a resume with the same path but other contents is refused.
        recorded["config"]["episodes_file_sha256"] = source.sha256
    prompts = config.agent.prompts_file
    prompts_sha256 = template_sha256(prompts) if prompts is not None else None
    if prompts_sha256 is not None:
        recorded["config"]["prompts_sha256"] = prompts_sha256  # so is an edited prompt template
    manifest = build_manifest(
        cast(RunIdentity, recorded["config"]),
        selection=cast(Selection, {**recorded["selection"], "count": len(episodes)}),
        data_dir=data_dir,
        data_files=data_checksums(data_dir, config.dataset.value, splits, episodes),
    )
    manifest["agent"] = agent_record(config)
    if captions is not None:
        manifest["captions"] = cast(CaptionsRecord, captions)  # how much of what the agent is shown the file describes
    if source is not None:
        manifest["episodes_file"] = {"path": str(source.path), "sha256": source.sha256}
    if prompts is not None and prompts_sha256 is not None:
        manifest["prompts"] = {"path": str(prompts), "sha256": prompts_sha256}
    return RunPlan(config=config, data_dir=data_dir, episodes=episodes, run_dir=run_dir, manifest=manifest)


def finish_run(
    store: RunStore,
    episodes: list[Episode],
    *,
    stopped_by_cost_limit: bool,
    stats: dict[str, Any],
    request: dict[str, Any],
    wall_time_s: float | None = None,
    interrupted: bool = False,
) -> tuple[list[EpisodeRecord], RunSummary]:
    """Write summary.json for the finished episodes of the selection; (their lines, the summary).

    An `interrupted` session writes it too (marked so), but leaves the manifest without `finished_at`.
    """
    lines = [store.finished[ep.instr_id] for ep in episodes if ep.instr_id in store.finished]
    counted = _counters(lines)
    totals = cast(
        RunTotals,
        {
            "episodes_requested": len(episodes),
            "episodes_finished": len(lines),
            "stopped_by_cost_limit": stopped_by_cost_limit,
            "api_errors": counted.api_errors,
            "parse_fallbacks": counted.parse_fallbacks,
            "parse_fallback_episodes": sum(1 for line in lines if line["status"] == EpisodeStatus.PARSE_FALLBACK),
            "image_limit_episodes": sum(1 for line in lines if line.get("ended_by") == ENDED_BY_IMAGE_LIMIT),
            "retries": sum(line.get("retries", 0) for line in lines),
            "prompt_tokens": counted.prompt_tokens,
            "completion_tokens": counted.completion_tokens,
            "cached_prompt_tokens": counted.cached_prompt_tokens,
            "reasoning_tokens": counted.reasoning_tokens,
            "cost_usd": counted.cost_usd,
            **({"wall_time_s": round(wall_time_s, 3)} if wall_time_s is not None else {}),  # of this session only
            **({"interrupted": True} if interrupted else {}),
            **stats,  # the agent handle's counters (llm), retry, sweep, merged_shards
        },
    )
    if request:
        # Where each request parameter's ladder ended (e.g. json_object, max_completion_tokens, no temperature).
        totals["request"] = request
        store.manifest["request"] = request
    summary = cast(RunSummary, {"schema_version": SCHEMA_VERSION, **summarize_lines(lines), "run": totals})
    store.finish(summary, None if interrupted else now_iso())
    return lines, summary


def execute_run(
    config: RunConfig,
    on_episode: Callable[[EpisodeRecord, RunProgress], None] | None = None,
    on_start: Callable[[RunProgress, Path], None] | None = None,
    on_batch: Callable[[RoundStatus], None] | None = None,
    on_hold: Callable[[float], None] | None = None,
) -> RunResult:
    """Run (or resume) an evaluation and write its run directory.

    `on_hold` hears the seconds a rate limit holds the model requests back when a hold starts, 0 when it ends.

    With `retry_failed`, the episodes that ended with an API error or a parse fallback are run
    again, asking the model afresh (as are any the run has not finished yet); each old record is
    kept until its new one is written, and every other line stays as it is. Ctrl-C during a retry
    writes summary.json for the records as they stand and raises RetryInterrupted.
    """
    plan = plan_run(config)
    if plan.nothing_to_retry:
        return _nothing_to_retry(plan)  # no client is built, no key asked for
    config, data_dir, episodes, run_dir, manifest = (
        plan.config,
        plan.data_dir,
        plan.episodes,
        plan.run_dir,
        plan.manifest,
    )
    if config.retry_failed:
        config = replace(config, client=replace(config.client, refresh_cache=True))
    # Built before the run directory is touched, so a missing key or image folder leaves nothing behind.
    handle = build_agent(config, data_dir=data_dir, batch=_batch_settings(config, run_dir, on_batch))
    manifest["model"] = handle.model  # the name sent, e.g. gpt-4o-2024-08-06 for --llm gpt-4o
    if handle.model is not None:
        manifest["server"] = server_record(config.client)  # what --retry-failed reconnects to; never a key
    if handle.rate_limiter is not None and on_hold is not None:
        handle.rate_limiter.on_hold = on_hold
    try:
        store = RunStore.open(
            run_dir, manifest, selected_ids=None if config.retry_failed else {ep.instr_id for ep in episodes}
        )
    except BaseException:
        if handle.aclose is not None:
            asyncio.run(handle.aclose())
        raise
    # The store holds the run directory's lock until the summary is written.
    try:
        # The failed records stay in the file, each until its successor is appended after it.
        retry = start_retry(store, episodes) if config.retry_failed else None
        try:
            if on_start is not None:
                on_start(RunProgress(total=len(episodes), pending=handle.pending), run_dir)
            started = time.monotonic()
            outcome = asyncio.run(_run(handle, episodes, store, data_dir, config, on_episode))
            wall_time_s = time.monotonic() - started
        except FatalLLMError as exc:
            raise stopped_error(exc, sum(1 for ep in episodes if ep.instr_id in store.finished), run_dir) from None
        except KeyboardInterrupt:
            if retry is None:
                raise
            raise _interrupted_retry(store, episodes, retry, handle) from None
        tally = retry.tally(store) if retry is not None else None
        lines, summary = finish_run(
            store,
            episodes,
            stopped_by_cost_limit=outcome.progress.stopped_by_cost_limit,
            stats={**handle.stats(), **({"retry": tally.as_dict()} if tally is not None else {})},
            request=handle.request_shape(),
            wall_time_s=wall_time_s,
        )
    except BaseException:
        # A run that fails before its first episode (a missing image, a refused key) leaves no
        # manifest-only folder behind for the user to wonder about.
        store.close()
        store.discard_if_new_and_empty()
        raise
    finally:
        store.close()
    run = LoadedRun(path=Path(run_dir), manifest=store.manifest, episodes=lines)
    return RunResult(
        run_dir=run_dir,
        progress=outcome.progress,
        summary=summary,
        run=run,
        retried=tally.re_ran if tally is not None else 0,
        retry=tally,
    )


def _interrupted_retry(
    store: RunStore, episodes: list[Episode], retry: RetryStart, handle: AgentHandle
) -> RetryInterrupted:
    """Ctrl-C during a retry: summary.json made true for the records as they stand, then the interrupt to raise."""
    tally = retry.tally(store)
    finish_run(
        store,
        episodes,
        stopped_by_cost_limit=False,
        stats={**handle.stats(), "retry": tally.as_dict()},
        request=handle.request_shape(),
        interrupted=True,
    )
    return RetryInterrupted(tally)


def _nothing_to_retry(plan: RunPlan) -> RunResult:
    """The run as it stands, when --retry-failed finds no failed or unfinished episode to run.

    A session killed before it wrote its summary (kill -9 after its last re-run episode) left the
    manifest without `finished_at`: the run is finished here from its records, still with no client.
    """
    run_dir, episodes = plan.run_dir, plan.episodes
    loaded = load_run(run_dir)
    summary = read_summary(run_dir)
    if summary is None or not loaded.manifest.get("finished_at"):
        store = RunStore.open(run_dir, {**loaded.manifest, "started_at": now_iso()})
        try:
            earlier: Mapping[str, Any] = (summary.get("run") if summary else None) or {}
            lines, summary = finish_run(
                store,
                episodes,
                stopped_by_cost_limit=False,
                stats={"llm": earlier["llm"]} if isinstance(earlier.get("llm"), dict) else {},
                request=loaded.manifest.get("request") or {},
            )
            manifest = store.manifest
        finally:
            store.close()
    else:
        by_id = {line["instr_id"]: line for line in loaded.episodes}
        lines = [by_id[ep.instr_id] for ep in episodes if ep.instr_id in by_id]
        manifest = loaded.manifest
    run = LoadedRun(path=run_dir, manifest=manifest, episodes=lines)
    return RunResult(run_dir=run_dir, progress=_counters(lines), summary=summary, run=run)


def stopped_error(exc: FatalLLMError, saved: int, where: Path) -> FatalLLMError:
    """The fatal error as it ends a run: unchanged before any episode was saved, else saying where they are."""
    if not saved:
        return exc
    # Same class, one line: what failed, then where the finished work is.
    return type(exc)(f"{exc} (run stopped; {saved} finished episodes are saved in {where}; the same command resumes)")


async def _run(
    handle: AgentHandle,
    episodes: list[Episode],
    store: RunStore,
    data_dir: Path,
    config: RunConfig,
    on_episode: Callable[[EpisodeRecord, RunProgress], None] | None,
) -> RunOutcome:
    try:
        return await run_episodes(
            handle.agent,
            episodes,
            store,
            data_dir=data_dir,
            # In lockstep every unfinished episode is in flight: a round is all of their next steps.
            max_concurrency=len(episodes) if handle.tracker is not None else config.max_concurrency,
            max_steps=config.max_steps,
            cost_limit_usd=config.cost_limit_usd,
            reverie_spl=config.reverie_spl.value,
            on_episode=on_episode,
            tracker=handle.tracker,
            grounding=config.agent.grounding,
        )
    finally:
        if handle.aclose is not None:
            await handle.aclose()
