"""`mapgpt replay EPISODE_ID`: one episode of a run step by step in the terminal, optionally as a PNG."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.report.replay import build_replay, load_replay
from mapgpt_cli.report.replay_render import render_replay
from mapgpt_cli.runs.lookup import DEFAULT_RUNS_ROOT
from mapgpt_cli.runs.manifest import agent_label, object_source_label

_PIPE_WIDTH = 120  # panel width when stdout is not a terminal (rich would use 80)
_RUN_HELP = f"Run directory (default: the most recently modified one under ./{DEFAULT_RUNS_ROOT} holding the episode)."


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def replay(
        episode_id: str = typer.Argument(..., metavar="EPISODE_ID", help="Instruction id, e.g. 4332_0."),
        run: Path | None = typer.Option(None, "--run", help=_RUN_HELP),
        png: Path | None = typer.Option(
            None, "--png", help="Also draw a top-down map of the episode to this PNG file."
        ),
        data_dir: Path | None = DataDirOption,
        full: bool = typer.Option(
            False, "--full", help="Show every prompt section (history, previous planning, images) and the raw replies."
        ),
    ) -> None:
        """Replay one episode of a run: prompts, replies, actions and the distance to the goal after each step."""
        inputs = load_replay(episode_id, run_dir=run, data_dir=data_dir)
        err = Console(stderr=True, highlight=False, markup=False, soft_wrap=True)
        if run is None:  # picked for the user: say which run, so that a stale one is noticed
            err.print(f"reading run {inputs.run_dir} (the newest holding {episode_id}; --run picks another)")
        for note in inputs.notes:
            err.print(f"warning: {note}")
        view = build_replay(
            inputs.scan,
            inputs.episode,
            inputs.line,
            data_dir=inputs.data_dir,
            objects=object_source_label(inputs.manifest),
            agent=agent_label(inputs.manifest),
        )
        out = Console(highlight=False)
        if not out.is_terminal:
            out = Console(highlight=False, width=_PIPE_WIDTH)
        if png is not None:
            from mapgpt_cli.report.plot import draw_episode_png  # pulls in matplotlib only when asked

            # Drawn first, so that an unwritable path fails before the long terminal view.
            draw_episode_png(inputs.scan, inputs.episode, inputs.line, png, target=view.target, agent=view.agent)
        out.print(render_replay(view, full=full))
        if png is not None:
            err.print(f"wrote {png}")
