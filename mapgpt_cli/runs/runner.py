"""The async scheduler: K episodes in flight, each appended to the run store when it finishes.

Steps inside an episode are sequential; episodes run concurrently as asyncio tasks pulled from
one queue by K workers, so a cost limit can stop new episodes from starting while the ones in
flight finish and are saved. Several runs (a sweep's cells) can share one schedule: their
episodes are taken in turn from one queue, under one K and one cost limit.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Protocol, TypeVar, cast

from mapgpt_cli.agent.base import Agent
from mapgpt_cli.agent.loop import EpisodeReplay, EpisodeRun, run_episode
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import visible_objects
from mapgpt_cli.eval.metrics import EpisodeMetrics, score_episode
from mapgpt_cli.records import (
    SCHEMA_VERSION,
    EpisodeRecord,
    EpisodeStatus,
    ForkNote,
    MetricsLine,
    ModelCall,
    StepLine,
    Tokens,
)
from mapgpt_cli.runs.store import RunStore
from mapgpt_cli.sim.scan import load_scan

T = TypeVar("T")


@dataclass
class RunProgress:
    """Live counters the CLI shows in its progress bar."""

    total: int
    done: int = 0
    skipped: int = 0  # already finished in an earlier (resumed) run
    successes: int = 0
    oracle_successes: int = 0
    nav_error_sum_m: float = 0.0
    scored: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_prompt_tokens: int = 0
    reasoning_tokens: int = 0
    cost_usd: float = 0.0
    api_errors: int = 0
    parse_fallbacks: int = 0
    stopped_by_cost_limit: bool = False
    # (requests waiting for an answer, seconds the oldest has waited), when the agent talks to a server.
    pending: Callable[[], tuple[int, float]] | None = field(default=None, repr=False, compare=False)

    def add(self, line: EpisodeRecord) -> None:
        self.done += 1
        metrics = line.get("metrics")
        if metrics:
            self.scored += 1
            self.successes += int(metrics["success"])
            self.oracle_successes += int(metrics["oracle_success"])
            self.nav_error_sum_m += float(metrics["nav_error"])
        self.prompt_tokens += line["tokens"]["prompt"]
        self.completion_tokens += line["tokens"]["completion"]
        self.cached_prompt_tokens += line["tokens"].get("cached_prompt", 0)
        self.reasoning_tokens += line["tokens"].get("reasoning", 0)
        self.cost_usd += line["cost_usd"]
        self.api_errors += line["status"] == EpisodeStatus.API_ERROR
        self.parse_fallbacks += sum(1 for s in line["steps"] if s["parse_status"].startswith("fallback"))

    @property
    def sr(self) -> float:
        return 100.0 * self.successes / self.scored if self.scored else 0.0

    @property
    def osr(self) -> float:
        return 100.0 * self.oracle_successes / self.scored if self.scored else 0.0

    @property
    def ne_m(self) -> float:
        return self.nav_error_sum_m / self.scored if self.scored else 0.0


def _log_task_once(steps: list[StepLine]) -> None:
    # The task description (the system message) repeats at every step and was half of a log's
    # bytes: keep it in the first step that has it, drop identical copies after it.
    first: str | None = None
    for step in steps:
        prompt = step.get("prompt")
        if not prompt or "task" not in prompt:
            continue
        if first is None:
            first = prompt["task"]
        elif prompt["task"] == first:
            del prompt["task"]


def episode_line(run: EpisodeRun, metrics: MetricsLine | None, agent_name: str, duration_s: float) -> EpisodeRecord:
    """The JSON record of one finished episode in episodes.jsonl."""
    steps = [cast(StepLine, asdict(s)) for s in run.steps]
    for step in steps:
        if step.get("reasoning_tokens") is None:  # only where reported: lines of other models stay as they were
            step.pop("reasoning_tokens", None)
        if not step.get("extra"):  # an agent's own fields, only when it set some: other lines stay as they were
            step.pop("extra", None)
        if step.get("model_calls"):  # what a fork replays; absent for a step that asked no model
            step["model_calls"] = [cast(ModelCall, dict(call)) for call in step["model_calls"]]
        else:
            step.pop("model_calls", None)
        if not step.get("replayed"):  # only a fork's steps taken from its parent carry it
            step.pop("replayed", None)
    _log_task_once(steps)
    reasoning_tokens = sum(s.reasoning_tokens or 0 for s in run.steps)
    prompt_tokens = sum(s.prompt_tokens or 0 for s in run.steps)
    completion_tokens = sum(s.completion_tokens or 0 for s in run.steps)
    cached_prompt_tokens = sum(s.cached_prompt_tokens or 0 for s in run.steps)
    tokens: Tokens = {"prompt": prompt_tokens, "completion": completion_tokens, "cached_prompt": cached_prompt_tokens}
    if reasoning_tokens:
        tokens["reasoning"] = reasoning_tokens
    ep = run.episode
    line: EpisodeRecord = {
        "schema_version": SCHEMA_VERSION,
        "instr_id": ep.instr_id,
        "scan": ep.scan,
        "dataset": ep.dataset,
        "instruction": ep.instruction,
        "agent": agent_name,
        "status": run.status,
        "error": run.error,
        # Lists, as JSON reads them back: a record in memory is the record a reader sees.
        "trajectory": cast(list[tuple[str, float, float]], [list(position) for position in run.trajectory]),
        "metrics": metrics,
        "tokens": tokens,
        "cost_usd": sum(s.cost_usd for s in run.steps),
        "retries": sum(s.retries for s in run.steps),
        "duration_s": round(duration_s, 4),
        "steps": steps,
    }
    if run.ended_by is not None:
        line["ended_by"] = run.ended_by  # only when set, so lines of runs made before the field stay as they were
    if run.grounded:  # a --grounding run's answer (null: none named); other runs' lines stay as they were
        line["pred_obj_id"] = run.pred_obj_id
    return line


def metrics_line(metrics: EpisodeMetrics) -> MetricsLine:
    """An episode's scores as its record holds them; the grounding scores only when the run grounds."""
    line = cast(MetricsLine, asdict(metrics))
    if metrics.rgs is None:
        line.pop("rgs", None)
        line.pop("rgspl", None)
    return line


class EpisodeTracker(Protocol):
    """Told how many episodes are live (the Batch API backend submits a round when all of them wait)."""

    def expect(self, episodes: int) -> None: ...
    def episode_done(self) -> None: ...


@dataclass
class RunOutcome:
    progress: RunProgress
    new_lines: list[EpisodeRecord] = field(default_factory=list)


async def run_episodes(
    agent: Agent,
    episodes: list[Episode],
    store: RunStore,
    *,
    data_dir: Path,
    max_concurrency: int = 8,
    max_steps: int = 15,
    cost_limit_usd: float | None = None,
    reverie_spl: str = "annotated",
    on_episode: Callable[[EpisodeRecord, RunProgress], None] | None = None,
    tracker: EpisodeTracker | None = None,
    grounding: bool = False,
) -> RunOutcome:
    """Run every episode the store still needs (unfinished, or marked for a re-run), at most `max_concurrency` at a time.

    A `tracker` hears of every episode to run up front and of each one's end (or abandonment at
    the cost limit), so it always knows how many are still live.
    """
    job = EpisodeJob(agent, episodes, store, data_dir, max_steps, reverie_spl, on_episode, tracker, grounding=grounding)
    (outcome,) = await run_schedule([job], max_concurrency=max_concurrency, cost_limit_usd=cost_limit_usd)
    return outcome


@dataclass(frozen=True)
class EpisodeJob:
    """One run's share of a schedule: its agent, its episodes, the store they are appended to."""

    agent: Agent
    episodes: list[Episode]
    store: RunStore
    data_dir: Path
    max_steps: int = 15
    reverie_spl: str = "annotated"
    on_episode: Callable[[EpisodeRecord, RunProgress], None] | None = None
    tracker: EpisodeTracker | None = None
    # A fork (runs/fork.py): each episode's first steps replayed from its parent, and the note its records carry.
    replay: Mapping[str, EpisodeReplay] | None = None
    fork: ForkNote | None = None
    grounding: bool = False  # --grounding: name an object at the stop (REVERIE)


def interleave(queues: Sequence[Sequence[T]]) -> list[tuple[int, T]]:
    """(queue index, item) taking one item of each queue in turn: round-robin, so every queue advances together."""
    out: list[tuple[int, T]] = []
    for depth in range(max((len(q) for q in queues), default=0)):
        out.extend((k, q[depth]) for k, q in enumerate(queues) if depth < len(q))
    return out


async def run_schedule(
    jobs: Sequence[EpisodeJob], *, max_concurrency: int = 8, cost_limit_usd: float | None = None
) -> list[RunOutcome]:
    """Run the unfinished episodes of every job over one pool of `max_concurrency` workers; one outcome per job.

    Episodes of different jobs are taken in turn (round-robin), and the cost limit counts what
    all jobs together have spent, so several runs (a sweep's cells) share one budget.
    """
    outcomes = [RunOutcome(progress=RunProgress(total=len(job.episodes))) for job in jobs]
    for job, outcome in zip(jobs, outcomes, strict=True):
        for ep in job.episodes:
            if not job.store.needs_run(ep.instr_id):
                outcome.progress.skipped += 1
                outcome.progress.add(job.store.finished[ep.instr_id])
    pending = [[ep for ep in job.episodes if job.store.needs_run(ep.instr_id)] for job in jobs]
    todo: asyncio.Queue[tuple[int, Episode]] = asyncio.Queue()
    for item in interleave(pending):
        todo.put_nowait(item)
    for job, unfinished in zip(jobs, pending, strict=True):
        if job.tracker is not None:
            job.tracker.expect(len(unfinished))

    def spent() -> float:
        return sum(outcome.progress.cost_usd for outcome in outcomes)

    async def worker() -> None:
        while not todo.empty():
            if cost_limit_usd is not None and spent() >= cost_limit_usd:
                for outcome in outcomes:
                    outcome.progress.stopped_by_cost_limit = True
                # Nobody will start these: they are no longer live.
                while not todo.empty():
                    owner, _ = todo.get_nowait()
                    tracker = jobs[owner].tracker
                    if tracker is not None:
                        tracker.episode_done()
                return
            owner, ep = todo.get_nowait()
            job, outcome = jobs[owner], outcomes[owner]
            started = time.perf_counter()
            scan = load_scan(job.data_dir, ep.scan)
            try:
                replay = job.replay.get(ep.instr_id) if job.replay is not None else None
                objects_at = partial(visible_objects, job.data_dir, ep.scan) if job.grounding else None
                run = await run_episode(
                    job.agent, ep, scan, max_steps=job.max_steps, replay=replay, grounding=objects_at
                )
            finally:
                if job.tracker is not None:
                    job.tracker.episode_done()
            metrics: MetricsLine | None = None
            if ep.has_goal:
                scores = score_episode(
                    scan,
                    ep,
                    run.viewpoints,
                    reverie_spl=job.reverie_spl,
                    grounding=run.grounded,
                    pred_obj_id=run.pred_obj_id,
                )
                metrics = metrics_line(scores)
            line = episode_line(run, metrics, job.agent.name, time.perf_counter() - started)
            if job.fork is not None:
                line["fork"] = job.fork
            job.store.append(line)
            outcome.progress.add(line)
            outcome.new_lines.append(line)
            if job.on_episode is not None:
                job.on_episode(line, outcome.progress)

    workers = [asyncio.create_task(worker()) for _ in range(max(1, max_concurrency))]
    try:
        await asyncio.gather(*workers)
    finally:
        for task in workers:
            task.cancel()
        # Let the episodes still in flight unwind before the caller closes the client they use.
        await asyncio.gather(*workers, return_exceptions=True)
    return outcomes
