"""`mapgpt cache merge`: fold the response caches of sharded runs into one."""

from __future__ import annotations

from pathlib import Path

import typer

from mapgpt_cli.llm.cache_merge import merge_caches

cache_app = typer.Typer(help="Response cache tools.", no_args_is_help=True)


@cache_app.command("merge")
def merge_command(
    sources: list[Path] = typer.Argument(..., metavar="SRC...", help="Cache files or --cache-dir folders."),
    into: Path = typer.Option(
        ..., "--into", metavar="DST", help="Cache file or folder to merge into (created if missing)."
    ),
) -> None:
    """Copy every cached reply of SRC... into DST; replies already in DST are kept as they are."""
    report = merge_caches(sources, into)
    typer.echo(
        f"merged {report.rows_read} replies from {report.sources} caches into {into}: {report.added} new, "
        f"{report.already_present} already there"
        + (f", {report.conflicting} answered differently (DST's reply kept)" if report.conflicting else "")
    )


def register(app: typer.Typer) -> None:
    app.add_typer(cache_app, name="cache")
