"""Flags that several commands share, so they are spelled and documented once."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

DataDirOption = typer.Option(
    None, "--data-dir", help="Data folder (default: $MAPGPT_DATA, else the per-user data folder)."
)
DatasetOption = typer.Option("r2r", "--dataset", help="r2r, reverie (original release) or reverie-v2.")
SplitOption = typer.Option(
    "val_unseen", "--split", help="train, val_seen, val_unseen, test, 72scenes (R2R), val_unseen_500 (REVERIE), demo."
)
FormatOption = typer.Option("table", "--format", help="table, json, csv or markdown.")

__all__ = ["DataDirOption", "DatasetOption", "SplitOption", "FormatOption", "Optional", "Path"]
