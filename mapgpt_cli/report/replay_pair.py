"""`mapgpt replay EP --run RUN --against RUN2`: one episode of two runs side by side, the first differing step marked.

Both runs must be over the same dataset and split; each side carries its outcome class
(`mapgpt_cli.eval.outcomes`), so that a fixed or broken episode of `mapgpt analyze` can be read
step by step from the step at which the two runs part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from rich.console import Group
from rich.markup import escape
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.outcomes import EpisodeOutcome, classify_episode, first_difference, moves
from mapgpt_cli.report.replay import EpisodeReplay, ReplayInputs, StepView, build_replay, load_replay
from mapgpt_cli.runs.manifest import agent_label

_SHORT_ID = 8  # viewpoint ids are shortened to this many characters in the narrow columns


@dataclass(frozen=True)
class ReplaySide:
    """One run's view of the episode."""

    name: str
    run_dir: Path
    replay: EpisodeReplay
    outcome: EpisodeOutcome


@dataclass(frozen=True)
class PairedReplay:
    """The episode in two runs and the first step at which their decisions differ (None: they never do)."""

    left: ReplaySide
    right: ReplaySide
    first_difference: int | None


def _side(inputs: ReplayInputs, name: str) -> ReplaySide:
    replay = build_replay(inputs.scan, inputs.episode, inputs.line, agent=agent_label(inputs.manifest))
    return ReplaySide(name, inputs.run_dir, replay, classify_episode(inputs.scan, inputs.episode, inputs.line))


def load_paired_replay(
    instr_id: str, run_dir: Path | None, against: Path, data_dir: Path | None = None
) -> tuple[PairedReplay, tuple[str, ...]]:
    """Both runs' replays of one episode, classified and compared; also the warnings met reading them."""
    left = load_replay(instr_id, run_dir=run_dir, data_dir=data_dir)
    right = load_replay(instr_id, run_dir=against, data_dir=data_dir)
    where = [(i.manifest.get("dataset"), i.manifest.get("split")) for i in (left, right)]
    if where[0] != where[1]:
        raise ConfigError(
            f"run {right.run_dir} is {' '.join(map(str, where[1]))} but run {left.run_dir} is "
            f"{' '.join(map(str, where[0]))}; --against needs a run of the same dataset and split"
        )
    names = [i.run_dir.resolve().name or str(i.run_dir) for i in (left, right)]
    if names[0] == names[1]:
        names = [str(left.run_dir), str(right.run_dir)]
    step = first_difference(moves(left.line), moves(right.line))
    pair = PairedReplay(_side(left, names[0]), _side(right, names[1]), step)
    return pair, left.notes + right.notes


def _metres(value: float | None) -> str:
    if value is None:
        return "-"
    return "unreachable" if math.isinf(value) else f"{value:.2f} m"


def _action(step: StepView | None) -> Text:
    if step is None:
        return Text("(ended)", style="dim")
    label = f"{step.action_label}. " if step.action_label else ""
    text = Text(f"{label}{step.action}")
    # Calibration agents name the viewpoint in the action already ("go forward to <viewpoint>").
    if step.moved_to and not all(vp in step.action for vp in step.moved_to):
        text.append("  -> " + " -> ".join(vp[:_SHORT_ID] for vp in step.moved_to), style="dim")
    if step.parse_status.startswith("fallback"):
        text.append(f"  [{step.parse_status}]", style="yellow")
    if step.error:
        text.append(f"  error: {step.error}", style="red")
    return text


def _summary(side: ReplaySide) -> Text:
    o = side.outcome
    style = "green" if o.outcome == "success" else "red"
    text = Text.assemble((side.name, "bold"), f" ({side.replay.agent}): ", (o.outcome, style))
    if o.tags:
        text.append(f"  tags {', '.join(o.tags)}")
    left = "never" if o.left_route_step is None else f"step {o.left_route_step}"
    closest = "the start" if o.closest_step is None else f"step {o.closest_step}"
    text.append(f"  left the route: {left}; closest {_metres(o.closest_m)} at {closest}; final {_metres(o.final_m)}")
    return text


def render_paired_replay(pair: PairedReplay) -> Group:
    """The header (instruction, both runs' classes), then one row per step with both runs' actions."""
    left, right = pair.left, pair.right
    header = Group(
        Text("Instruction", style="bold"),
        Text(left.replay.instruction),
        Text(""),
        _summary(left),
        _summary(right),
        Text(
            "the two runs take the same decisions at every step"
            if pair.first_difference is None
            else f"the two runs first differ at step {pair.first_difference} (marked >)"
        ),
    )
    goal = "nearest goal" if left.replay.is_reverie else "goal"
    table = Table(title=f"Steps (distance to the {goal} after each step)", title_justify="left")
    table.add_column("step", justify="right", no_wrap=True)
    for side in (left, right):
        table.add_column(side.name, overflow="fold")
        table.add_column("after", justify="right", no_wrap=True)
    count = max(len(left.replay.steps), len(right.replay.steps))
    for k in range(count):
        a = left.replay.steps[k] if k < len(left.replay.steps) else None
        b = right.replay.steps[k] if k < len(right.replay.steps) else None
        marked = k == pair.first_difference
        table.add_row(
            Text(f"> {k}" if marked else str(k), style="bold yellow" if marked else ""),
            _action(a),
            _metres(a.distance_after_m if a else None),
            _action(b),
            _metres(b.distance_after_m if b else None),
            style="on grey15" if marked else None,
        )
    title = f"[bold]{escape(left.replay.instr_id)}[/bold]  {escape(left.replay.scan)} ({escape(left.replay.dataset)})"
    return Group(Panel(header, title=title, title_align="left"), table)
