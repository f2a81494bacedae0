"""`mapgpt views ...`: the panorama views an agent is shown, and their captions."""

from __future__ import annotations

import typer

from mapgpt_cli.cli.views_caption import caption_command

views_app = typer.Typer(help="Panorama views: caption them with a vision model.", no_args_is_help=True)
views_app.command("caption")(caption_command)


def register(app: typer.Typer) -> None:
    app.add_typer(views_app, name="views")
