"""Shared by the views tests: the golden strip laid out as a skybox folder, and the CLI's one-line errors."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from mapgpt_cli.cli.app import main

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


def run_cli(
    args: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> tuple[int, str, str]:
    """Run the console entry point in-process: (exit code, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["mapgpt", *args])
    with pytest.raises(SystemExit) as stop:
        main()
    captured = capsys.readouterr()
    code = stop.value.code if isinstance(stop.value.code, int) else 1
    return code, captured.out, captured.err
