"""Submission entries that tests score: the shortest path of each episode (a perfect agent)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.sim.scan import load_scan


def oracle_entries(data_dir: Path, episodes: Iterable[Episode]) -> list[dict]:
    """One `{"instr_id", "trajectory"}` entry per episode, walking the shortest path start -> goal."""
    entries = []
    for ep in episodes:
        walk = load_scan(data_dir, ep.scan).shortest_path(ep.start_viewpoint, ep.goal_viewpoint)
        entries.append({"instr_id": ep.instr_id, "trajectory": [[v, 0.0, 0.0] for v in walk]})
    return entries
