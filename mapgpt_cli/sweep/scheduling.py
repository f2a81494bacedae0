"""`mapgpt sweep` as a function: every cell of a grid run at once over one scheduler, one budget, one cache.

Each cell is planned and opened as `mapgpt run` plans and opens a run (runs/execute.py), so its
folder is an ordinary run directory; then the unfinished episodes of all cells go through one
`run_schedule` (runs/runner.py), taken in turn from each cell, under one `--max-connections` and
one `--cost-limit`, their model calls through one client per server and model (llm/pool.py).
A killed sweep resumes like a run: each cell's episodes.jsonl holds what it finished, the
response cache what was answered.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from mapgpt_cli.agent.factory import build_agent
from mapgpt_cli.agent.handle import AgentHandle
from mapgpt_cli.errors import FatalLLMError
from mapgpt_cli.llm.pool import ClientPool
from mapgpt_cli.records import EpisodeRecord, RunSummary
from mapgpt_cli.runs.execute import RunPlan, finish_run, plan_run, stopped_error
from mapgpt_cli.runs.runner import EpisodeJob, RunOutcome, RunProgress, run_schedule
from mapgpt_cli.runs.store import RunStore, atomic_write_json
from mapgpt_cli.sweep.sweep_spec import SPEC_FILE, SweepCell, SweepSpec


@dataclass(frozen=True)
class CellResult:
    """One cell after the sweep: where it is, its counters and its summary."""

    cell: SweepCell
    progress: RunProgress
    summary: RunSummary


@dataclass(frozen=True)
class SweepResult:
    cells: list[CellResult]
    stopped_by_cost_limit: bool
    shared_answers: int  # requests answered once for several cells that asked them at the same time


# (cell index, the episode's line, that cell's counters)
EpisodeCallback = Callable[[int, EpisodeRecord, RunProgress], None]


def plan_cells(spec: SweepSpec) -> tuple[list[SweepCell], list[RunPlan]]:
    """The cells of the spec (this shard's part) and their run plans; nothing is written."""
    cells = spec.cells()
    return cells, [plan_run(cell.config) for cell in cells]


def write_spec_record(spec: SweepSpec, cells: Sequence[SweepCell]) -> None:
    """Record the spec and its cells' folders in the sweep's folder (sweep.json)."""
    spec.out.mkdir(parents=True, exist_ok=True)
    record = {**spec.to_json(), "cells": {c.name: dict(c.values) for c in cells}}
    atomic_write_json(spec.out / SPEC_FILE, record)


def execute_sweep(
    spec: SweepSpec,
    *,
    on_start: Callable[[list[SweepCell], list[RunProgress]], None] | None = None,
    on_episode: EpisodeCallback | None = None,
) -> SweepResult:
    """Run (or resume) every cell of the sweep and write their run directories."""
    cells, plans = plan_cells(spec)
    pool = ClientPool(max_connections=spec.max_concurrency)
    handles: list[AgentHandle] = []
    stores: list[RunStore] = []
    try:
        # Every agent is built before any folder is touched: a missing key or image folder leaves nothing behind.
        for plan in plans:
            handle = build_agent(plan.config, data_dir=plan.data_dir, pool=pool)
            plan.manifest["model"] = handle.model
            handles.append(handle)
        for plan in plans:
            selected = {ep.instr_id for ep in plan.episodes}
            stores.append(RunStore.open(plan.run_dir, plan.manifest, selected_ids=selected))
        write_spec_record(spec, cells)
        jobs = [
            _job(k, plan, handle, store, on_episode)
            for k, (plan, handle, store) in enumerate(zip(plans, handles, stores, strict=True))
        ]
        if on_start is not None:
            on_start(cells, [RunProgress(total=len(p.episodes)) for p in plans])
        try:
            outcomes = asyncio.run(_schedule(jobs, spec, pool))
        except FatalLLMError as exc:
            saved = sum(len(store.finished) for store in stores)
            raise stopped_error(exc, saved, spec.out) from None
        results = []
        for cell, plan, handle, store, outcome in zip(cells, plans, handles, stores, outcomes, strict=True):
            _, summary = finish_run(
                store,
                plan.episodes,
                stopped_by_cost_limit=outcome.progress.stopped_by_cost_limit,
                stats={**handle.stats(), "sweep": str(spec.out)},
                request=handle.request_shape(),
            )
            results.append(CellResult(cell=cell, progress=outcome.progress, summary=summary))
    except BaseException:
        asyncio.run(pool.aclose())  # already closed when the schedule ran: then a no-op
        for store in stores:
            store.close()
            store.discard_if_new_and_empty()
        raise
    finally:
        for store in stores:
            store.close()
    stopped = any(r.progress.stopped_by_cost_limit for r in results)
    shared = sum(p.backend.stats.shared for p in pool.clients)
    return SweepResult(cells=results, stopped_by_cost_limit=stopped, shared_answers=shared)


def _job(
    index: int, plan: RunPlan, handle: AgentHandle, store: RunStore, on_episode: EpisodeCallback | None
) -> EpisodeJob:
    def told(line: EpisodeRecord, progress: RunProgress) -> None:
        if on_episode is not None:
            on_episode(index, line, progress)

    return EpisodeJob(
        agent=handle.agent,
        episodes=plan.episodes,
        store=store,
        data_dir=plan.data_dir,
        max_steps=plan.config.max_steps,
        reverie_spl=plan.config.reverie_spl.value,
        on_episode=told,
        grounding=plan.config.agent.grounding,
    )


async def _schedule(jobs: list[EpisodeJob], spec: SweepSpec, pool: ClientPool) -> list[RunOutcome]:
    try:
        return await run_schedule(jobs, max_concurrency=spec.max_concurrency, cost_limit_usd=spec.cost_limit_usd)
    finally:
        await pool.aclose()
