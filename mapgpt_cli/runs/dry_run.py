"""`mapgpt run --dry-run`: what a run would cost, from its own prompts, without a request or a run directory.

The model of a run:

- Prompts (runs/walks.py). Every episode is walked offline by the MapGPT agent itself (its map, history,
  planning and prompt builder, unchanged) against a local backend that answers instantly, so
  each step's prompt is exactly the one the run would send at that point of that walk. Its
  tokens are counted with the model's tokenizer (llm/tokens: chat framing, 85 per low-detail
  image, images counted by rule and never read). Three walks bound how prompts grow with steps
  (history, map and supplementary lines, more images): `route` follows the annotated path and
  then explores (expected), `explore` always goes to the unvisited place with most neighbours
  (fastest growth: high), `backtrack` goes back and forth (slowest growth: low).
- Steps per episode and completion tokens per step come from `--like RUN` (a finished run of a
  similar configuration: its distribution of steps per episode, its mean and 10th/90th
  percentiles of completion tokens per step, its typical plan text, its latency), or else from
  the defaults below.
- Cached input: the prefix a step shares with the previous step of its episode, in OpenAI's
  steps (1024 tokens, then 128-token blocks). The high cost assumes no cache hit at all.
- Wall time: calls / min(K, episodes) x latency, and no less than --rpm / --tpm allow.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.offline import offline_agent, offline_model
from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.llm.cost import cost_usd
from mapgpt_cli.llm.models import ModelSpec
from mapgpt_cli.llm.tokens import (
    tokenizer_for,
)
from mapgpt_cli.records import EpisodeStatus
from mapgpt_cli.runs.episode_source import resolve_episodes_file, select_run_episodes
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.runs.walks import WALKS, DryBackend, StepTokens, dry_image, ground_tokens, walk_tokens
from mapgpt_cli.sim.scan import load_scan

# Without --like: completion tokens per step of the paper's answer format (Thought, Distance,
# New Planning, Action) - an assumption, not a measurement; --like replaces it.
DEFAULT_OUTPUT_TOKENS_PER_STEP = (60.0, 150.0, 300.0)
# Seconds per call when neither --latency-guess nor --like gives one: an assumption for a
# hosted GPT-4-class model writing ~150 tokens.
DEFAULT_LATENCY_S = 5.0
# The plan the walk's replies carry into the next prompt ("Previous Planning") without --like.
DEFAULT_PLAN = (
    "1. Leave this room through the doorway ahead. 2. Walk down the hallway past the stairs. "
    "3. Enter the room the instruction names and stop near its entrance."
)
LOW_QUANTILE, HIGH_QUANTILE = 0.1, 0.9


@dataclass(frozen=True)
class Range:
    """A low / expected / high estimate."""

    low: float
    expected: float
    high: float

    def __add__(self, other: Range) -> Range:
        return Range(self.low + other.low, self.expected + other.expected, self.high + other.high)

    def __mul__(self, other: Range) -> Range:
        return Range(self.low * other.low, self.expected * other.expected, self.high * other.high)

    @staticmethod
    def apply(fn: Callable[..., float], *ranges: Range) -> Range:
        """fn of the lows, of the expected values and of the highs."""
        return Range(fn(*(r.low for r in ranges)), fn(*(r.expected for r in ranges)), fn(*(r.high for r in ranges)))

    def as_dict(self, digits: int = 4) -> dict[str, float]:
        return {
            "low": round(self.low, digits),
            "expected": round(self.expected, digits),
            "high": round(self.high, digits),
        }

    def as_counts(self) -> dict[str, int]:
        """Whole numbers, for what is counted (calls, tokens): the table shows them so too."""
        return {"low": round(self.low), "expected": round(self.expected), "high": round(self.high)}


@dataclass(frozen=True)
class LikeRun:
    """What a finished run says about steps, replies and latency."""

    path: Path
    steps_per_episode: tuple[int, ...]
    output_tokens_per_step: Range
    plan: str | None
    latency_s: float | None
    config: dict[str, Any]
    reasoning_share: float = 0.0  # of its completion tokens, the reasoning tokens the run reported


@dataclass(frozen=True)
class Estimate:
    """The dry-run answer: counts and money as low / expected / high, and how they were reached."""

    episodes: int
    model: str
    tokenizer: str
    calls: Range
    input_tokens: Range
    cached_input_tokens: Range
    output_tokens: Range
    cost_usd: Range
    wall_time_s: Range
    steps_per_episode: Range
    output_tokens_per_step: Range
    max_connections: int
    latency_s: float
    price_known: bool
    source: str  # "like <run>" or "defaults"
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict[str, Any]:
        """The `--format json` object."""
        return {
            "episodes": self.episodes,
            "model": self.model,
            "tokenizer": self.tokenizer,
            "calls": self.calls.as_counts(),
            "input_tokens": self.input_tokens.as_counts(),
            "cached_input_tokens": self.cached_input_tokens.as_counts(),
            "output_tokens": self.output_tokens.as_counts(),
            "cost_usd": self.cost_usd.as_dict(4),
            "wall_time_s": self.wall_time_s.as_dict(1),
            "steps_per_episode": self.steps_per_episode.as_dict(2),
            "output_tokens_per_step": self.output_tokens_per_step.as_dict(1),
            "max_connections": self.max_connections,
            "latency_s": self.latency_s,
            "price_known": self.price_known,
            "source": self.source,
            "notes": list(self.notes),
        }


def _quantile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


def read_like_run(run_dir: Path) -> LikeRun:
    """Steps per episode, completion tokens per step, a typical plan and latency from a finished run."""
    try:
        run = load_run(run_dir)
    except DataError as exc:
        raise DataError(f"--like {run_dir}: {exc}") from None
    episodes = [ep for ep in run.episodes if ep.get("status") != EpisodeStatus.API_ERROR and ep.get("steps")]
    steps = [s for ep in episodes for s in ep["steps"] if s.get("completion_tokens")]
    if not steps:
        raise DataError(f"--like {run_dir}: no finished episode with model replies; give a run made with a model")
    per_episode = [
        statistics.fmean(s["completion_tokens"] or 0 for s in ep["steps"] if s.get("completion_tokens"))
        for ep in episodes
        if any(s.get("completion_tokens") for s in ep["steps"])
    ]
    mean_out = statistics.fmean(s["completion_tokens"] or 0 for s in steps)
    output = Range(
        min(mean_out, _quantile(per_episode, LOW_QUANTILE)),
        mean_out,
        max(mean_out, _quantile(per_episode, HIGH_QUANTILE)),
    )
    plans = sorted((plan for s in steps if (plan := s.get("plan"))), key=len)
    latencies = [s["latency_s"] for s in steps if not s.get("cache_hit") and s.get("latency_s")]
    return LikeRun(
        path=Path(run_dir),
        steps_per_episode=tuple(len(ep["steps"]) for ep in episodes),
        output_tokens_per_step=output,
        plan=plans[len(plans) // 2] if plans else None,
        latency_s=statistics.fmean(latencies) if latencies else None,
        config=dict(run.manifest.get("config") or {}),
        reasoning_share=sum(s.get("reasoning_tokens") or 0 for s in steps)
        / sum(s["completion_tokens"] or 0 for s in steps),
    )


def _cumulative(steps: Sequence[StepTokens], attr: str) -> list[float]:
    sums = [0.0]
    for s in steps:
        sums.append(sums[-1] + getattr(s, attr))
    return sums


def _at(sums: Sequence[float], k: float) -> float:
    """Tokens of the first k steps (k may be fractional); a walk that ended early stays at its end."""
    k = max(0.0, min(k, len(sums) - 1))
    whole = int(k)
    if whole == len(sums) - 1:
        return sums[whole]
    return sums[whole] + (k - whole) * (sums[whole + 1] - sums[whole])


# -- putting it together ---------------------------------------------------------------


def _price_notes(spec: ModelSpec) -> list[str]:
    if spec.cached_input_per_1m_usd is None and spec.input_per_1m_usd > 0:
        # The cached row still counts the shared prefix; say that it earns no discount here.
        return ["no cached-input price for this model: cached tokens are billed at the full input price"]
    return []


def _step_counts(config: RunConfig, like: LikeRun | None, episodes: Sequence[Episode], stop_after: int) -> Range:
    """Steps per episode: from --like, else from the annotated paths and the run's own flags."""
    cap = config.max_steps
    if like is not None:
        counts = [min(cap, k) for k in like.steps_per_episode]
        mean = statistics.fmean(counts)
        return Range(min(mean, _quantile(counts, LOW_QUANTILE)), mean, max(mean, _quantile(counts, HIGH_QUANTILE)))
    earliest = min(cap, stop_after + 1)
    route = statistics.fmean(min(cap, max(earliest, len(ep.gt_path))) for ep in episodes)
    return Range(float(earliest), route, float(cap))


def estimate_run(
    run: RunConfig,
    *,
    like: Path | None = None,
    latency_guess_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Estimate:
    """Estimate calls, tokens, cost and wall time of the run `run` describes; nothing is sent or written.

    `like` is a finished run of a similar configuration; `latency_guess_s` the seconds a call takes.
    """
    if latency_guess_s is not None and not latency_guess_s > 0:
        raise ConfigError(f"--latency-guess must be a positive number of seconds, got {latency_guess_s:g}")
    spec = offline_model(run, purpose="--dry-run estimates")
    # The run's own selection (--episodes-file, --episodes, --limit, --shard), so the estimate is of what would run.
    run = resolve_episodes_file(run)
    data_dir = resolve_data_dir(run.data_dir, split=run.split)
    episodes, _ = select_run_episodes(run, data_dir)
    tokenizer = tokenizer_for(spec.model)
    like_run = read_like_run(like) if like is not None else None
    backend = DryBackend(tokenizer, (like_run.plan if like_run and like_run.plan else DEFAULT_PLAN))
    built = offline_agent(run, spec, data_dir, backend, dry_image, read_images=False)
    backend.dry_reply = built.dry_reply
    agent, stop_after = built.agent, built.stop_after
    if built.step_limit is not None and built.step_limit < run.max_steps:
        run = replace(run, max_steps=built.step_limit)  # the agent stops itself before --max-steps
    notes = [*built.notes, *_price_notes(spec), *([tokenizer.note] if tokenizer.note else [])]
    if like_run is not None:
        # An agent without MapGPT's prompt flags has none of them in its identity: compare what both hold.
        identity = run.agent.identity()
        differs = sorted(
            k
            for k in ("llm", "agent", "agent_options", "observations", "output", "map", "planning")
            if like_run.config.get(k) != identity.get(k)
        )
        if differs:
            notes.append(f"--like {like_run.path} differs in: {', '.join(differs)}")
    steps = _step_counts(run, like_run, episodes, stop_after)
    output_per_step = like_run.output_tokens_per_step if like_run else Range(*DEFAULT_OUTPUT_TOKENS_PER_STEP)
    totals = {name: 0.0 for name in ("in_low", "in_exp", "in_high", "cached_low", "cached_exp", "calls_exp")}
    calls_low = calls_high = 0.0
    ground_calls = 0
    for number, episode in enumerate(episodes, start=1):
        scan = load_scan(data_dir, episode.scan)
        if like_run is not None:
            ks = [float(min(k, run.max_steps)) for k in like_run.steps_per_episode]
        else:
            ks = [float(min(run.max_steps, max(stop_after + 1, len(episode.gt_path))))]
        # Each walk is built only as far as it is read: backtrack to the low step count,
        # explore to the high one, the route to the longest expected episode.
        lengths = {
            "backtrack": math.ceil(steps.low),
            "route": math.ceil(max(*ks, steps.low)),
            "explore": math.ceil(steps.high),
        }
        walks = {walk: walk_tokens(agent, backend, episode, scan, walk, lengths[walk]) for walk in WALKS}
        inputs = {w: _cumulative(walks[w], "input_tokens") for w in WALKS}
        cached_sums = {w: _cumulative(walks[w], "cached_tokens") for w in WALKS}
        # A step may make several requests (an agent's summaries, plan, history rewrite).
        call_sums = {w: _cumulative(walks[w], "calls") for w in WALKS}
        route_in, route_cached = inputs["route"], cached_sums["route"]
        # A walk that had to stop early (a dead end) makes fewer calls than k.
        totals["in_exp"] += statistics.fmean(_at(route_in, k) for k in ks)
        totals["cached_exp"] += statistics.fmean(_at(route_cached, k) for k in ks)
        totals["calls_exp"] += statistics.fmean(_at(call_sums["route"], k) for k in ks)
        # No walk bounds every episode: low and high take the extremes of the walks built that far.
        low_walks = ("backtrack", "route")
        high_walks = ("explore", "route") if lengths["route"] >= lengths["explore"] else ("explore",)
        lowest = min(low_walks, key=lambda w: _at(inputs[w], steps.low))
        totals["in_low"] += _at(inputs[lowest], steps.low)
        totals["cached_low"] += _at(cached_sums[lowest], steps.low)
        totals["in_high"] += max(_at(inputs[w], steps.high) for w in high_walks)
        calls_low += min(_at(call_sums[w], steps.low) for w in low_walks)
        calls_high += max(_at(call_sums[w], steps.high) for w in high_walks)
        grounded = ground_tokens(agent, backend, episode, scan, data_dir) if run.agent.grounding else None
        if grounded is not None:  # --grounding: one more request per episode, counted in every bound
            for key in ("in_low", "in_exp", "in_high"):
                totals[key] += grounded.input_tokens
            totals["calls_exp"] += 1
            calls_low += 1
            calls_high += 1
            ground_calls += 1
        if progress is not None:
            progress(number, len(episodes))
    calls = Range(calls_low, totals["calls_exp"], calls_high)
    if ground_calls:
        notes.append(
            f"--grounding: {ground_calls} grounding requests are included, each asked where the episode's path ends"
        )
    input_tokens = Range(totals["in_low"], totals["in_exp"], totals["in_high"])
    cached = Range(totals["cached_low"], totals["cached_exp"], 0.0)  # the high cost assumes no cache hit
    output_tokens = calls * output_per_step
    if not spec.price_known:
        notes.append(f"no price is known for {spec.model}: costs show as 0; give one with --prices FILE")
    if (spec.reasoning or run.agent.reasoning_effort is not None) and like_run is None:
        notes.append(
            "reasoning tokens are not estimated: a reasoning model's hidden tokens are billed as output and can "
            "be many times the reply; --like a finished run of this model counts them"
        )
    elif like_run is not None and like_run.reasoning_share:
        notes.append(f"output tokens include reasoning tokens ({like_run.reasoning_share:.0%} of them in --like's run)")
    latency = latency_guess_s or (like_run.latency_s if like_run and like_run.latency_s else DEFAULT_LATENCY_S)
    lanes = max(1, min(run.max_concurrency, len(episodes)))

    def wall_s(n_calls: float, n_tokens: float) -> float:
        seconds = n_calls * latency / lanes
        if run.client.rpm:
            seconds = max(seconds, n_calls / run.client.rpm * 60.0)
        if run.client.tpm:
            seconds = max(seconds, n_tokens / run.client.tpm * 60.0)
        return seconds

    def price_usd(input_: float, output: float, cached_input: float) -> float:
        return cost_usd(spec, round(input_), round(output), round(cached_input))

    return Estimate(
        episodes=len(episodes),
        calls=calls,
        input_tokens=input_tokens,
        cached_input_tokens=cached,
        output_tokens=output_tokens,
        cost_usd=Range.apply(price_usd, input_tokens, output_tokens, cached),
        wall_time_s=Range.apply(wall_s, calls, input_tokens + output_tokens),
        steps_per_episode=steps,
        output_tokens_per_step=output_per_step,
        # What the figures rest on:
        model=spec.model,
        tokenizer=tokenizer.encoding,
        price_known=spec.price_known,
        max_connections=run.max_concurrency,
        latency_s=latency,
        source=f"like {like_run.path}" if like_run else "defaults",
        notes=tuple(notes),
    )
