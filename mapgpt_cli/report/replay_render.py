"""Lay out one episode's replay for the terminal as rich renderables, without printing anything."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from rich.console import Group, RenderableType
from rich.markup import escape
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from mapgpt_cli.report.replay import EpisodeReplay, StepView

# Prompt sections shown under every step, then the extra ones of --full; "task" (the system
# message, the same at every step) and "instruction" (shown once at the top) are never repeated.
STEP_SECTIONS: tuple[tuple[str, str], ...] = (
    ("trajectory", "Trajectory"),
    ("map", "Map"),
    ("supplementary", "Supplementary Info"),
    ("surroundings", "Surroundings"),
    ("action_options", "Action options"),
)
FULL_SECTIONS: tuple[tuple[str, str], ...] = (
    ("history", "History"),
    ("previous_planning", "Previous Planning"),
    ("images", "Images"),
)

# (metrics key, label, unit); keys the metrics module adds later are shown after these, as they come.
METRIC_ROWS: tuple[tuple[str, str, str], ...] = (
    ("nav_error", "navigation error", "m"),
    ("oracle_error", "oracle error", "m"),
    ("success", "success", ""),
    ("oracle_success", "oracle success", ""),
    ("spl", "SPL", ""),
    ("trajectory_length", "trajectory length", "m"),
    ("shortest_path_length", "reference path length", "m"),
    ("steps", "moves", ""),
    ("ndtw", "nDTW", ""),
    ("sdtw", "sDTW", ""),
    ("cls", "CLS", ""),
    ("backtracked", "backtracked", ""),
    ("backtrack_corrected", "backtrack corrected", ""),
    ("final_viewpoint", "final viewpoint", ""),
)
_METRIC_SKIP = {"instr_id", "scan", "dataset"}


# -- rendering -----------------------------------------------------------------------------------


def _metres(value: float | None) -> str:
    if value is None:
        return "-"
    return "unreachable" if math.isinf(value) else f"{value:.2f} m"


def _delta(before: float | None, after: float | None) -> str:
    if before is None or after is None or math.isinf(before) or math.isinf(after) or before == after:
        return ""
    return f" ({after - before:+.2f} m)"


def _goal_label(replay: EpisodeReplay) -> str:
    return "nearest goal" if replay.is_reverie else "goal"


def _header(replay: EpisodeReplay) -> Panel:
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold")
    grid.add_column()
    status_style = "green" if replay.status == "ok" else "red"
    grid.add_row("scan", Text(f"{replay.scan}  ({replay.dataset})"))
    grid.add_row("agent", Text.assemble(replay.agent, "  status ", (replay.status, status_style)))
    grid.add_row("start", Text(replay.start_viewpoint))
    if replay.target:
        grid.add_row("target", Text(replay.target))
    if replay.objects:
        grid.add_row("objects", Text(replay.objects))
    if not replay.goal_viewpoints:
        grid.add_row("goal", "none (this split has no ground truth)")
    elif replay.is_reverie:
        shown = ", ".join(replay.goal_viewpoints[:4]) + (" ..." if len(replay.goal_viewpoints) > 4 else "")
        grid.add_row("goals", Text(f"{len(replay.goal_viewpoints)} viewpoints see the target: {shown}"))
    else:
        grid.add_row("goal", Text(replay.goal_viewpoints[0]))
    if replay.goal_viewpoints:
        grid.add_row(f"start to {_goal_label(replay)}", _metres(replay.start_distance_m))
    if replay.error:
        grid.add_row("error", Text(replay.error, style="red"))
    body = Group(Text("Instruction", style="bold"), Text(replay.instruction), Text(""), grid)
    return Panel(body, title=f"[bold]{escape(replay.instr_id)}[/bold]", title_align="left")


def _options_text(options: str, label: str | None) -> Text:
    """The action options with the chosen one highlighted."""
    text = Text()
    for k, row in enumerate(options.splitlines()):
        chosen = label is not None and row.startswith(f"{label}. ")
        text.append(("> " if chosen else "  ") + row, style="bold green" if chosen else "")
        if k < len(options.splitlines()) - 1:
            text.append("\n")
    return text


def _model_line(step: StepView) -> Text:
    parts: list[tuple[str, str]] = []
    parse_style = (
        "green" if step.parse_status == "ok" else ("yellow" if step.parse_status.startswith("fallback") else "")
    )
    parts.append((f"parse {step.parse_status}", parse_style))
    if step.prompt_tokens is not None or step.completion_tokens is not None:
        parts.append((f"tokens {step.prompt_tokens or 0} + {step.completion_tokens or 0}", ""))
    parts.append((f"latency {step.latency_s:.2f} s", ""))
    if step.cache_hit is not None:
        parts.append(("cache hit" if step.cache_hit else "cache miss", "cyan" if step.cache_hit else ""))
    if step.cost_usd:
        parts.append((f"${step.cost_usd:.4f}", ""))
    if step.retries:
        parts.append((f"retries {step.retries}", "yellow"))
    text = Text()
    for k, (chunk, style) in enumerate(parts):
        if k:
            text.append("  |  ")
        text.append(chunk, style=style)
    return text


def _where(step: StepView) -> str:
    return f"{step.viewpoint} (Place {step.place_id})" if step.place_id is not None else step.viewpoint


def _action_text(step: StepView) -> Text:
    label = f"{step.action_label}. " if step.action_label else ""
    text = Text(f"{label}{step.action}", style="bold")
    # Calibration agents name the viewpoint in the action already ("go to <viewpoint>").
    if step.moved_to and not all(vp in step.action for vp in step.moved_to):
        text.append("  ->  " + " -> ".join(step.moved_to))
    return text


def _step_panel(step: StepView, replay: EpisodeReplay, full: bool) -> Panel:
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold", no_wrap=True)
    grid.add_column(overflow="fold")
    grid.add_row("viewpoint", Text(_where(step)))
    for key, label in STEP_SECTIONS + (FULL_SECTIONS if full else ()):
        if key in step.sections:
            value = step.sections[key]
            grid.add_row(label, _options_text(value, step.action_label) if key == "action_options" else Text(value))
    if step.thought:
        grid.add_row("Thought", Text(step.thought, style="italic"))
    if step.plan:
        grid.add_row("Plan", Text(step.plan))
    if full and step.raw_reply is not None:
        grid.add_row("Reply", Text(step.raw_reply, style="dim"))
    for key, value in step.extra.items():  # an agent's own fields, as it logged them
        grid.add_row(str(key), Text(value if isinstance(value, str) else json.dumps(value, ensure_ascii=False)))
    grid.add_row("Action", _action_text(step))
    grid.add_row("Model", _model_line(step))
    if step.error:
        grid.add_row("Error", Text(step.error, style="red"))
    if replay.goal_viewpoints:
        # After the move, as the calibration table says: the panel shows where the step was decided.
        grid.add_row(
            f"to {_goal_label(replay)} after",
            _metres(step.distance_after_m) + _delta(step.distance_before_m, step.distance_after_m),
        )
    title = f"[bold]step {step.step}[/bold]"
    if step.distance_after_m is not None:
        title += f"  {_metres(step.distance_after_m)} to {_goal_label(replay)} after the move"
    return Panel(grid, title=title, title_align="left", border_style="red" if step.error else "blue")


def _steps_table(replay: EpisodeReplay) -> Table:
    """Calibration agents: one compact row per step."""
    table = Table(title="Steps", title_justify="left")
    table.add_column("step", justify="right")
    table.add_column("viewpoint", overflow="fold")
    table.add_column("action", overflow="fold")
    show_parse = any(step.parse_status != "n/a" for step in replay.steps)
    if show_parse:
        table.add_column("parse")
    if replay.goal_viewpoints:
        table.add_column(f"to {_goal_label(replay)} after", justify="right")
        table.add_column("change", justify="right")
    for step in replay.steps:
        row: list[str | Text] = [str(step.step), Text(_where(step)), _action_text(step)]
        if show_parse:
            row.append(str(step.parse_status))
        if replay.goal_viewpoints:
            change = _delta(step.distance_before_m, step.distance_after_m).strip(" ()")
            row += [_metres(step.distance_after_m), change]
        table.add_row(*row)
    return table


def _metric_value(value: Any, unit: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.2f} m" if unit == "m" else f"{value:.3f}"
    return str(value)


def _metrics_table(replay: EpisodeReplay) -> RenderableType:
    table = Table(title="Episode metrics", title_justify="left", show_header=False)
    table.add_column(style="bold")
    table.add_column(justify="right")
    metrics: Mapping[str, Any] = replay.metrics or {}  # a record may hold keys of a later release
    if not metrics:
        table.add_row("scores", "not scored (this split has no ground truth)")
    listed = {key for key, _, _ in METRIC_ROWS}
    for key, label, unit in METRIC_ROWS:
        if key in metrics:
            table.add_row(label, Text(_metric_value(metrics[key], unit)))
    for key, value in metrics.items():
        if key not in listed and key not in _METRIC_SKIP:
            table.add_row(Text(key), Text(_metric_value(value, "")))
    table.add_row("decisions", str(len(replay.steps)))
    if replay.prompt_tokens or replay.completion_tokens:
        table.add_row("tokens", f"{replay.prompt_tokens:,} prompt + {replay.completion_tokens:,} completion")
        table.add_row("cost", f"${replay.cost_usd:.4f}")
    if replay.retries:
        table.add_row("retries", str(replay.retries))
    table.add_row("duration", f"{replay.duration_s:.2f} s")
    return table


def render_replay(replay: EpisodeReplay, *, full: bool = False) -> Group:
    """The terminal view: instruction, every step, then the metrics. `full` adds history, plans and replies."""
    parts: list[RenderableType] = [_header(replay)]
    if any(step.has_model_output for step in replay.steps):
        parts.extend(_step_panel(step, replay, full) for step in replay.steps)
    else:
        parts.append(_steps_table(replay))
    if not replay.steps:
        parts.append(Text("no steps were logged for this episode", style="yellow"))
    parts.append(_metrics_table(replay))
    return Group(*parts)
