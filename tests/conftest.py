"""Shared fixtures: the real data folder and the golden references beside the repo."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared() -> Path:
    return Path(os.environ.get("MAPGPT_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def data_dir() -> Path:
    path = Path(os.environ.get("MAPGPT_DATA", _shared() / "data"))
    if not (path / "connectivity").is_dir():
        pytest.fail(f"real data not found at {path}; set MAPGPT_DATA")
    return path


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    path = _shared() / "golden"
    if not path.is_dir():
        pytest.fail(f"golden references not found at {path}; set MAPGPT_SHARED")
    return path
