"""`mapgpt run`: evaluate an agent on a split and write a run directory (resumable)."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from mapgpt_cli.agent.registry import legacy_llm_note
from mapgpt_cli.cli.config_options import options_of, takes_options
from mapgpt_cli.cli.options import CLIENT_FLAGS, quiet_option
from mapgpt_cli.cli.progress import counting_bar, waiting_text
from mapgpt_cli.cli.retry_lines import interrupted_retry_message, retry_notes
from mapgpt_cli.cli.score import render_run_summary
from mapgpt_cli.config import LIMITS_PANEL, OUTPUT_PANEL, PANELS, AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.ratelimit_headers import format_seconds
from mapgpt_cli.records import EpisodeRecord
from mapgpt_cli.report.usage_lines import usage_lines
from mapgpt_cli.runs.execute import RunResult, execute_run, named_run_dir, run_dir_of
from mapgpt_cli.runs.retry_failed import RetryInterrupted, retry_config
from mapgpt_cli.runs.run_usage import run_usage
from mapgpt_cli.runs.runner import RunProgress
from mapgpt_cli.runs.store import has_saved_episodes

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


# Every flag that configures the run, generated from its config field (config.py), in its help panel.
RUN_OPTIONS = options_of(ClientConfig, AgentConfig, RunConfig, panels=True)


@takes_options(RUN_OPTIONS, "flags")
def run_command(
    ctx: typer.Context,
    flags: dict[str, Any],
    name: str | None = typer.Option(
        None, "--name", help="Name the run directory runs/NAME (instead of --out).", rich_help_panel=OUTPUT_PANEL
    ),
    retry_failed: Path | None = typer.Option(
        None,
        "--retry-failed",
        help="Re-run only the episodes of RUN that ended with an API error or a parse failure.",
        rich_help_panel=OUTPUT_PANEL,
    ),
    quiet: bool = quiet_option(OUTPUT_PANEL),
    dry_run: bool = typer.Option(
        False,
        "--dry-run",
        help="Estimate calls, tokens, cost and time; send nothing, write nothing.",
        rich_help_panel=LIMITS_PANEL,
    ),
    like: Path | None = typer.Option(
        None,
        "--like",
        help="With --dry-run: a finished run of a similar setup (steps, reply tokens, latency).",
        rich_help_panel=LIMITS_PANEL,
    ),
    latency_guess: float | None = typer.Option(
        None,
        "--latency-guess",
        help="With --dry-run: seconds per call (default: from --like, else 5).",
        rich_help_panel=LIMITS_PANEL,
    ),
    output_format: str = typer.Option(
        "table", "--format", help="With --dry-run: table or json.", rich_help_panel=LIMITS_PANEL
    ),
) -> None:
    """Run an agent over a split and write manifest.json, episodes.jsonl and summary.json."""
    # Each flag is named after its config field; the config converts and checks the values.
    config = RunConfig.from_flags(flags)
    if name is not None:
        config = replace(config, out=named_run_dir(name, out=flags["out"]))
    if dry_run:
        # Deferred for start-up time only: a run never loads the tokenizer or the estimate.
        from mapgpt_cli.report.dry_run_table import FORMATS as ESTIMATE_FORMATS
        from mapgpt_cli.report.dry_run_table import estimate_json, render_estimate
        from mapgpt_cli.runs.dry_run import estimate_run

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
        given = [flag for flag in CLIENT_FLAGS if _from_command_line(ctx, flag)]
        run_given = [flag for flag in flags if flag not in CLIENT_FLAGS and _from_command_line(ctx, flag)]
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


def _panels(command: Any) -> dict[str, tuple[str, ...]]:
    """The options of `command` by help panel, in the order `--help` shows them."""
    panels: dict[str, list[str]] = {panel: [] for panel in PANELS}
    for parameter in inspect.signature(command).parameters.values():
        panel = getattr(parameter.default, "rich_help_panel", None)
        if panel is not None:
            panels[panel].append(parameter.name)
    return {panel: tuple(names) for panel, names in panels.items()}


# `mapgpt run --help` groups its options in these panels (config.PANELS, in that order); every option has one.
RUN_PANELS = _panels(run_command)


def register(app: typer.Typer) -> None:
    app.command("run")(run_command)
