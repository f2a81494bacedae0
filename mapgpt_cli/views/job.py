"""The resumable batch render: viewpoints stream through a thread pool, each loads its skybox
once, renders its pending views and writes them atomically. Finished images are skipped on a
rerun. Threads, not processes: the numba kernel, OpenCV's codecs and file I/O release the GIL,
so threads use every core without copying strips between processes or leaving orphaned
workers behind after a kill."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mapgpt_cli.views.render import Camera, pack_cubemap, render_discretized
from mapgpt_cli.views.select import ViewpointViews
from mapgpt_cli.views.skybox import SkyboxSource, find_source, load_strip
from mapgpt_cli.views.writer import ViewSettings, encode_view, remove_stale_temps, view_path, write_atomic

ProgressCallback = Callable[[int], None]  # called with the number of views just written


@dataclass(frozen=True)
class RenderTask:
    """One viewpoint's views still to render."""

    viewpoint: ViewpointViews
    pending: tuple[int, ...]


@dataclass(frozen=True)
class RenderPlan:
    """What a render will do: the viewpoints with pending views, and how many views exist already."""

    tasks: tuple[RenderTask, ...]
    views_total: int
    views_done: int

    @property
    def views_pending(self) -> int:
        return self.views_total - self.views_done


def default_jobs() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def plan_render(selection: Sequence[ViewpointViews], out_dir: Path, settings: ViewSettings) -> RenderPlan:
    """Drop the views whose image already exists (a rerun resumes where the last one stopped)."""
    tasks = []
    total = done = 0
    for vp in selection:
        pending = tuple(
            ix
            for ix in vp.view_indices
            if not view_path(out_dir, vp.scan, vp.viewpoint, ix, settings.extension).exists()
        )
        total += len(vp.view_indices)
        done += len(vp.view_indices) - len(pending)
        if pending:
            tasks.append(RenderTask(vp, pending))
    return RenderPlan(tuple(tasks), total, done)


def render_viewpoint(
    task: RenderTask,
    source: SkyboxSource,
    out_dir: Path,
    settings: ViewSettings,
    progress: ProgressCallback,
    stop: threading.Event | None = None,
) -> int:
    """Load one viewpoint's strip, render and write its pending views; returns the number written."""
    vp = task.viewpoint
    cubemap = pack_cubemap(load_strip(source, vp.viewpoint))  # once per viewpoint, not per view
    rotation = vp.rotation_matrix()
    camera = Camera(settings.width_px, settings.height_px, settings.vfov_rad)
    folder = out_dir / vp.scan / vp.viewpoint
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(folder)
    buffer = np.empty((settings.height_px, settings.width_px, 3), dtype=np.uint8)
    written = 0
    for ix in task.pending:
        if stop is not None and stop.is_set():
            break  # Ctrl-C: the image in hand is finished, the rest waits for the rerun
        image = render_discretized(cubemap, rotation, ix, camera, out=buffer)
        write_atomic(view_path(out_dir, vp.scan, vp.viewpoint, ix, settings.extension), encode_view(image, settings))
        written += 1
        progress(1)
    return written


def _sources(plan: RenderPlan, skybox_dir: Path) -> dict[str, SkyboxSource]:
    scans = sorted({task.viewpoint.scan for task in plan.tasks})
    return {scan: find_source(skybox_dir, scan) for scan in scans}  # a scan with no skyboxes fails before any work


def run_render(
    plan: RenderPlan,
    skybox_dir: Path,
    out_dir: Path,
    settings: ViewSettings,
    jobs: int | None = None,
    progress: ProgressCallback | None = None,
) -> int:
    """Render a plan with `jobs` threads (default: all cores), streaming viewpoints; returns views written.

    The first error (missing or corrupt input) stops the render and is raised; Ctrl-C lets the
    viewpoints in hand finish their current image and re-raises KeyboardInterrupt.
    """
    sources = _sources(plan, skybox_dir)
    report = progress or (lambda n: None)
    workers = max(1, jobs or default_jobs())
    if workers == 1:
        return sum(render_viewpoint(t, sources[t.viewpoint.scan], out_dir, settings, report) for t in plan.tasks)
    written = 0
    tasks: Iterator[RenderTask] = iter(plan.tasks)
    executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mapgpt-render")
    in_flight: set[Future[int]] = set()
    stop = threading.Event()
    try:
        # Bounded in flight: memory holds about 2 strips per thread whatever the number of viewpoints.
        for task in tasks:
            in_flight.add(
                executor.submit(render_viewpoint, task, sources[task.viewpoint.scan], out_dir, settings, report, stop)
            )
            if len(in_flight) >= 2 * workers:
                finished, in_flight = _wait_some(in_flight)
                written += sum(f.result() for f in finished)
        while in_flight:
            finished, in_flight = _wait_some(in_flight)
            written += sum(f.result() for f in finished)
    finally:
        stop.set()  # an error or Ctrl-C: threads finish the image in hand, queued viewpoints are dropped
        executor.shutdown(wait=True, cancel_futures=True)
    return written


def _wait_some(in_flight: set[Future[int]]) -> tuple[set[Future[int]], set[Future[int]]]:
    finished, pending = wait(in_flight, return_when=FIRST_COMPLETED)
    return set(finished), set(pending)
