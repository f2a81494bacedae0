"""A sweep's table as an HTML page (`mapgpt sweep --table --html FILE`), each cell linked to its run."""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

from mapgpt_cli import __version__
from mapgpt_cli.errors import require_folder_of
from mapgpt_cli.report.html import SWEEP_TEMPLATE, BuiltReport, _environment
from mapgpt_cli.sweep.table import SweepTable, sweep_page_rows


def build_sweep_report(table: SweepTable, out: Path, *, title: str) -> BuiltReport:
    """A page with a sweep's table, each cell linked to its run directory (relative to `out`)."""
    require_folder_of(Path(out))
    headers, rows = sweep_page_rows(table)
    for row in rows:
        row["href"] = os.path.relpath(Path(row.pop("run_dir")).resolve(), Path(out).resolve().parent)
    html = (
        _environment()
        .get_template(SWEEP_TEMPLATE)
        .render(
            title=title,
            caption=table.title,
            headers=headers,
            rows=rows,
            axes=len(table.axes),
            baseline=table.baseline,
            resamples=table.bootstrap.resamples,
            seed=table.bootstrap.seed,
            version=__version__,
            generated=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        )
    )
    scored = [row.report for row in table.rows if row.report is not None]
    return BuiltReport(html=html, episodes=sum(len(r.metrics) for r in scored), runs=len(table.rows))
