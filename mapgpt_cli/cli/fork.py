"""`mapgpt fork RUN --at K`: re-run RUN's episodes from their state after K steps under another configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from mapgpt_cli.cli.config_options import options_of, takes_options
from mapgpt_cli.cli.options import quiet_option
from mapgpt_cli.cli.score import render_run_summary
from mapgpt_cli.config import DATA_PANEL, OUTPUT_PANEL, AgentConfig, ClientConfig, RunConfig
from mapgpt_cli.runs.fork import ForkChoice, execute_fork, fork_config, load_parent, plan_fork

# Every run flag, as `mapgpt run` takes it; a flag given here replaces the parent's recorded value.
FORK_OPTIONS = options_of(
    ClientConfig,
    AgentConfig,
    RunConfig,
    panels=True,
    skip=("dataset", "split", "subset_seed", "limit", "shard", "episodes_file"),  # RUN's episodes are the choice
    help={"episode_ids": "Comma-separated instruction ids of RUN to fork.", "out": "The fork's run directory."},
)


@takes_options(FORK_OPTIONS, "flags")
def fork_command(
    ctx: typer.Context,
    flags: dict[str, Any],
    run: Path = typer.Argument(..., help="The parent run directory."),
    at: int = typer.Option(..., "--at", help="Replay the first K steps of each episode from RUN's log, then decide."),
    all_episodes: bool = typer.Option(
        False, "--all", help="Fork every finished episode of RUN.", rich_help_panel=DATA_PANEL
    ),
    outcome: str | None = typer.Option(
        None,
        "--class",
        help="Fork RUN's episodes of one outcome class (as `mapgpt analyze` names them, e.g. lost).",
        rich_help_panel=DATA_PANEL,
    ),
    quiet: bool = quiet_option(OUTPUT_PANEL),
) -> None:
    """Re-run RUN's episodes from step K with other run flags (--llm, --agent, --prompts, ...); writes a run directory.

    A flag not given keeps RUN's recorded value (the defaults shown are those of `mapgpt run`).
    """
    given_config = RunConfig.from_flags(flags)
    given = [name for name in flags if _from_command_line(ctx, name)]
    parent = load_parent(run)
    config = fork_config(given_config, parent, given)
    choice = ForkChoice(episodes=given_config.episode_ids, all=all_episodes, outcome=outcome)
    plan = plan_fork(config, parent, choice, at)
    result = execute_fork(plan)
    stdout = Console(highlight=False, width=None if Console().is_terminal else 200)
    stdout.print(render_run_summary(result.run, reverie_spl=plan.config.reverie_spl.value))
    console = Console(stderr=True)
    notes = [
        f"forked {len(plan.episodes)} episodes of {run} at step {at}: run directory {result.run_dir}",
        f"next: `mapgpt compare {run} {result.run_dir}` (the same command resumes the fork)",
    ]
    if result.progress.skipped:
        notes.insert(1, f"resumed: {result.progress.skipped} episodes were already finished")
    for note in [] if quiet else notes:
        console.print(note, soft_wrap=True, markup=False, highlight=False)


def _from_command_line(ctx: typer.Context, name: str) -> bool:
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def register(app: typer.Typer) -> None:
    app.command("fork")(fork_command)
