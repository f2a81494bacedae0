#!/usr/bin/env python
"""Benchmark `mapgpt views render` against a straightforward numpy + cv2.remap renderer.

Same run, same inputs: JPEG strips (6 x 512 px faces, quality 95, like downsize_skybox.py's)
made from the golden strip for the first viewpoints of a real scan, the full 36-view sweep at
640x480, JPEG quality 95, every step timed wall-clock from reading the strip to writing the
last JPEG. The baseline is the obvious vectorised approach: per view, numpy computes every
pixel's ray, face and texel coordinate, cv2.remap filters the strip, cv2.imencode encodes.
Also prints how far each renderer is from the simulator's golden renders.

CPU time is time.process_time() (all threads of the process); the load average is printed with
every round because the machine may be shared, and --repeat runs the whole comparison again.

    python scripts/bench_render.py [--viewpoints 12] [--jobs N] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from mapgpt_cli.sim.geometry import VIEW_COUNT
from mapgpt_cli.views.job import default_jobs, plan_render, run_render
from mapgpt_cli.views.render import camera_axes, render_view, view_angles
from mapgpt_cli.views.select import ViewpointViews, select_views
from mapgpt_cli.views.writer import ViewSettings, encode_view, prepare_out_dir, view_path, write_atomic

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MAPGPT_SHARED", REPO.parent / "shared"))
SCAN = "17DRP5sb8fy"
W, H, VFOV = 640, 480, math.radians(60)


def remap_view(
    strip: np.ndarray, rotation: np.ndarray, heading: float, elevation: float, width: int = W, height: int = H
) -> np.ndarray:
    """The straightforward renderer: numpy per-pixel mapping, then one cv2.remap over the strip."""
    n = strip.shape[0]
    tan_y = math.tan(VFOV / 2)
    a = (2 * (np.arange(width) + 0.5) / width - 1) * tan_y * width / height
    b = (1 - 2 * (np.arange(height) + 0.5) / height) * tan_y
    f, r, u = camera_axes(heading, elevation)
    ray = f + a[None, :, None] * r + b[:, None, None] * u
    v = -(ray @ rotation)
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    ax, ay, az = np.abs(vx), np.abs(vy), np.abs(vz)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    ma = np.where(is_x, ax, np.where(is_y, ay, az))
    slot = np.where(is_x, np.where(vx > 0, 2, 4), np.where(is_y, np.where(vy > 0, 0, 5), np.where(vz > 0, 1, 3)))
    sc = np.where(is_x, np.where(vx > 0, -vz, vz), np.where(is_y, vx, np.where(vz > 0, vx, -vx)))
    tc = np.where(is_x | ~is_y, -vy, np.where(vy > 0, vz, -vz))
    x = np.clip((sc / ma + 1) / 2 * n - 0.5, 0, n - 1) + slot * n
    y = np.clip((tc / ma + 1) / 2 * n - 0.5, 0, n - 1)
    return cv2.remap(
        strip, x.astype(np.float32), y.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )


def golden_error(render: str) -> tuple[float, int, int, int]:
    """(worst PSNR dB, pixels off by more than one level, pixels off at all, pixels) over the 42 golden renders."""
    root = SHARED / "golden" / "render"
    index = json.loads((root / "index.json").read_text())
    poses = json.loads((root / "poses.json").read_text())
    strip = cv2.imread(str(next((root / "inputs").rglob("*.jpg"))), cv2.IMREAD_COLOR)
    worst_psnr, off_total, differ, pixels = math.inf, 0, 0, 0
    for rec in index:
        rot = np.array(poses[rec["scan"]][rec["viewpoint"]]["rotation_rows"])
        if render == "ours":
            img = render_view(strip, rot, rec["heading"], rec["elevation"], rec["width"], rec["height"], VFOV)
        else:
            img = remap_view(strip, rot, rec["heading"], rec["elevation"], rec["width"], rec["height"])
        ref = cv2.imread(str(root / rec["file"]), cv2.IMREAD_COLOR)
        diff = np.abs(img.astype(np.int16) - ref.astype(np.int16))
        mse = float((diff.astype(np.float64) ** 2).mean())
        worst_psnr = min(worst_psnr, 10 * math.log10(255**2 / mse) if mse else math.inf)
        off_total += int((diff.max(axis=2) > 1).sum())
        differ += int((diff.max(axis=2) > 0).sum())
        pixels += rec["width"] * rec["height"]
    return worst_psnr, off_total, differ, pixels


def _cpu_s() -> float:
    return time.process_time()


def make_inputs(dest: Path, viewpoints: list[str]) -> None:
    golden = cv2.imread(str(next((SHARED / "golden" / "render" / "inputs").rglob("*.jpg"))), cv2.IMREAD_COLOR)
    folder = dest / SCAN / "matterport_skybox_images"
    folder.mkdir(parents=True)
    for k, vp in enumerate(viewpoints):
        strip = np.roll(golden, 37 * k, axis=1)  # different content per viewpoint, same statistics
        cv2.imwrite(str(folder / f"{vp}_skybox_small.jpg"), strip, [cv2.IMWRITE_JPEG_QUALITY, 95])


def time_round(selection: list[ViewpointViews], work: Path, jobs: int) -> dict[str, tuple[float, float]]:
    """(wall ms, CPU ms) per view of ours with 1 and `jobs` threads and of the numpy + cv2.remap renderer."""
    settings = ViewSettings()
    timings = {}
    for label, threads in (("ours, 1 thread", 1), (f"ours, {jobs} threads", jobs)):
        out = work / f"out{threads}"
        shutil.rmtree(out, ignore_errors=True)
        prepare_out_dir(out, settings)
        start, cpu = time.perf_counter(), _cpu_s()
        written = run_render(plan_render(selection, out, settings), work / "sky", out, settings, jobs=threads)
        timings[label] = ((time.perf_counter() - start) * 1000 / written, (_cpu_s() - cpu) * 1000 / written)
    out = work / "remap"
    shutil.rmtree(out, ignore_errors=True)
    views = len(selection) * VIEW_COUNT
    start, cpu = time.perf_counter(), _cpu_s()
    for vp in selection:
        strip = cv2.imread(str(work / "sky" / SCAN / "matterport_skybox_images" / f"{vp.viewpoint}_skybox_small.jpg"))
        (out / SCAN / vp.viewpoint).mkdir(parents=True)
        for ix in range(VIEW_COUNT):
            image = remap_view(strip, vp.rotation_matrix(), *view_angles(ix))
            write_atomic(view_path(out, SCAN, vp.viewpoint, ix), encode_view(image, settings))
    timings["numpy + cv2.remap, 1 thread"] = (
        (time.perf_counter() - start) * 1000 / views,
        (_cpu_s() - cpu) * 1000 / views,
    )
    return timings


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--viewpoints", type=int, default=12)
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    selection = select_views(SHARED / "data", [SCAN], "all")[: args.viewpoints]
    work = Path(tempfile.mkdtemp(prefix="bench_render_"))
    try:
        make_inputs(work / "sky", [s.viewpoint for s in selection])
        warm = np.zeros((8, 48, 3), np.uint8)
        render_view(warm, np.eye(3), 0.0, 0.0, 8, 6)  # numba: load the cached machine code outside the timing
        for round_ix in range(args.repeat):
            load_before = os.getloadavg()[0]
            timings = time_round(selection, work, args.jobs)
            base_wall, base_cpu = timings["numpy + cv2.remap, 1 thread"]
            print(
                f"round {round_ix + 1}: {len(selection) * VIEW_COUNT} views of {len(selection)} viewpoints, 640x480, "
                f"JPEG q95, strips read from JPEG; load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after"
            )
            for label, (ms, cpu_ms) in timings.items():
                print(
                    f"  {label:30s} {ms:6.2f} ms/view ({cpu_ms:5.2f} ms CPU)  "
                    f"{base_wall / ms:5.2f}x wall, {base_cpu / cpu_ms:5.2f}x CPU of the numpy + cv2.remap renderer"
                )
    finally:
        shutil.rmtree(work)
    for render in ("ours", "remap"):
        psnr, off, differ, pixels = golden_error(render)
        print(
            f"  golden (42 images), {render:5s}: worst {psnr:.1f} dB, {100 * differ / pixels:.2f} % of pixels differ, "
            f"{off} of {pixels} by more than one level"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
