"""`mapgpt run`: evaluate an agent on a split and write a run directory (resumable)."""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from mapgpt_cli.agent.registry import legacy_llm_note
from mapgpt_cli.cli.options import CLIENT_FLAGS, DataDirOption, DatasetOption, QuietOption, SplitOption, client_options
from mapgpt_cli.cli.progress import counting_bar, waiting_text
from mapgpt_cli.cli.retry_lines import interrupted_retry_message, retry_notes
from mapgpt_cli.cli.score import render_run_summary
from mapgpt_cli.config import ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.ratelimit_headers import format_seconds
from mapgpt_cli.records import EpisodeRecord
from mapgpt_cli.report.usage import usage_lines
from mapgpt_cli.runs.execute import RunResult, execute_run, named_run_dir, run_dir_of
from mapgpt_cli.runs.retry import RetryInterrupted, retry_config
from mapgpt_cli.runs.runner import RunProgress
from mapgpt_cli.runs.store import has_saved_episodes
from mapgpt_cli.runs.usage import run_usage

if TYPE_CHECKING:
    from mapgpt_cli.llm.batching import RoundStatus

# Options that say what to do with the configuration rather than being part of it.
NOT_CONFIG_OPTIONS = ("retry_failed", "quiet", "dry_run", "like", "latency_guess", "output_format", "name")


def _stats_text(p: RunProgress) -> str:
    text = f"SR {p.sr:5.1f}  OSR {p.osr:5.1f}  NE {p.ne_m:5.2f} m"
    if p.prompt_tokens or p.completion_tokens:
        text += f"  tok {p.prompt_tokens + p.completion_tokens:,}"
        if p.cached_prompt_tokens:
            text += f" ({100.0 * p.cached_prompt_tokens / max(1, p.prompt_tokens):.0f}% in cached)"
        if p.reasoning_tokens:
            text += f" ({p.reasoning_tokens:,} reasoning)"
        text += f"  ${p.cost_usd:.2f}"
    return text


def _round_text(status: RoundStatus) -> str:
    """`round 3 in_progress 120/200` (with failures and the number of batches when there are any)."""
    text = f"round {status.round} {status.status}"
    if status.total:
        text += f" {status.completed}/{status.total}"
    if status.failed:
        text += f" ({status.failed} failed)"
    if status.batches > 1:
        text += f" in {status.batches} batches"
    return text


@client_options
def run_command(
    ctx: typer.Context,
    client: ClientConfig,
    split: str = SplitOption,
    dataset: str = DatasetOption,
    agent: str | None = typer.Option(
        None,
        "--agent",
        metavar="NAME",
        help="The agent: mapgpt (needs --llm), heuristic, oracle, random, stop, or an installed plug-in "
        "(`mapgpt agents`); default mapgpt, or the agent an old-style --llm NAME names.",
    ),
    agent_options: list[str] | None = typer.Option(
        None,
        "--agent-option",
        metavar="KEY=VALUE",
        help="One of the agent's own options (repeatable; `mapgpt agents show NAME` lists them).",
    ),
    llm: str = typer.Option(
        "heuristic",
        "--llm",
        help="The model: an alias (gpt-4o, gpt-4v, gpt-4, gpt-4.1, gpt-5.1, o3, ...) or openai:<model>. "
        "heuristic (the default), oracle, random and stop still name those agents: use --agent.",
    ),
    limit: int | None = typer.Option(None, "--limit", help="Run only the first N episodes of the split."),
    episode_ids: str | None = typer.Option(None, "--episodes", help="Comma-separated instruction ids to run."),
    episodes_file: Path | None = typer.Option(
        None,
        "--episodes-file",
        help="R2R-format annotation file whose episodes to run (scored against its paths), or a JSON list of ids.",
    ),
    shard: str | None = typer.Option(
        None,
        "--shard",
        metavar="I/N",
        help="Run part I of N of the selected episodes (disjoint, balanced; combine with `mapgpt score --merge`).",
    ),
    max_concurrency: int = typer.Option(8, "--max-connections", help="Episodes (and so requests) in flight at once."),
    out: Path | None = typer.Option(
        None,
        "--out",
        help="Run directory (default: runs/<dataset>-<split>-<llm>[-seed<N>]-<config hash>[-<selection>]).",
    ),
    name: str | None = typer.Option(None, "--name", help="Name the run directory runs/NAME (instead of --out)."),
    data_dir: Path | None = DataDirOption,
    max_tokens: int = typer.Option(1000, "--max-tokens", help="Completion token limit per call."),
    observations: str | None = typer.Option(
        None, "--observations", help="images (one-stage) or text (two-stage); default from --llm."
    ),
    output: str | None = typer.Option(None, "--output", help="Reply format: text or json; default from --llm."),
    map_mode: str = typer.Option("topological", "--map", help="Map in the prompt: none, coordinate or topological."),
    planning: str = typer.Option(
        "adaptive", "--planning", help="none, action (unexplored places join the actions) or adaptive."
    ),
    stop_after: int = typer.Option(3, "--stop-after", help="Offer the stop option only from this step on."),
    max_steps: int = typer.Option(15, "--max-steps", help="Decisions per episode before it ends."),
    images_dir: Path | None = typer.Option(
        None, "--images", help="Observation images DIR/<scan>/<viewpoint>/<view index>.jpg."
    ),
    captions_file: Path | None = typer.Option(
        None, "--captions", help="Scene captions JSON for text observations (format: docs/views.md)."
    ),
    image_limit: int | None = typer.Option(None, "--image-limit", help="Most images per request (default from --llm)."),
    image_overflow: str = typer.Option(
        "describe",
        "--image-overflow",
        help="Past --image-limit: describe the other places in text, or stop the episode (the official GPT-4o code).",
    ),
    objects: str | None = typer.Option(
        None,
        "--objects",
        help="Objects in the text: captions, annotations (REVERIE ground truth) or none; "
        "default annotations for REVERIE, --split demo and --llm heuristic, captions for R2R.",
    ),
    prompts_file: Path | None = typer.Option(
        None,
        "--prompts",
        help="Prompt template (TOML) for the wording; default mapgpt's own (see `mapgpt prompts`).",
    ),
    cost_limit_usd: float | None = typer.Option(
        None, "--cost-limit", help="Stop starting new episodes once this many USD are spent."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the random agent."),
    reasoning_effort: str | None = typer.Option(
        None,
        "--reasoning-effort",
        metavar="EFFORT",
        help="minimal, low, medium or high: sent as reasoning_effort to a reasoning model (gpt-5.x, o-series).",
    ),
    subset_seed: int = typer.Option(0, "--subset-seed", help="Seed of the 72scenes / val_unseen_500 sampling."),
    reverie_spl: str = typer.Option(
        "annotated", "--reverie-spl", help="REVERIE SPL against the annotated path (DUET) or the shortest distance."
    ),
    retry_failed: Path | None = typer.Option(
        None, "--retry-failed", help="Re-run only the episodes of RUN that ended with an API error or a parse failure."
    ),
    batch: bool = typer.Option(
        False, "--batch", help="Send the model calls through the OpenAI Batch API (half price, lockstep rounds)."
    ),
    batch_poll_s: float = typer.Option(30.0, "--batch-poll", help="Seconds between two looks at a batch in flight."),
    quiet: bool = QuietOption,
    dry_run: bool = typer.Option(
        False, "--dry-run", help="Estimate calls, tokens, cost and time; send nothing, write nothing."
    ),
    like: Path | None = typer.Option(
        None, "--like", help="With --dry-run: a finished run of a similar setup (steps, reply tokens, latency)."
    ),
    latency_guess: float | None = typer.Option(
        None, "--latency-guess", help="With --dry-run: seconds per call (default: from --like, else 5)."
    ),
    output_format: str = typer.Option("table", "--format", help="With --dry-run: table or json."),
) -> None:
    """Run an agent over a split and write manifest.json, episodes.jsonl and summary.json."""
    # Each parameter is named after its config field; the config converts and checks the values.
    skip = (*NOT_CONFIG_OPTIONS, *CLIENT_FLAGS)
    config = replace(RunConfig.from_flags({k: v for k, v in ctx.params.items() if k not in skip}), client=client)
    if name is not None:
        config = replace(config, out=named_run_dir(name, out=out))
    if dry_run:
        # Deferred for start-up time only: a run never loads the tokenizer or the estimate.
        from mapgpt_cli.report.estimate import FORMATS as ESTIMATE_FORMATS
        from mapgpt_cli.report.estimate import estimate_json, render_estimate
        from mapgpt_cli.runs.estimate import estimate_run

        if retry_failed is not None:
            raise ConfigError("--dry-run estimates a new run; drop --retry-failed")
        if output_format not in ESTIMATE_FORMATS:
            raise ConfigError(f"--format must be one of {', '.join(ESTIMATE_FORMATS)}, got {output_format!r}")
        estimate = estimate_run(config, like=like, latency_guess_s=latency_guess)
        if output_format == "json":
            typer.echo(estimate_json(estimate))
        else:
            Console(highlight=False, width=None if Console().is_terminal else 120).print(render_estimate(estimate))
        return
    if like is not None or latency_guess is not None:
        raise ConfigError("--like and --latency-guess only go with --dry-run")
    if retry_failed is not None:
        # A server flag given now overrides the one the run recorded; a default does not.
        given = [name for name in CLIENT_FLAGS if _from_command_line(ctx, name)]
        run_given = [name for name in ctx.params if name not in skip and _from_command_line(ctx, name)]
        config = retry_config(config, retry_failed, flags_given=given, run_flags_given=run_given)
    console = Console(stderr=True)
    try:
        result = _execute_with_progress(config, console, quiet)
    except KeyboardInterrupt as exc:
        # Typer would turn Ctrl-C into a silent exit 130; say what was kept and how to go on.
        run_dir = run_dir_of(config)
        # A run stopped before its first episode finished leaves no folder behind: say so, not where it is.
        message = (
            interrupted_retry_message(exc.tally, run_dir)
            if isinstance(exc, RetryInterrupted)
            else f"interrupted: finished episodes are saved in {run_dir}; run the same command to resume"
            if has_saved_episodes(run_dir)
            else "interrupted before any episode finished: nothing was saved; run the same command to start again"
        )
        typer.secho(message, err=True, fg="yellow")
        raise typer.Exit(130) from None
    stdout = Console(highlight=False, width=None if console.is_terminal else 200)
    stdout.print(render_run_summary(result.run, reverie_spl=config.reverie_spl.value))
    usage = run_usage(result.summary)
    for line in usage_lines(usage) if usage is not None else []:
        stdout.print(line, soft_wrap=True, markup=False)
    run = result.summary.get("run", {})
    notes = [*agent_notes(config, llm_given=_from_command_line(ctx, "llm")), f"run directory: {result.run_dir}"]
    if "objects" in config.agent.spec.run_flags and config.agent.objects is not None:  # graph-only agents see none
        notes.append(f"objects: {config.agent.objects.describe(config.agent.captions_file, split=config.split)}")
    if result.progress.skipped:
        notes.append(f"resumed: {result.progress.skipped} episodes were already finished")
    if config.retry_failed:
        notes.extend(retry_notes(result.retry))
    failed = [f"{run['api_errors']} with an API error"] if run.get("api_errors") else []
    if run.get("parse_fallback_episodes"):
        failed.append(f"{run['parse_fallback_episodes']} with an unparseable reply (the paper's fallback was taken)")
    if failed:
        first_count = run.get("api_errors") or run["parse_fallback_episodes"]
        noun = "episode" if first_count == 1 else "episodes"
        notes.append(
            f"{noun} ended: {' and '.join(failed)}; re-run them with `mapgpt run --retry-failed {result.run_dir}`"
        )
    notes.extend(request_notes(run))
    llm_stats = run.get("llm") or {}
    if llm_stats.get("rate_limited") or llm_stats.get("rate_limit_wait_s", 0) >= 1:
        share = llm_stats.get("rate_limited", 0) / max(1, llm_stats.get("http_calls", 0))
        notes.append(
            f"rate limits: {_answers_were_429(llm_stats.get('rate_limited', 0))} ({share:.1%} of the requests); "
            f"requests were held back {format_seconds(llm_stats.get('rate_limit_wait_s', 0.0))} in all"
        )
    if run.get("image_limit_episodes"):
        notes.append(f"{run['image_limit_episodes']} episodes ended at the image limit (--image-overflow stop)")
    if run.get("stopped_by_cost_limit"):
        notes.append(
            f"stopped starting episodes at the cost limit (${run['cost_usd']:.2f} spent); the same command continues"
        )
    if result.run.episodes:
        first = result.run.episodes[0]["instr_id"]
        # A test split has no goals to score against: its results go to the leaderboard.
        scoring = (
            f"mapgpt export {result.run_dir} --out submission.json"
            if config.split == "test"
            else f"mapgpt score {result.run_dir}"
        )
        notes.append(f"next: `{scoring}` or `mapgpt replay {first} --run {result.run_dir} --png {first}.png`")
    for note in notes:
        console.print(note, soft_wrap=True, markup=False, highlight=False)  # paths stay whole and literal


def agent_notes(config: RunConfig, *, llm_given: bool) -> list[str]:
    """Notes on how --llm was read: an agent's name given as the model, or a model an agent without one ignores."""
    if not llm_given:
        return []
    note = legacy_llm_note(config.agent.llm)
    if note is not None:
        return [note]
    if config.agent.model is None:
        return [f"note: --agent {config.agent.agent_name} needs no model; --llm {config.agent.llm} is not used"]
    return []


def _answers_were_429(count: int) -> str:
    return "1 answer was 429" if count == 1 else f"{count} answers were 429"


def request_notes(run: Mapping[str, Any]) -> list[str]:
    """Closing lines on how the requests were sent: parameters the server refused, greedy or not."""
    notes = []
    request = run.get("request") or {}
    if request.get("adapted"):
        notes.append(f"the model server refused some request parameters; sent instead: {'; '.join(request['adapted'])}")
    if request.get("temperature") == "omitted":
        notes.append(
            "temperature was not sent (the model takes only its default), so this run is not greedy: "
            "a rerun without the cache may choose differently"
        )
    return notes


def _from_command_line(ctx: typer.Context, name: str) -> bool:
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def _execute_with_progress(config: RunConfig, console: Console, quiet: bool) -> RunResult:
    # A bar is for a person watching; in a pipe or a log it would only be a stale last frame.
    if quiet or not console.is_terminal:
        return execute_run(config)
    pending: list[Callable[[], tuple[int, float]]] = []  # the client's, once the run has started
    progress = counting_bar(console, "{task.description}", live=lambda: waiting_text(pending[0]()) if pending else "")
    # Shown from the start; its total is known once the episodes are selected.
    task_id = progress.add_task(config.agent.run_label(), total=None, stats="")

    def on_start(p: RunProgress, run_dir: Path) -> None:
        progress.update(task_id, total=p.total)
        if p.pending is not None:
            pending.append(p.pending)

    shown: dict[str, Any] = {"progress": None, "hold": ""}

    def show_stats() -> None:
        p = shown["progress"]
        progress.update(task_id, stats=(_stats_text(p) if p is not None else "") + shown["hold"])

    def on_episode(line: EpisodeRecord, p: RunProgress) -> None:
        shown["progress"] = p
        progress.update(task_id, completed=p.done)
        show_stats()

    def on_hold(wait_s: float) -> None:
        shown["hold"] = f"  [yellow]rate limit: holding requests {format_seconds(wait_s)}[/]" if wait_s > 0 else ""
        show_stats()

    def on_batch(status: RoundStatus) -> None:
        progress.update(task_id, description=f"{config.agent.run_label()} {_round_text(status)}")

    with progress:
        try:
            result = execute_run(
                config,
                on_episode=on_episode,
                on_start=on_start,
                on_batch=on_batch if config.batch else None,
                on_hold=on_hold,
            )
        except BaseException:
            # The one-line error (or "interrupted") says what happened; a stale bar above it is noise.
            progress.live.transient = True
            raise
        progress.update(task_id, completed=result.progress.done, stats=_stats_text(result.progress))
    return result


# `mapgpt run --help` groups its options in these panels (in this order); every option has one.
RUN_PANELS: dict[str, tuple[str, ...]] = {
    "Data and episodes": (
        "split", "dataset", "data_dir", "limit", "episode_ids", "episodes_file", "shard", "subset_seed", "reverie_spl",
    ),
    "Agent and prompts": (
        "agent", "agent_options", "llm", "observations", "output", "map_mode", "planning", "stop_after", "max_steps", "images_dir",
        "captions_file", "image_limit", "image_overflow", "objects", "seed", "prompts_file",
    ),
    "Model and server": (
        "base_url", "api_key_env", "max_tokens", "reasoning_effort", "timeout_s", "connect_timeout_s", "max_attempts",
        "max_retry_time_s", "system_message", "batch", "batch_poll_s",
    ),
    "Limits and cost": (
        "max_concurrency", "rpm", "tpm", "rate_limit_wait_s", "cost_limit_usd", "prices_file", "dry_run", "like", "latency_guess",
        "output_format",
    ),
    "Output and cache": ("out", "name", "cache_mode", "cache_dir", "retry_failed", "quiet"),
}  # fmt: skip


def _set_panels(command: Any) -> None:
    """Put each option of `command` in its RUN_PANELS panel, the options listed panel by panel."""
    panel_of = {name: panel for panel, names in RUN_PANELS.items() for name in names}
    order = {name: k for k, name in enumerate(n for names in RUN_PANELS.values() for n in names)}
    signature = inspect.signature(command)
    parameters = []
    for parameter in signature.parameters.values():
        if parameter.name in panel_of and hasattr(parameter.default, "rich_help_panel"):
            # A copy: options shared with other commands (--data-dir, --quiet, the client's) keep their panels.
            option = copy.copy(parameter.default)
            option.rich_help_panel = panel_of[parameter.name]
            parameter = parameter.replace(default=option)
        parameters.append(parameter)
    # Rich shows the panels in the order their first option comes; the options are keyword-only after ctx.
    ranked = sorted(parameters, key=lambda p: order.get(p.name, -1))
    command.__signature__ = signature.replace(parameters=ranked)


def register(app: typer.Typer) -> None:
    _set_panels(run_command)
    app.command("run")(run_command)
