"""`mapgpt replay EPISODE_ID`: one episode of a run step by step in the terminal, optionally as a PNG."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mapgpt_cli.cli.options import DataDirOption
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.report.replay import build_replay, load_replay
from mapgpt_cli.report.replay_pair import load_paired_replay, render_paired_replay
from mapgpt_cli.report.replay_render import render_replay
from mapgpt_cli.runs.lookup import DEFAULT_RUNS_ROOT
from mapgpt_cli.runs.manifest import agent_label, object_source_label

_PIPE_WIDTH = 120  # panel width when stdout is not a terminal (rich would use 80)
_RUN_HELP = f"Run directory (default: the most recently modified one under ./{DEFAULT_RUNS_ROOT} holding the episode)."


def _replay_pair(
    episode_id: str, run: Path | None, against: Path, data_dir: Path | None, *, png: Path | None, full: bool
) -> None:
    """The side-by-side view of `--against`: one compact row per step, no prompts."""
    for flag, given in (("--png", png is not None), ("--full", full)):
        if given:
            raise ConfigError(f"{flag} shows one run; drop --against to use it")
    pair, notes = load_paired_replay(episode_id, run, against, data_dir)
    err = Console(stderr=True, highlight=False, markup=False, soft_wrap=True)
    if run is None:  # picked for the user, as without --against
        err.print(f"reading run {pair.left.run_dir} (the newest holding {episode_id}; --run picks another)")
    for note in notes:
        err.print(f"warning: {note}")
    out = Console(highlight=False)
    if not out.is_terminal:
        out = Console(highlight=False, width=_PIPE_WIDTH)
    out.print(render_paired_replay(pair))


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
        against: Path | None = typer.Option(
            None,
            "--against",
            metavar="RUN2",
            help="Another run of the same episodes: show both side by side, the first step where they differ marked.",
        ),
    ) -> None:
        """Replay one episode of a run: prompts, replies, actions and the distance to the goal after each step."""
        if against is not None:
            _replay_pair(episode_id, run, against, data_dir, png=png, full=full)
            return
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
