"""Replay one finished episode of a run: its logged steps joined with the scan, as rich renderables.

`load_replay` finds the episode in a run directory and loads what the log does not hold (the
episode's ground truth and goals, the scan); `build_replay` computes the shortest-path distance to
the goal after every step (R2R: to the goal viewpoint; REVERIE: to the nearest goal viewpoint);
`render_replay` lays it out for the terminal without printing anything.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Group, RenderableType
from rich.markup import escape
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from mapgpt_cli.data.episodes import DEFAULT_SUBSET_SEED, Episode, load_episodes
from mapgpt_cli.data.objects import object_name
from mapgpt_cli.data.paths import DEMO_SPLIT, resolve_data_dir
from mapgpt_cli.errors import ConfigError, DataError
from mapgpt_cli.runs.store import EPISODES, MANIFEST, LoadedRun, TornLineWarning, load_run
from mapgpt_cli.sim.scan import Scan, load_scan

DEFAULT_RUNS_ROOT = Path("runs")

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

_NUMBER = re.compile(r"\d+")
_PLACE = re.compile(r"Place (\d+)")


# -- the replay record -------------------------------------------------------------------------


@dataclass(frozen=True)
class StepView:
    """One logged decision, with where it left the agent and how far that is from the goal."""

    step: int
    viewpoint: str
    place_id: int | None  # the current place's id in the prompt's map (None without a prompt)
    action: str
    action_label: str | None
    moved_to: tuple[str, ...]
    end_viewpoint: str  # where the agent stands after this step
    distance_before_m: float | None  # shortest-path distance to the goal before / after the step
    distance_after_m: float | None
    parse_status: str
    sections: dict[str, str] = field(default_factory=dict)  # the prompt's sections; empty for calibration agents
    thought: str | None = None
    plan: str | None = None
    raw_reply: str | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0
    cache_hit: bool | None = None
    cost_usd: float = 0.0
    retries: int = 0
    error: str | None = None

    @property
    def has_model_output(self) -> bool:
        """True when the step came from a model (prompt, reply) or ended in an API error."""
        return bool(self.sections) or self.raw_reply is not None or self.thought is not None or self.error is not None


@dataclass(frozen=True)
class EpisodeReplay:
    """Everything the terminal view of one episode shows."""

    instr_id: str
    scan: str
    dataset: str
    agent: str
    status: str
    error: str | None
    instruction: str
    start_viewpoint: str
    goal_viewpoints: tuple[str, ...]  # R2R: the last gt viewpoint; REVERIE: every viewpoint seeing the target
    start_distance_m: float | None
    steps: tuple[StepView, ...]
    trajectory: tuple[str, ...]
    metrics: dict[str, Any] | None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    retries: int = 0
    duration_s: float = 0.0
    target: str | None = None  # REVERIE: the target object's name and id, e.g. "dining table (object 215)"

    @property
    def is_reverie(self) -> bool:
        return self.dataset.startswith("reverie")


@dataclass(frozen=True)
class ReplayInputs:
    """A run's episode line with the Episode record and the scan it ran on."""

    run_dir: Path
    manifest: dict[str, Any]
    line: dict[str, Any]
    episode: Episode
    scan: Scan
    data_dir: Path
    notes: tuple[str, ...] = ()  # warnings worth showing (a torn last line was dropped, ...)


def goal_viewpoints(episode: Episode) -> tuple[str, ...]:
    """The viewpoints the goal distance is measured to; empty when the split has no goal (test)."""
    if episode.goal_viewpoints:
        return tuple(episode.goal_viewpoints)
    if episode.has_goal:
        return (episode.goal_viewpoint,)
    return ()


def distance_to_goal_m(scan: Scan, goals: Sequence[str], viewpoint: str) -> float | None:
    """Shortest-path distance in metres from a viewpoint to the nearest goal viewpoint (None: no goal)."""
    known = [g for g in goals if g in scan]
    if not known:
        return None
    distances = scan.distances_from(viewpoint)
    return float(min(distances[scan.idx(g)] for g in known))


def _place_id(record: dict[str, Any], previous: dict[str, Any] | None) -> int | None:
    """The current place id as the prompt knows it: the last entry of its trajectory.

    Without a trajectory section (map mode none) the start is Place 0 and every later place is
    the one the previous action went to ("turn left to Place 3").
    """
    prompt = record.get("prompt")
    if not prompt:
        return None
    trajectory = prompt.get("trajectory")
    if trajectory:
        ids = _NUMBER.findall(trajectory)
        return int(ids[-1]) if ids else None
    if previous is None:
        return 0
    match = _PLACE.search(str(previous.get("action", "")))
    return int(match.group(1)) if match else None


def _require(line: dict[str, Any], key: str) -> Any:
    try:
        return line[key]
    except (KeyError, TypeError):
        raise DataError(
            f"episode line {line.get('instr_id', '?') if isinstance(line, dict) else '?'} has no {key!r}; it was not written by mapgpt"
        ) from None


def target_label(data_dir: Path | None, episode: Episode) -> str | None:
    """REVERIE: the target's readable name and id from the annotations ("object 215" without them)."""
    if episode.target_obj_id is None:
        return None
    name = object_name(data_dir, episode.scan, episode.target_obj_id, episode.goal_viewpoints) if data_dir else None
    return f"{name} (object {episode.target_obj_id})" if name else f"object {episode.target_obj_id}"


def build_replay(scan: Scan, episode: Episode, line: dict[str, Any], *, data_dir: Path | None = None) -> EpisodeReplay:
    """Join an episode line from episodes.jsonl with its episode and scan, step by step (data_dir: to name a REVERIE target)."""
    records = _require(line, "steps")
    trajectory = tuple(entry[0] for entry in line.get("trajectory") or ())
    start = trajectory[0] if trajectory else episode.start_viewpoint
    goals = goal_viewpoints(episode)
    for viewpoint in (start, *trajectory):
        scan.idx(viewpoint)  # an unknown viewpoint is a DataError naming it, not a KeyError later
    here = start
    steps: list[StepView] = []
    previous: dict[str, Any] | None = None
    for record in records:
        viewpoint = record.get("viewpoint") or here
        moved = tuple(record.get("moved_to") or ())
        end = moved[-1] if moved else viewpoint
        before = distance_to_goal_m(scan, goals, viewpoint)
        after = distance_to_goal_m(scan, goals, end) if end != viewpoint else before
        steps.append(
            StepView(
                step=int(record.get("step", len(steps))),
                viewpoint=viewpoint,
                place_id=_place_id(record, previous),
                action=str(record.get("action", "")),
                action_label=record.get("action_label"),
                moved_to=moved,
                end_viewpoint=end,
                distance_before_m=before,
                distance_after_m=after,
                parse_status=str(record.get("parse_status", "n/a")),
                sections={str(k): str(v) for k, v in (record.get("prompt") or {}).items()},
                thought=record.get("thought"),
                plan=record.get("plan"),
                raw_reply=record.get("raw_reply"),
                prompt_tokens=record.get("prompt_tokens"),
                completion_tokens=record.get("completion_tokens"),
                latency_s=float(record.get("latency_s") or 0.0),
                cache_hit=record.get("cache_hit"),
                cost_usd=float(record.get("cost_usd") or 0.0),
                retries=int(record.get("retries") or 0),
                error=record.get("error"),
            )
        )
        previous, here = record, end
    tokens = line.get("tokens") or {}
    return EpisodeReplay(
        instr_id=str(_require(line, "instr_id")),
        scan=str(line.get("scan", episode.scan)),
        dataset=str(line.get("dataset", episode.dataset)),
        agent=str(line.get("agent", "?")),
        status=str(line.get("status", "?")),
        error=line.get("error"),
        instruction=str(line.get("instruction") or episode.instruction),
        start_viewpoint=start,
        goal_viewpoints=goals,
        start_distance_m=distance_to_goal_m(scan, goals, start),
        steps=tuple(steps),
        trajectory=trajectory,
        metrics=line.get("metrics"),
        prompt_tokens=int(tokens.get("prompt") or 0),
        completion_tokens=int(tokens.get("completion") or 0),
        cost_usd=float(line.get("cost_usd") or 0.0),
        retries=int(line.get("retries") or 0),
        duration_s=float(line.get("duration_s") or 0.0),
        target=target_label(data_dir, episode),
    )


# -- finding the episode -------------------------------------------------------------------------


def _load_run_quietly(run_dir: Path) -> tuple[LoadedRun, tuple[str, ...]]:
    """load_run, with a torn-line warning turned into a note for the CLI to print."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TornLineWarning)
        run = load_run(run_dir)
    return run, tuple(str(w.message) for w in caught if issubclass(w.category, TornLineWarning))


def _mentions(run_dir: Path, instr_id: str) -> bool:
    """Cheap pre-check before parsing a whole episodes.jsonl: does the id appear in it at all?"""
    try:
        return f'"{instr_id}"'.encode() in (run_dir / EPISODES).read_bytes()
    except OSError:
        return False


def find_run_with_episode(instr_id: str, runs_root: Path = DEFAULT_RUNS_ROOT) -> Path:
    """The most recently modified run directory under `runs_root` that holds the episode."""
    if not runs_root.is_dir():
        raise ConfigError(f"no --run given and there is no {runs_root}/ folder here to search; pass --run DIR")

    def modified(run_dir: Path) -> float:
        stamps = [p.stat().st_mtime for p in (run_dir / EPISODES, run_dir / MANIFEST, run_dir) if p.exists()]
        return max(stamps)

    runs = [p for p in runs_root.iterdir() if p.is_dir() and (p / MANIFEST).is_file()]
    for run_dir in sorted(runs, key=modified, reverse=True):
        if _mentions(run_dir, instr_id):
            run, _ = _load_run_quietly(run_dir)
            if any(line.get("instr_id") == instr_id for line in run.episodes):
                return run_dir
    raise ConfigError(
        f"none of the {len(runs)} run directories under {runs_root} holds episode {instr_id}; pass --run DIR"
    )


def episode_line(run: LoadedRun, instr_id: str) -> dict[str, Any]:
    """The line of one episode in a loaded run; an unknown id says how many episodes the run has."""
    for line in run.episodes:
        if line.get("instr_id") == instr_id:
            return line
    count = len(run.episodes)
    examples = ", ".join(str(line.get("instr_id")) for line in run.episodes[:3])
    hint = f" (for example {examples})" if examples else ""
    raise DataError(
        f"episode {instr_id} is not in run {run.path}, which has {count} episode{'s' if count != 1 else ''}{hint}"
    )


def run_data_dir(manifest: dict[str, Any], run_dir: Path, data_dir: Path | None) -> Path:
    """The data folder to replay with: --data-dir, the packaged demo house, or the manifest's folder."""
    split = manifest.get("split")
    if data_dir is not None:
        return resolve_data_dir(data_dir, split=split)
    if split == DEMO_SPLIT:
        return resolve_data_dir(None, split=split)
    recorded = manifest.get("data_dir")
    if not recorded:
        raise DataError(f"run {run_dir} does not record its data folder; pass --data-dir")
    if not Path(recorded).is_dir():
        raise DataError(
            f"run {run_dir} was made with data folder {recorded}, which does not exist here; pass --data-dir"
        )
    return resolve_data_dir(recorded, split=split)


def load_replay(
    instr_id: str,
    run_dir: Path | None = None,
    data_dir: Path | None = None,
    runs_root: Path = DEFAULT_RUNS_ROOT,
) -> ReplayInputs:
    """Find an episode in a run (default: the newest run under `runs_root` holding it) and load its data."""
    if run_dir is None:
        run_dir = find_run_with_episode(instr_id, runs_root)
    run, notes = _load_run_quietly(Path(run_dir))
    line = episode_line(run, instr_id)
    manifest = run.manifest
    dataset, split = manifest.get("dataset"), manifest.get("split")
    if not dataset or not split:
        raise DataError(f"the manifest of run {run.path} names no dataset or split; it was not written by mapgpt")
    folder = run_data_dir(manifest, run.path, data_dir)
    seed = int((manifest.get("config") or {}).get("subset_seed", DEFAULT_SUBSET_SEED))
    episode = next((ep for ep in load_episodes(folder, dataset, split, seed=seed) if ep.instr_id == instr_id), None)
    if episode is None:
        raise DataError(
            f"episode {instr_id} of run {run.path} is not in {dataset} {split} under {folder}; pass --data-dir with the data the run used"
        )
    scan = load_scan(folder, episode.scan)
    return ReplayInputs(
        run_dir=run.path, manifest=manifest, line=line, episode=episode, scan=scan, data_dir=folder, notes=notes
    )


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
        row = [str(step.step), Text(_where(step)), _action_text(step)] + ([step.parse_status] if show_parse else [])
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
    metrics = replay.metrics or {}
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
