"""The batch render: resumable, atomic under kill -9, Ctrl-C safe, one setting per views folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.views.job import plan_render, run_render
from mapgpt_cli.views.select import select_views
from mapgpt_cli.views.skybox import demo_skybox_dir
from mapgpt_cli.views.writer import TEMP_MARK, ViewSettings, prepare_out_dir
from tests.reliability._support import default_sigint
from tests.support.cli import run_mapgpt
from tests.views.helpers import run_cli

MAPGPT = str(Path(sys.executable).parent / "mapgpt")
DEMO_ALL_VIEWS = 45 * 36
SMALL = ["--width", "320", "--height", "240"]


def _complete_images(out: Path) -> list[Path]:
    """Every final image in out, each checked to be a whole JPEG that decodes."""
    images = sorted(out.rglob("*.jpg"))
    for path in images:
        data = path.read_bytes()
        assert data[:2] == b"\xff\xd8" and data.rstrip(b"\0")[-2:] == b"\xff\xd9", path
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        assert image is not None and image.shape == (240, 320, 3), path
    return images


def _start_and_wait(out: Path, at_least: int) -> subprocess.Popen[bytes]:
    args = [MAPGPT, "views", "render", "--split", "demo", "--out", str(out), "--views", "all", *SMALL, "--jobs", "2"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=default_sigint)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list(out.rglob("*.jpg"))) >= at_least:
            return proc
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"the render ended or stalled before {at_least} images (rc {proc.poll()})")


@pytest.mark.slow
def test_kill_9_mid_render_then_rerun_completes(tmp_path: Path) -> None:
    out = tmp_path / "views"
    proc = _start_and_wait(out, 40)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    survivors = _complete_images(out)  # whatever the kill left is whole
    assert 40 <= len(survivors) < DEMO_ALL_VIEWS
    rerun = run_mapgpt("views", "render", "--split", "demo", "--out", str(out), "--views", "all", *SMALL)
    assert rerun.returncode == 0, rerun.stderr
    assert f"({len(survivors)} already there)" in rerun.stderr
    assert len(_complete_images(out)) == DEMO_ALL_VIEWS
    assert not list(out.rglob(f".*{TEMP_MARK}*"))  # the killed writer's temp files are cleaned up


@pytest.mark.slow
def test_ctrl_c_exits_130_with_one_line(tmp_path: Path) -> None:
    out = tmp_path / "views"
    proc = _start_and_wait(out, 20)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    text = err.decode()
    assert "Traceback" not in text
    assert [line for line in text.splitlines() if line.startswith("interrupted:")]
    _complete_images(out)


@pytest.mark.slow
def test_rerun_skips_finished_images_and_refuses_other_settings(tmp_path: Path) -> None:
    out = tmp_path / "views"
    settings = ViewSettings(width_px=64, height_px=48)
    selection = select_views(DEMO_DATA_DIR, ["demo_house"], "needed")
    prepare_out_dir(out, settings)
    plan = plan_render(selection, out, settings)
    assert plan.views_done == 0 and 100 < plan.views_total < DEMO_ALL_VIEWS
    written = run_render(plan, demo_skybox_dir(), out, settings, jobs=2)
    assert written == plan.views_total == len(list(out.rglob("*.jpg")))
    first = out / selection[0].scan / selection[0].viewpoint / f"{selection[0].view_indices[0]}.jpg"
    stamp = first.stat().st_mtime_ns
    again = plan_render(selection, out, settings)
    assert again.views_pending == 0 and run_render(again, demo_skybox_dir(), out, settings) == 0
    assert first.stat().st_mtime_ns == stamp
    args = ["views", "render", "--split", "demo", "--out", str(out), "--width", "64", "--height", "48"]
    code, stdout, _ = run_cli([*args, "--jobs", "1"])
    assert code == 0 and "wrote 0 views" in stdout
    code, _, err = run_cli([*args, "--quality", "80"])
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 1 and len(lines) == 1 and "jpeg_quality 95 -> 80" in lines[0] and "--out" in lines[0]


def test_png_format_and_bad_flags(tmp_path: Path) -> None:
    out = tmp_path / "png"
    vp = select_views(DEMO_DATA_DIR, ["demo_house"], "needed")[0]
    args = ["views", "render", "--split", "demo", "--out", str(out), "--viewpoints", vp.viewpoint]
    code, _, err = run_cli([*args, "--format", "png", "--width", "32", "--height", "24"])
    assert code == 0, err
    assert sorted(p.name for p in (out / "demo_house" / vp.viewpoint).iterdir()) == sorted(
        f"{ix}.png" for ix in vp.view_indices
    )
    for bad, message in (
        (["--format", "gif"], "unknown --format"),
        (["--vfov", "0"], "--vfov must be between"),
        (["--views", "some"], "unknown --views"),
        (["--jobs", "0"], "--jobs must be at least 1"),
    ):
        code, _, err = run_cli([*args, *bad])
        assert code != 0 and message in err and "Traceback" not in err, (bad, err)
    code, _, err = run_cli(["views", "render", "--out", str(out), "--scans", "demo_house"])
    assert code != 0 and "--skybox-dir is required" in err


def test_bytes_do_not_depend_on_the_thread_count(tmp_path: Path) -> None:
    settings = ViewSettings(width_px=96, height_px=72)
    selection = select_views(DEMO_DATA_DIR, ["demo_house"], "needed")[:6]
    folders = []
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        prepare_out_dir(out, settings)
        run_render(plan_render(selection, out, settings), demo_skybox_dir(), out, settings, jobs=jobs)
        folders.append({p.relative_to(out): p.read_bytes() for p in out.rglob("*.jpg")})
    assert folders[0] == folders[1] and len(folders[0]) == sum(len(v.view_indices) for v in selection)
