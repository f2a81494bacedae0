"""Shared by the views tests: the golden strip laid out as a skybox folder, and the CLI's one-line errors."""

from __future__ import annotations

import shutil
from pathlib import Path

from tests.support.cli import run_mapgpt

GOLDEN_SCAN = "2azQ1b91cZZ"
GOLDEN_VP = "3daad58ad53742038e50d62e91f84e7b"


def golden_strip_file(golden_dir: Path) -> Path:
    return golden_dir / "render" / "inputs" / GOLDEN_SCAN / "matterport_skybox_images" / f"{GOLDEN_VP}_skybox_small.jpg"


def copy_golden_inputs(golden_dir: Path, dest: Path) -> Path:
    """A writable skybox folder holding the golden strip; returns the folder to pass as --skybox-dir."""
    folder = dest / GOLDEN_SCAN / "matterport_skybox_images"
    folder.mkdir(parents=True)
    shutil.copyfile(golden_strip_file(golden_dir), folder / f"{GOLDEN_VP}_skybox_small.jpg")
    return dest


def run_cli(args: list[str]) -> tuple[int, str, str]:
    """Run the console entry point in-process: (exit code, stdout, stderr)."""
    result = run_mapgpt(*args)
    return result.returncode, result.stdout, result.stderr
