"""`mapgpt views ...`: render the images the one-stage agent is shown from Matterport3D skyboxes, and caption them."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import DataDirOption, DatasetOption
from mapgpt_cli.cli.progress import counting_bar
from mapgpt_cli.cli.views_caption import caption_command
from mapgpt_cli.data.paths import DEMO_SPLIT, resolve_data_dir

views_app = typer.Typer(
    help="Render the discretised views an agent sees from Matterport3D skyboxes; caption them with a vision model.",
    no_args_is_help=True,
)


def _split_list(text: str | None) -> list[str] | None:
    return [item.strip() for item in text.split(",") if item.strip()] if text else None


@views_app.command("render")
def render_command(
    out: Path = typer.Option(
        ..., "--out", help="Views folder: OUT/<scan>/<viewpoint>/<view_index>.jpg (for --images)."
    ),
    skybox_dir: Path | None = typer.Option(
        None,
        "--skybox-dir",
        help="Folder of <scan>/matterport_skybox_images/ (strips or six faces) or <scan>/matterport_skybox_images.zip "
        "(default for --split demo: the packaged demo skyboxes).",
    ),
    dataset: str = DatasetOption,
    split: str | None = typer.Option(
        None, "--split", help="Render the scans of this split's episodes (demo: no data)."
    ),
    scans: str | None = typer.Option(None, "--scans", help="Comma-separated scan ids (instead of --split)."),
    viewpoints: str | None = typer.Option(None, "--viewpoints", help="Only these viewpoints (comma-separated)."),
    views: str = typer.Option(
        "needed",
        "--views",
        help="needed (the views of each viewpoint's candidates), all 36, or navgpt (NavGPT's 8 directions x 3 "
        "elevations, images 36..59).",
    ),
    width: int = typer.Option(640, "--width", help="Image width in pixels."),
    height: int = typer.Option(480, "--height", help="Image height in pixels."),
    vfov: float = typer.Option(60.0, "--vfov", help="Vertical field of view in degrees."),
    image_format: str = typer.Option("jpg", "--format", help="jpg (what --images reads) or png."),
    quality: int = typer.Option(95, "--quality", help="JPEG quality 1..100."),
    jobs: int | None = typer.Option(None, "--jobs", help="Threads rendering in parallel (default: all cores)."),
    data_dir: Path | None = DataDirOption,
) -> None:
    """Render each viewpoint's views as the Matterport3D Simulator does; a rerun resumes."""
    # Imported here: numba and OpenCV take about a second to load, which no other command should pay.
    from mapgpt_cli.views import (
        ViewSettings,
        default_jobs,
        demo_skybox_dir,
        plan_render,
        prepare_out_dir,
        resolve_scans,
        run_render,
        select_views,
    )

    if skybox_dir is None:
        if split != DEMO_SPLIT:
            raise typer.BadParameter("--skybox-dir is required (only --split demo has packaged skyboxes)")
        skybox_dir = demo_skybox_dir()
    root = resolve_data_dir(data_dir, split=split)
    settings = ViewSettings(width, height, vfov, image_format, quality if image_format == "jpg" else None)
    if jobs is not None and jobs < 1:
        raise typer.BadParameter(f"--jobs must be at least 1, got {jobs}")
    scan_ids = resolve_scans(root, dataset, split, _split_list(scans))
    selection = select_views(root, scan_ids, views, _split_list(viewpoints))
    prepare_out_dir(out, settings)
    plan = plan_render(selection, out, settings)
    console = Console(stderr=True)
    threads = jobs or default_jobs()
    console.print(
        f"{len(selection)} viewpoints in {len(scan_ids)} scan(s), {plan.views_total} views "
        f"({plan.views_done} already there), {threads} thread(s) -> {out}"
    )
    started = time.perf_counter()
    progress = counting_bar(console, "views", extra="rate")
    written = 0
    with progress:
        bar = progress.add_task("views", total=plan.views_pending, rate="")

        def advance(count: int) -> None:
            nonlocal written
            written += count
            rate = written / max(time.perf_counter() - started, 1e-9)
            progress.update(bar, advance=count, rate=f"{rate:.0f} views/s")

        try:
            run_render(plan, skybox_dir, out, settings, jobs=threads, progress=advance)
        except KeyboardInterrupt:
            progress.stop()
            typer.secho(
                f"interrupted: {written} views written, finished images are kept; run the same command to resume",
                err=True,
                fg="yellow",
            )
            raise typer.Exit(130) from None
    elapsed = time.perf_counter() - started
    per_view = f", {1000 * elapsed / written:.1f} ms per view" if written else ""
    typer.echo(f"wrote {written} views to {out} in {elapsed:.1f} s{per_view}")


views_app.command("caption")(caption_command)


def register(app: typer.Typer) -> None:
    app.add_typer(views_app, name="views")
