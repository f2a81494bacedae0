"""Flags that several commands share, so they are spelled and documented once."""

from __future__ import annotations

from typing import Any

import typer

from mapgpt_cli.config import Dataset

DataDirOption: Any = typer.Option(
    None, "--data-dir", help="Data folder (default: $MAPGPT_DATA, else the per-user data folder)."
)
DatasetOption: Any = typer.Option(Dataset.R2R.value, "--dataset", help="r2r, reverie (original release) or reverie-v2.")
FormatOption: Any = typer.Option("table", "--format", help="table, json, csv or markdown.")
SplitOption: Any = typer.Option(
    "demo", "--split", help="train, val_seen, val_unseen, test, 72scenes (R2R), val_unseen_500 (REVERIE), demo."
)
