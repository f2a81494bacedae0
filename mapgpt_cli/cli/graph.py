"""`mapgpt graph ...`: look at the navigation graph the way an agent does."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.data.paths import resolve_data_dir
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.geometry import discretized_pose
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import CandidateRow, candidate_rows

FORMATS = ("table", "json")
TABLE_OBJECTS = 4  # objects per row in the table; the JSON form lists them all
PIPED_WIDTH = 140

graph_app = typer.Typer(help="Inspect navigation graphs: what an agent sees from a viewpoint.", no_args_is_help=True)


def rows_as_json(rows: list[CandidateRow]) -> str:
    return json.dumps(
        [
            {
                "viewpoint": r.candidate.viewpoint,
                "view_index": r.candidate.view_index,
                "heading": r.candidate.heading_rad,
                "elevation": r.candidate.elevation_rad,
                "distance_m": r.candidate.distance_m,
                "direction": r.direction,
                "objects": list(r.objects),
            }
            for r in rows
        ],
        indent=2,
    )


def rows_as_table(rows: list[CandidateRow], title: str) -> Table:
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD)
    table.add_column("#", justify="right")
    table.add_column("viewpoint", no_wrap=True, min_width=32)  # ids are copied from here: never fold them
    for name in ("view", "hdg°", "elev°", "dist m"):
        table.add_column(name, justify="right", no_wrap=True)
    table.add_column("direction", no_wrap=True)
    table.add_column("objects in view", overflow="fold")
    for k, r in enumerate(rows):
        objects = ", ".join(r.objects[:TABLE_OBJECTS]) + (
            f" (+{len(r.objects) - TABLE_OBJECTS})" if len(r.objects) > TABLE_OBJECTS else ""
        )
        table.add_row(
            str(k),
            r.candidate.viewpoint,
            str(r.candidate.view_index),
            f"{math.degrees(r.candidate.heading_rad):.0f}",
            f"{math.degrees(r.candidate.elevation_rad):+.0f}",
            f"{r.candidate.distance_m:.2f}",
            r.direction,
            objects or "-",
        )
    return table


@graph_app.command("candidates")
def candidates_command(
    scan: str = typer.Argument(..., metavar="SCAN", help="Scan id, e.g. zsNo4HB9uLZ (demo_house: the bundled demo)."),
    viewpoint: str = typer.Argument(..., metavar="VIEWPOINT", help="Viewpoint id (an included viewpoint of the scan)."),
    heading: float = typer.Option(
        0.0, "--heading", help="Agent heading in radians (snapped to 30° steps as the simulator does)."
    ),
    data_dir: Path | None = DataDirOption,
    fmt: str = typer.Option("table", "--format", help="table or json."),
) -> None:
    """List the navigable candidates at a viewpoint: view, direction phrase, distance, objects."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if not math.isfinite(heading):
        raise ConfigError(f"--heading must be a finite number of radians, got {heading}")
    root = resolve_data_dir(data_dir, scan=scan)
    rows = candidate_rows(load_scan(root, scan), viewpoint, heading, root)
    if fmt == "json":
        typer.echo(rows_as_json(rows))
        return
    console = Console()
    if not console.is_terminal:
        console = Console(width=PIPED_WIDTH)  # piped output has no width to fit: don't squeeze the ids
    if not rows:
        console.print(f"viewpoint {viewpoint} has no navigable neighbours")
        return
    facing = math.degrees(discretized_pose(heading, 0.0).heading_rad)
    console.print(rows_as_table(rows, f"{scan} / {viewpoint}: {len(rows)} candidates, agent facing {facing:.0f}°"))


def register(app: typer.Typer) -> None:
    app.add_typer(graph_app, name="graph")
