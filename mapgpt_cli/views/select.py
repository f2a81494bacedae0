"""Which of a viewpoint's 36 views an agent can be shown: the view MapGPT picks for each neighbour."""

from __future__ import annotations

from pathlib import Path

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.sim.scan import Scan
from mapgpt_cli.sim.simulator import candidate_sets_for_scan


def needed_views(scan: Scan) -> dict[str, list[int]]:
    """Per included viewpoint, the sorted distinct view indices of its panoramic candidates."""
    return {vp: sorted({c.view_index for c in cands}) for vp, cands in candidate_sets_for_scan(scan).items()}


def scans_of_split(data_dir: Path, dataset: str, split: str) -> list[str]:
    """The scans of a split's episodes, in sorted order."""
    return sorted({episode.scan for episode in load_episodes(data_dir, dataset, split)})
