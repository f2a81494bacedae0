"""`mapgpt export RUN --out FILE`: write a run's trajectories as a leaderboard submission."""

from __future__ import annotations

from pathlib import Path

import typer

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.runs.export import export_run


def _warn(text: str) -> None:
    typer.secho(f"warning: {text}", err=True, fg="yellow")


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export(
        run: Path = typer.Argument(..., metavar="RUN", help="A run directory."),
        out: Path = typer.Option(..., "--out", help="The submission JSON file to write."),
        data_dir: Path | None = DataDirOption,
    ) -> None:
        """Write a run's trajectories as a leaderboard submission: [{"instr_id", "trajectory"}], REVERIE with predObjId after --grounding."""
        written = export_run(run, out, data_dir=data_dir)
        for note in written.notes:
            _warn(note)
        if written.entries < written.split_size:
            _warn(
                f"{out} holds {written.entries} of the {written.split_size} episodes of {written.dataset} "
                f"{written.split}; a leaderboard expects all of them"
            )
        if written.failed:
            _warn(
                f"{written.failed} of them ended with an API error or an unparseable reply; "
                f"`mapgpt run --retry-failed {run}` re-runs them before you submit"
            )
        if written.grounded:
            kind = "with predObjId"
        else:
            kind = "navigation only: no predObjId" if written.dataset.startswith("reverie") else "R2R format"
        typer.echo(f"wrote {out}: {written.entries} trajectories of {written.dataset} {written.split} ({kind})")
