"""Parity with the real simulator's renders (shared/golden/render): all 42 images, 320x240 and 640x480."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from mapgpt_cli.views.render import camera_axes, render_view, view_angles
from mapgpt_cli.views.select import pose_rotations
from mapgpt_cli.views.skybox import SkyboxSource, find_source, load_strip

MIN_PSNR_DB = 50.0
MAX_OFF_BY_MORE_THAN_ONE = 1e-4  # fraction of pixels: isolated cube-edge ties only


def _golden(golden_dir: Path) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    root = golden_dir / "render"
    return root, json.loads((root / "index.json").read_text()), json.loads((root / "poses.json").read_text())


@pytest.fixture(scope="module")
def golden(golden_dir: Path) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    return _golden(golden_dir)


@pytest.fixture(scope="module")
def strip(golden: tuple[Path, list[dict[str, Any]], dict[str, Any]]) -> np.ndarray:
    root, index, _ = golden
    source = find_source(root / "inputs", index[0]["scan"])
    assert source == SkyboxSource(
        index[0]["scan"], "strip", root / "inputs" / index[0]["scan"] / "matterport_skybox_images"
    )
    return load_strip(source, index[0]["viewpoint"])


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean())
    return math.inf if mse == 0 else 10.0 * math.log10(255.0**2 / mse)


def test_all_42_golden_renders_match(
    golden: tuple[Path, list[dict[str, Any]], dict[str, Any]], strip: np.ndarray, data_dir: Path
) -> None:
    root, index, _ = golden
    assert len(index) == 42
    rotations = pose_rotations(data_dir, index[0]["scan"])  # the renderer's own path: the connectivity file
    worst_psnr, worst_fraction = math.inf, 0.0
    for record in index:
        reference = cv2.imread(str(root / record["file"]), cv2.IMREAD_COLOR)  # BGR, like the strip
        assert reference is not None, record["file"]
        image = render_view(
            strip,
            np.array(rotations[record["viewpoint"]]),
            record["heading"],
            record["elevation"],
            record["width"],
            record["height"],
            math.radians(record["vfov_deg"]),
        )
        assert image.shape == reference.shape
        off = np.abs(image.astype(np.int16) - reference.astype(np.int16)).max(axis=2)
        fraction = float((off > 1).mean())
        quality = psnr_db(image, reference)
        assert quality >= MIN_PSNR_DB, (record["file"], quality)
        assert fraction <= MAX_OFF_BY_MORE_THAN_ONE, (record["file"], fraction)
        worst_psnr, worst_fraction = min(worst_psnr, quality), max(worst_fraction, fraction)
    # Measured: worst image 55.5 dB, at most one pixel (0.0013 %) off by more than one level.
    assert worst_psnr > 55.0


def test_discretized_angles_are_the_simulators_doubles(
    golden: tuple[Path, list[dict[str, Any]], dict[str, Any]],
) -> None:
    for record in golden[1]:
        assert view_angles(record["view_index"]) == (record["heading"], record["elevation"])


def test_pose_rotation_matches_golden_poses(
    golden: tuple[Path, list[dict[str, Any]], dict[str, Any]], data_dir: Path
) -> None:
    _, index, poses = golden
    scan, vp = index[0]["scan"], index[0]["viewpoint"]
    np.testing.assert_allclose(pose_rotations(data_dir, scan)[vp], poses[scan][vp]["rotation_rows"], atol=1e-6)


def test_rotation_matters(golden: tuple[Path, list[dict[str, Any]], dict[str, Any]], strip: np.ndarray) -> None:
    """The identity instead of the pose rotation puts other faces in view (the full 3x3 is applied)."""
    root, index, poses = golden
    record = next(r for r in index if r["width"] == 320 and r["view_index"] == 13)
    reference = cv2.imread(str(root / record["file"]), cv2.IMREAD_COLOR)
    rotation = np.array(poses[record["scan"]][record["viewpoint"]]["rotation_rows"])
    args = (record["heading"], record["elevation"], 320, 240, math.radians(60))
    assert psnr_db(render_view(strip, rotation, *args), reference) > 50
    assert psnr_db(render_view(strip, np.eye(3), *args), reference) < 20


def test_camera_axes_are_orthonormal_and_heading_turns_right() -> None:
    axes = camera_axes(math.radians(90), 0.0)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(axes[0], [1.0, 0.0, 0.0], atol=1e-12)  # heading 90 degrees looks along +x
    np.testing.assert_allclose(axes[1], [0.0, -1.0, 0.0], atol=1e-12)
