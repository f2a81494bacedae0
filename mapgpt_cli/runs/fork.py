"""`mapgpt fork` as functions: the parent run's episodes re-run from step K under another configuration.

The fork's agent is built with the fork's configuration; its first K steps are answered at the
model handle from the parent's logged calls (agent/replay.py: nothing is sent, with or without a
cache), so its map, history, plan and scratchpad are rebuilt from the parent's walk and replies,
and from step K on the fork's model decides. When the fork keeps every flag that shapes a
prompt, each replayed request must be the parent's (same fingerprint); when it changes one
(--prompts, --map, --planning, --observations, --agent, ...) the first K prompts are the new
configuration's wording of the parent's state, never sent, and each replayed step must still walk
where the parent walked. The output is an ordinary run directory, resumable by the same command.
"""

from __future__ import annotations

import asyncio
import time
import warnings
from collections.abc import Collection, Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, cast

from mapgpt_cli.agent.factory import build_agent
from mapgpt_cli.agent.loop import EpisodeReplay
from mapgpt_cli.agent.registry import spec_of
from mapgpt_cli.agent_config import AgentConfig
from mapgpt_cli.config import ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError, FatalLLMError
from mapgpt_cli.eval.outcomes import OUTCOMES, classify_episode
from mapgpt_cli.records import EpisodeRecord, ForkNote, Manifest, RunIdentity
from mapgpt_cli.runs.execute import RunResult, finish_run, plan_run, stopped_error
from mapgpt_cli.runs.lookup import run_episodes
from mapgpt_cli.runs.manifest import config_digest, recorded_spec
from mapgpt_cli.runs.retry_failed import server_record
from mapgpt_cli.runs.runner import EpisodeJob, RunProgress, run_schedule
from mapgpt_cli.runs.store import MANIFEST, LoadedRun, RunFileWarning, RunStore, load_run
from mapgpt_cli.sim.scan import load_scan

# Identity keys that change who answers, not what the agent asks: a fork changing only these replays request by request.
_NOT_PROMPT_KEYS = frozenset({"llm", "max_steps", "fork"})


@dataclass(frozen=True)
class ForkChoice:
    """Which of the parent's episodes to fork: ids, all of them, or one outcome class (`mapgpt analyze`)."""

    episodes: tuple[str, ...] = ()
    all: bool = False
    outcome: str | None = None

    def check(self) -> None:
        """One of the three, and a known class."""
        given = sum((bool(self.episodes), self.all, self.outcome is not None))
        if given != 1:
            raise ConfigError("mapgpt fork takes one of --episodes IDS, --all or --class CLASS")
        if self.outcome is not None and self.outcome not in OUTCOMES:
            raise ConfigError(f"--class must be one of {', '.join(OUTCOMES)}, got {self.outcome!r}")


@dataclass(frozen=True)
class ForkPlan:
    """The fork worked out before anything is written: its config, episodes, replays and manifest."""

    config: RunConfig
    data_dir: Path
    episodes: list[Any]  # data.episodes.Episode, in the parent's order
    run_dir: Path
    manifest: Manifest
    replay: dict[str, EpisodeReplay]
    note: ForkNote


def load_parent(parent_dir: Path) -> LoadedRun:
    """The parent run read back, or a one-line error when the folder is not a run."""
    if not (parent_dir / MANIFEST).is_file():
        raise ConfigError(
            f"fork: {parent_dir} is not a run directory (no manifest.json); give a folder `mapgpt run` wrote"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunFileWarning)  # an unreadable line only leaves its episode out
        return load_run(parent_dir)


def fork_config(given: RunConfig, parent: LoadedRun, flags_given: Collection[str]) -> RunConfig:
    """The parent's recorded configuration with every flag given on the command line taken from `given`."""
    try:
        recorded = RunConfig.from_json(parent.manifest, base=given)
    except ConfigError as exc:
        raise ConfigError(f"{parent.path / MANIFEST} records a setting this toolkit refuses: {exc}") from None
    server = parent.manifest.get("server")
    client = recorded.client
    if isinstance(server, dict) and "base_url" not in flags_given and isinstance(server.get("base_url"), str):
        client = replace(client, base_url=server["base_url"])  # the parent's server, unless told otherwise
    picks: dict[type, dict[str, Any]] = {}
    for part, source in ((AgentConfig, given.agent), (ClientConfig, given.client), (RunConfig, given)):
        names = {f.name for f in fields(part)} & set(flags_given)
        if part is AgentConfig and "agent" in names:
            names.add("agent_options")  # another agent starts from its own options
        if part is RunConfig:
            names -= {"agent", "client"}  # its parts, taken above (--agent is AgentConfig's `agent`)
        picks[part] = {name: getattr(source, name) for name in names}
    agent = replace(recorded.agent, **picks[AgentConfig])
    client = replace(client, **picks[ClientConfig])
    return replace(recorded, agent=agent, client=client, **picks[RunConfig])


def _refuse_unreplayable(parent: LoadedRun, line: EpisodeRecord, at_step: int) -> None:
    """A one-line error when the first `at_step` steps of `line` cannot be replayed."""
    recorded = recorded_spec(parent.manifest)
    asked_a_model = parent.manifest.get("model") is not None or (recorded is not None and recorded.needs_model)
    where = f"episode {line['instr_id']} of {parent.path}"
    for step in line["steps"][:at_step]:
        if step.get("error") is not None or step.get("action") == "error":
            raise ConfigError(
                f"fork: {where} ended with an API error at step {step['step']}, before --at {at_step}; "
                f"re-run it first (mapgpt run --retry-failed {parent.path})"
            )
        calls = step.get("model_calls") or []
        if asked_a_model and not calls and step.get("raw_reply") is not None:
            raise ConfigError(
                f"fork: {where} was recorded before mapgpt logged each model call (no model_calls at step "
                f"{step['step']}); its log cannot be replayed: run it again with this mapgpt to fork it"
            )
        sampled = next((call["temperature"] for call in calls if call.get("temperature")), None)
        if sampled is not None:
            raise ConfigError(
                f"fork: {where} was sampled at temperature {sampled:g} (step {step['step']}), so its replies are "
                "one draw, not the agent's state: fork a greedy run (temperature 0)"
            )


def _replayed_steps(line: EpisodeRecord, at_step: int, *, fork_asks: bool) -> list[dict[str, Any]]:
    """The parent's first steps with the calls the fork's agent is answered with.

    An agent without a model answers itself (nothing to replay, only its moves are checked); a parent
    without a model (the heuristic) logged its reply as raw_reply, which then answers the fork's one call.
    """
    steps: list[dict[str, Any]] = []
    for step in line["steps"][:at_step]:
        calls: list[Any] = list(step.get("model_calls") or [])
        if not calls and step.get("raw_reply") is not None:
            calls = [{"reply": step["raw_reply"]}]
        steps.append({**step, "model_calls": calls if fork_asks else []})
    return steps


def choose_episodes(parent: LoadedRun, choice: ForkChoice, data_dir: Path | None) -> tuple[Path, list[Any]]:
    """The data folder and the parent's episodes the choice names, in the parent's order."""
    choice.check()
    folder, episodes = run_episodes(parent, data_dir)
    finished = {line["instr_id"]: line for line in parent.episodes}
    if choice.episodes:
        missing = [i for i in choice.episodes if i not in finished]
        if missing:
            raise ConfigError(f"fork: episode {missing[0]} is not among the {len(finished)} finished in {parent.path}")
        wanted = set(choice.episodes)
        return folder, [ep for ep in episodes if ep.instr_id in wanted]
    chosen = [ep for ep in episodes if ep.instr_id in finished]
    if choice.outcome is not None:
        chosen = [
            ep
            for ep in chosen
            if classify_episode(load_scan(folder, ep.scan), ep, finished[ep.instr_id]).outcome == choice.outcome
        ]
    if not chosen:
        what = f"of class {choice.outcome}" if choice.outcome is not None else "finished"
        raise ConfigError(f"fork: {parent.path} has no episode {what}; nothing to fork")
    return folder, chosen


def plan_fork(config: RunConfig, parent: LoadedRun, choice: ForkChoice, at_step: int) -> ForkPlan:
    """Check the parent can be forked at `at_step`, choose its episodes and build the fork's manifest."""
    if at_step < 0:
        raise ConfigError(f"--at must be 0 or more steps, got {at_step}")
    if config.out is None:
        raise ConfigError("mapgpt fork needs --out DIR: the fork's run directory")
    if config.batch:
        raise ConfigError("mapgpt fork does not combine with --batch (its replayed steps are not batch rounds)")
    if Path(config.out).resolve() == parent.path.resolve():
        raise ConfigError(f"fork: --out {config.out} is the parent run; give the fork a folder of its own")
    spec = spec_of(config.agent)
    if not spec.replayable:
        raise ConfigError(f"fork: agent {spec.name} declares its steps cannot be replayed (replayable=False)")
    if (parent.manifest.get("request") or {}).get("temperature") == "omitted":
        raise ConfigError(
            f"fork: {parent.path} was run without sending temperature (the server sampled at its default), "
            "so its replies are one draw, not the agent's state: fork a greedy run"
        )
    folder, chosen = choose_episodes(parent, choice, config.data_dir)
    lines = {line["instr_id"]: line for line in parent.episodes}
    for ep in chosen:
        _refuse_unreplayable(parent, lines[ep.instr_id], at_step)
    parent_digest = str(parent.manifest.get("config_digest", ""))
    config = replace(config, episode_ids=tuple(ep.instr_id for ep in chosen), limit=None, shard=None, data_dir=folder)
    plan = plan_run(config)
    manifest = plan.manifest
    identity = cast(dict[str, Any], manifest["config"])
    identity["fork"] = {"parent_config_digest": parent_digest, "at_step": at_step}
    manifest["config_digest"] = config_digest(cast(RunIdentity, identity))
    note: ForkNote = {"parent_run": str(parent.path), "parent_config_digest": parent_digest, "at_step": at_step}
    manifest["fork"] = note
    same_prompts = _prompt_keys(identity) == _prompt_keys(cast(Mapping[str, Any], parent.manifest.get("config") or {}))
    replay: dict[str, EpisodeReplay] = {}
    for ep in chosen:
        steps = _replayed_steps(lines[ep.instr_id], at_step, fork_asks=spec.needs_model)
        # A reply logged without its request (a model-free parent) can only be checked by where it leads.
        fingerprinted = all("request_sha256" in call for step in steps for call in step["model_calls"])
        replay[ep.instr_id] = EpisodeReplay(steps=steps, check_requests=same_prompts and fingerprinted)
    return ForkPlan(plan.config, plan.data_dir, plan.episodes, plan.run_dir, manifest, replay, note)


def _prompt_keys(identity: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in identity.items() if k not in _NOT_PROMPT_KEYS}


def execute_fork(plan: ForkPlan, *, on_start: Any = None, on_episode: Any = None) -> RunResult:
    """Run (or resume) the fork and write its run directory, as `mapgpt run` writes one."""
    config = plan.config
    handle = build_agent(config, data_dir=plan.data_dir)  # before the folder is touched: a bad key leaves nothing
    manifest = plan.manifest
    manifest["model"] = handle.model
    if handle.model is not None:
        manifest["server"] = server_record(config.client)
    try:
        store = RunStore.open(plan.run_dir, manifest, selected_ids={ep.instr_id for ep in plan.episodes})
    except BaseException:
        if handle.aclose is not None:
            asyncio.run(handle.aclose())
        raise
    job = EpisodeJob(
        handle.agent,
        plan.episodes,
        store,
        plan.data_dir,
        max_steps=config.max_steps,
        reverie_spl=config.reverie_spl.value,
        on_episode=on_episode,
        replay=plan.replay,
        fork=plan.note,
        grounding=config.agent.grounding,
    )

    async def schedule() -> RunProgress:
        try:
            (outcome,) = await run_schedule(
                [job], max_concurrency=config.max_concurrency, cost_limit_usd=config.cost_limit_usd
            )
            return outcome.progress
        finally:
            if handle.aclose is not None:
                await handle.aclose()

    try:
        if on_start is not None:
            on_start(RunProgress(total=len(plan.episodes), pending=handle.pending), plan.run_dir)
        started = time.monotonic()
        try:
            progress = asyncio.run(schedule())
        except FatalLLMError as exc:
            saved = sum(1 for ep in plan.episodes if ep.instr_id in store.finished)
            raise stopped_error(exc, saved, plan.run_dir) from None
        lines, summary = finish_run(
            store,
            plan.episodes,
            stopped_by_cost_limit=progress.stopped_by_cost_limit,
            stats=handle.stats(),
            request=handle.request_shape(),
            wall_time_s=time.monotonic() - started,
        )
    except BaseException:
        store.close()
        store.discard_if_new_and_empty()
        raise
    finally:
        store.close()
    run = LoadedRun(path=Path(plan.run_dir), manifest=store.manifest, episodes=lines)
    return RunResult(run_dir=plan.run_dir, progress=progress, summary=summary, run=run)
