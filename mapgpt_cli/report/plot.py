"""A top-down PNG of one episode: the explored graph, the agent's numbered path, the ground truth, the goals.

Only the floors the episode touches are drawn: viewpoints more than a metre below or above
everything the episode involves are left out, and the explored places are coloured by height so
a path over the stairs stays readable. matplotlib is imported inside the functions (it takes
a noticeable time to import) and used through its object API with the Agg canvas, so no global
backend or pyplot state is touched.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import ConfigError, cannot_write, require_folder_of
from mapgpt_cli.records import EpisodeRecord
from mapgpt_cli.report.replay import goal_viewpoints
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import panorama_candidates

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FLOOR_MARGIN_M = 1.0  # how far above / below the episode's viewpoints the faint scan is still drawn
VIEW_MARGIN_M = 2.5  # padding around the episode's viewpoints
MIN_HEIGHT_SPAN_M = 3.0  # a single floor keeps one colour instead of stretching the colour map

AGENT_COLOUR = "#1f5fbf"
GT_COLOUR = "#2ca02c"
GOAL_COLOUR = "#d62728"

# How each set of viewpoints is marked on the plan, bottom layer first (zorder): the look lives in one place.
_MARKS: dict[str, dict[str, Any]] = {
    "other viewpoints": {"s": 6, "color": "#c8c8c8", "zorder": 1},
    "seen as candidate": {"s": 45, "facecolors": "white", "linewidths": 1.6, "zorder": 4},
    "stood on": {"s": 70, "edgecolors": "black", "linewidths": 0.6, "zorder": 5},
    "start": {"s": 300, "facecolors": "none", "edgecolors": "black", "linewidths": 2.5, "zorder": 7},
    "goal": {"s": 650, "marker": "*", "color": GOAL_COLOUR, "edgecolors": "black", "linewidths": 0.8, "zorder": 7},
    "final position": {
        "s": 110,
        "marker": "X",
        "color": AGENT_COLOUR,
        "edgecolors": "white",
        "linewidths": 1.0,
        "zorder": 9,
    },
}


def _mark(ax: Any, points: np.ndarray, mark: str, label: str | None = None, **extra: Any) -> Any:
    """Scatter the rows (x, y[, z]) of `points` in the style `mark` names; the legend says `label` (default: `mark`)."""
    pts = np.atleast_2d(points)
    return ax.scatter(pts[:, 0], pts[:, 1], label=label or mark, **_MARKS[mark], **extra)


@dataclass(frozen=True)
class ExploredGraph:
    """What the agent knew of the scan: places stood on, candidates seen from them, and those edges."""

    stood: tuple[str, ...]  # in order of first visit
    candidates: tuple[str, ...]  # seen as a candidate but never stood on
    edges: tuple[tuple[str, str], ...]  # (stood-on viewpoint, candidate seen from it)

    @property
    def viewpoints(self) -> tuple[str, ...]:
        return self.stood + self.candidates


def explored_graph(scan: Scan, trajectory: Sequence[str]) -> ExploredGraph:
    """The explored part of the scan for a walk: every viewpoint stood on and its panorama candidates."""
    stood = tuple(dict.fromkeys(trajectory))
    on_path = set(stood)
    seen: dict[str, None] = {}
    edges: dict[frozenset[str], tuple[str, str]] = {}
    for viewpoint in stood:
        for cand in panorama_candidates(scan, viewpoint):
            if cand.viewpoint not in on_path:
                seen.setdefault(cand.viewpoint, None)
            edges.setdefault(frozenset((viewpoint, cand.viewpoint)), (viewpoint, cand.viewpoint))
    return ExploredGraph(stood=stood, candidates=tuple(seen), edges=tuple(edges.values()))


def step_labels(line: EpisodeRecord) -> dict[str, list[int]]:
    """viewpoint -> the step numbers decided there (a place visited twice gets both)."""
    labels: dict[str, list[int]] = defaultdict(list)
    for k, record in enumerate(line.get("steps") or ()):
        if record.get("viewpoint"):
            labels[record["viewpoint"]].append(int(record.get("step", k)))
    return dict(labels)


# Where a place's step label may sit, in points from the place, tried in this order.
_LABEL_OFFSETS_PT = ((7, 7), (7, -16), (-24, 7), (-24, -16), (-8, 12), (-8, -21), (14, -4), (-32, -4))


def _place_step_labels(fig: Figure, ax: Any, scan: Scan, labels: dict[str, list[int]]) -> None:
    """One label per place listing all its steps, each moved to the first offset that overlaps no label placed before.

    Longer labels (places visited more often) are placed first, so they get the default spot.
    """
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    placed: list[Any] = []
    order = sorted((vp for vp in labels if vp in scan), key=lambda vp: (-len(labels[vp]), labels[vp][0]))
    for viewpoint in order:
        text = ax.annotate(
            ",".join(str(n) for n in labels[viewpoint]),
            xy=scan.position(viewpoint)[:2],
            xytext=_LABEL_OFFSETS_PT[0],
            textcoords="offset points",
            fontsize=9,
            color=AGENT_COLOUR,
            fontweight="bold",
            zorder=8,
            bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor=AGENT_COLOUR, linewidth=0.6, alpha=0.85),
        )
        best, best_overlap = _LABEL_OFFSETS_PT[0], math.inf
        for offset in _LABEL_OFFSETS_PT:
            text.set_position(offset)
            box = text.get_window_extent(renderer).expanded(1.1, 1.15)
            overlap = sum(_overlap_area(box, other) for other in placed)
            if overlap < best_overlap:
                best, best_overlap = offset, overlap
            if overlap == 0:
                break
        text.set_position(best)
        placed.append(text.get_window_extent(renderer).expanded(1.1, 1.15))


def _overlap_area(a: Any, b: Any) -> float:
    width = min(a.x1, b.x1) - max(a.x0, b.x0)
    height = min(a.y1, b.y1) - max(a.y0, b.y0)
    return float(max(width, 0.0) * max(height, 0.0))


def _title(episode: Episode, line: EpisodeRecord, target: str | None = None, agent: str | None = None) -> str:
    metrics: Mapping[str, Any] = line.get("metrics") or {}
    head = f"{line.get('instr_id', episode.instr_id)}   ({episode.scan}, {agent or 'agent ' + str(line.get('agent', '?'))})"
    if target:
        head += f"\ntarget: {target}"
    if "success" in metrics and "nav_error" in metrics:
        return f"{head}\nSR {int(metrics['success'])}   NE {float(metrics['nav_error']):.2f} m"
    return f"{head}\nnot scored (no ground truth)"


PLOT_EXTRA_HINT = "pip install 'mapgpt-cli[plot]'"


def require_matplotlib() -> None:
    """ConfigError naming the `[plot]` extra when matplotlib is not installed (it is optional)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ConfigError(
            f"the top-down PNG (--png) needs matplotlib, which is not installed: {PLOT_EXTRA_HINT}"
        ) from None


def build_episode_figure(
    scan: Scan, episode: Episode, line: EpisodeRecord, *, target: str | None = None, agent: str | None = None
) -> Figure:
    """The top-down figure of one episode (not saved); see draw_episode_png (`agent`: runs.manifest.agent_label)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    trajectory = [entry[0] for entry in line.get("trajectory") or ()] or [episode.start_viewpoint]
    graph = explored_graph(scan, trajectory)
    goals = [g for g in goal_viewpoints(episode) if g in scan]
    gt_path = [vp for vp in episode.gt_path if vp in scan] if len(episode.gt_path) > 1 else []
    involved = list(dict.fromkeys([*graph.viewpoints, *gt_path, *goals]))
    xyz = scan.positions

    def xy(viewpoints: Sequence[str]) -> np.ndarray:
        return xyz[[scan.idx(vp) for vp in viewpoints], :2]

    inv = xyz[[scan.idx(vp) for vp in involved]]
    z_low, z_high = float(inv[:, 2].min()), float(inv[:, 2].max())
    norm = Normalize(z_low, max(z_high, z_low + MIN_HEIGHT_SPAN_M))

    fig = Figure(figsize=(10, 9), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()

    # The rest of the floors involved, faint.
    in_window = (xyz[:, 2] >= z_low - FLOOR_MARGIN_M) & (xyz[:, 2] <= z_high + FLOOR_MARGIN_M)
    background = [
        (xyz[i, :2], xyz[j, :2])
        for i, nbrs in enumerate(scan.neighbour_ids)
        for j in nbrs
        if i < j and in_window[i] and in_window[j]
    ]
    if background:
        ax.add_collection(LineCollection(background, colors="#d0d0d0", linewidths=0.6, zorder=1))
    _mark(ax, xyz[in_window], "other viewpoints")

    if graph.edges:
        segments = [(scan.position(a)[:2], scan.position(b)[:2]) for a, b in graph.edges]
        ax.add_collection(LineCollection(segments, colors="#808080", linewidths=1.1, zorder=2))

    if gt_path:
        pts = xy(gt_path)
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            color=GT_COLOUR,
            linewidth=8,
            alpha=0.35,
            solid_capstyle="round",
            zorder=3,
            label="ground-truth path",
        )

    cmap = "viridis"
    if graph.candidates:
        cand_idx = [scan.idx(vp) for vp in graph.candidates]
        _mark(ax, xyz[cand_idx], "seen as candidate", edgecolors=cast(Any, _colours(cmap, norm, xyz[cand_idx, 2])))
    stood_idx = [scan.idx(vp) for vp in graph.stood]
    dots = _mark(ax, xyz[stood_idx], "stood on", c=xyz[stood_idx, 2], cmap=cmap, norm=norm)

    # The agent's walk, one arrow per move so that backtracking shows its direction.
    for a, b in zip(trajectory, trajectory[1:], strict=False):
        if a != b:
            ax.annotate(
                "",
                xy=tuple(scan.position(b)[:2]),
                xytext=tuple(scan.position(a)[:2]),
                zorder=6,
                arrowprops=dict(arrowstyle="-|>", color=AGENT_COLOUR, lw=2.2, shrinkA=5, shrinkB=5, mutation_scale=16),
            )
    _mark(ax, scan.position(trajectory[0]), "start")
    if goals:
        pts = xy(goals)
        seen = (target or "target").split(" (object ")[0]
        goal_label = f"goal viewpoints ({seen} visible)" if episode.goal_viewpoints else "goal"
        _mark(ax, pts, "goal", goal_label)
    _mark(ax, scan.position(trajectory[-1]), "final position")

    handles, labels = ax.get_legend_handles_labels()
    handles.insert(
        0, Line2D([], [], color=AGENT_COLOUR, lw=2.2, marker=">", markersize=6, label="agent path (numbers: steps)")
    )
    labels.insert(0, "agent path (numbers: steps)")
    ax.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        borderaxespad=3.2,
        ncol=3,
        fontsize=9,
        frameon=False,
    )

    if z_high - z_low > FLOOR_MARGIN_M:
        fig.colorbar(dots, ax=ax, shrink=0.7, label="height z (m)")
    lo, hi = xy(involved).min(axis=0) - VIEW_MARGIN_M, xy(involved).max(axis=0) + VIEW_MARGIN_M
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, color="#eeeeee", linewidth=0.5, zorder=0)
    ax.set_title(_title(episode, line, target, agent), fontsize=11)
    # Placed last: label boxes are measured on screen, so limits, aspect and colour bar must be final.
    ax.apply_aspect()
    _place_step_labels(fig, ax, scan, step_labels(line))
    return fig


def _colours(cmap: str, norm: Any, values: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    colours: np.ndarray = colormaps[cmap](norm(values))
    return colours


def draw_episode_png(
    scan: Scan,
    episode: Episode,
    line: EpisodeRecord,
    path: Path,
    *,
    target: str | None = None,
    agent: str | None = None,
) -> None:
    """Write a top-down PNG of one episode: explored graph, agent path with step numbers, ground truth, goals.

    `target`: the REVERIE target as the title and legend name it (e.g. replay's target_label).
    """
    path = Path(path)
    require_folder_of(path)
    fig = build_episode_figure(scan, episode, line, target=target, agent=agent)
    try:
        fig.savefig(path, format="png", bbox_inches="tight")
    except OSError as exc:
        raise cannot_write(path, exc) from None
