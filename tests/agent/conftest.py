"""A real R2R episode shared by the agent tests: 4332_0, a 4-viewpoint path through a hotel lobby (8194nk5LbLH)."""

from __future__ import annotations

import pytest

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.sim.scan import load_scan


@pytest.fixture(scope="module")
def episode(data_dir):
    return next(e for e in load_episodes(data_dir, "r2r", "val_unseen") if e.instr_id == "4332_0")


@pytest.fixture(scope="module")
def scan(data_dir, episode):
    return load_scan(data_dir, episode.scan)
