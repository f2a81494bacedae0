"""Per-episode data of the HTML report: the map geometry, the steps and the outcome, as plain JSON-ready dicts.

Everything is derived from what the terminal replay and the PNG already compute: `build_replay`
(steps, distances to the goal) and `explored_graph` (what the agent saw). Positions are local to an
episode (only the viewpoints its map draws), in metres rounded to centimetres, so a full val_unseen
run stays a few kilobytes per episode.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import DataError
from mapgpt_cli.records import EpisodeRecord, EpisodeStatus
from mapgpt_cli.report.plot import explored_graph
from mapgpt_cli.report.replay import EpisodeReplay, build_replay, goal_viewpoints
from mapgpt_cli.sim.scan import Scan

THUMBNAIL_PX = 192  # --embed-images: the longer side of an inlined thumbnail
_IMAGE_LINE = re.compile(r"^Image (\d+): (.+?)(?: sha256:[0-9a-f]+)?$")
_XY_DIGITS = 2


@dataclass
class ImageTable:
    """Images referenced by the steps, stored once each: inlined thumbnails or links relative to the report."""

    report_dir: Path
    embed: bool
    sources: dict[str, str] = field(default_factory=dict)  # key -> data URI or relative URL
    _keys: dict[str, str] = field(default_factory=dict)  # image path -> key

    def key(self, path: str) -> str:
        """The key of an image (added on first use); a missing file to embed is a DataError naming it."""
        if path in self._keys:
            return self._keys[path]
        key = f"i{len(self._keys)}"
        self.sources[key] = _thumbnail(Path(path)) if self.embed else _relative_url(Path(path), self.report_dir)
        self._keys[path] = key
        return key


def _relative_url(path: Path, report_dir: Path) -> str:
    try:
        relative = os.path.relpath(path.resolve(), report_dir.resolve())
    except ValueError:  # another drive on Windows: no relative path exists
        return path.resolve().as_uri()
    return quote(Path(relative).as_posix())


def _thumbnail(path: Path) -> str:
    from PIL import Image  # Pillow comes with matplotlib; only --embed-images needs it

    try:
        with Image.open(path) as image:
            image = image.convert("RGB")
            image.thumbnail((THUMBNAIL_PX, THUMBNAIL_PX))
            buffer = io.BytesIO()
            image.save(buffer, "JPEG", quality=70)
    except OSError as exc:
        raise DataError(f"cannot embed image {path} ({exc}); check that the run's --images folder is here") from None
    return "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def step_images(sections: Mapping[str, str]) -> list[tuple[int, str]]:
    """(place id, image path) of every image a step's prompt carried (its "images" section)."""
    pairs: list[tuple[int, str]] = []
    for line in sections.get("images", "").splitlines():
        match = _IMAGE_LINE.match(line.strip())
        if match:
            pairs.append((int(match.group(1)), match.group(2)))
    return pairs


def _round(value: float | None, digits: int = 2) -> float | None:
    if value is None or value != value or value in (float("inf"), float("-inf")):
        return None
    return round(float(value), digits)


def episode_map(scan: Scan, episode: Episode, replay: EpisodeReplay) -> dict[str, Any]:
    """Map geometry: local node positions, explored edges, the walk, the ground truth, start and goals."""
    trajectory = list(replay.trajectory) or [episode.start_viewpoint]
    graph = explored_graph(scan, trajectory)
    goals = [g for g in goal_viewpoints(episode) if g in scan]
    gt = [vp for vp in episode.gt_path if vp in scan] if len(episode.gt_path) > 1 else []
    nodes = list(dict.fromkeys([*graph.stood, *graph.candidates, *gt, *goals]))
    index = {vp: k for k, vp in enumerate(nodes)}
    xyz = scan.positions
    walk = [
        index[a] for a, b in zip(trajectory, [None, *trajectory], strict=False) if a != b
    ]  # turns in place collapsed
    labels: dict[int, list[int]] = {}
    for step in replay.steps:
        if step.viewpoint in index:
            labels.setdefault(index[step.viewpoint], []).append(step.step)
    return {
        "xy": [
            [round(float(xyz[scan.idx(vp), 0]), _XY_DIGITS), round(float(xyz[scan.idx(vp), 1]), _XY_DIGITS)]
            for vp in nodes
        ],
        "z": [round(float(xyz[scan.idx(vp), 2]), 1) for vp in nodes],
        "stood": len(graph.stood),
        "seen": len(graph.stood) + len(graph.candidates),
        "edges": [[index[a], index[b]] for a, b in graph.edges],
        "walk": walk,
        "gt": [index[vp] for vp in gt],
        "goals": [index[vp] for vp in goals],
        "labels": {str(k): v for k, v in labels.items()},
        "ids": [vp[:8] for vp in nodes],
    }


def _step(step: Any, images: ImageTable | None) -> dict[str, Any]:
    item: dict[str, Any] = {"n": step.step, "act": step.action, "d": _round(step.distance_after_m)}
    if step.action_label:
        item["label"] = step.action_label
    if step.parse_status not in ("ok", "n/a"):
        item["parse"] = step.parse_status
    for key, value in (
        ("opts", step.sections.get("action_options")),
        ("th", step.thought),
        ("pl", step.plan),
        ("err", step.error),
    ):
        if value:
            item[key] = value
    if step.extra:  # an agent's own fields of the step (StepRecord.extra), shown as replay shows them
        item["ex"] = {
            str(k): v if isinstance(v, str) else json.dumps(v, ensure_ascii=False) for k, v in step.extra.items()
        }
    pictures = step_images(step.sections) if images is not None else []
    if pictures and images is not None:
        item["img"] = [[place, images.key(path)] for place, path in pictures]
    return item


def outcome(line: Mapping[str, Any]) -> dict[str, Any]:
    """The row values of one episode: success, NE, SPL, moves, backtracked, status, parse fallback."""
    metrics = line.get("metrics") or {}
    steps = line.get("steps") or ()
    fallback = line.get("status") == EpisodeStatus.PARSE_FALLBACK or any(
        str(s.get("parse_status", "")).startswith("fallback") for s in steps
    )
    success = metrics.get("success")
    return {
        "success": None if success is None else int(bool(success)),
        "ne": _round(metrics.get("nav_error")),
        "spl": _round(100.0 * metrics["spl"], 1) if metrics.get("spl") is not None else None,
        "moves": metrics.get("steps"),
        "backtracked": None if metrics.get("backtracked") is None else int(bool(metrics["backtracked"])),
        "status": str(line.get("status", "?")),
        "fallback": int(fallback),
    }


def episode_record(
    scan: Scan,
    episode: Episode,
    line: EpisodeRecord,
    images: ImageTable | None,
    target: str | None = None,
) -> dict[str, Any]:
    """Everything the detail view of one episode shows (rendered lazily by the page's script)."""
    replay = build_replay(scan, episode, line)
    record: dict[str, Any] = {
        "id": replay.instr_id,
        "scan": replay.scan,
        "instr": replay.instruction,
        "start_d": _round(replay.start_distance_m),
        "map": episode_map(scan, episode, replay),
        "steps": [_step(step, images) for step in replay.steps],
    }
    if target:
        record["target"] = target
    if replay.error:
        record["err"] = replay.error
    return record


def other_outcomes(instr_id: str, others: Sequence[Mapping[str, Mapping[str, Any]]]) -> list[dict[str, Any] | None]:
    """The outcome of one episode in each other run (None where that run lacks it)."""
    return [dict(outcome(lines[instr_id])) if instr_id in lines else None for lines in others]
