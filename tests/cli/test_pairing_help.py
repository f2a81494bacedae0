"""Every command that pairs runs says in its --help which one is the baseline."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app

runner = CliRunner()


@pytest.mark.parametrize("command", ["compare", "report", "sweep", "analyze"])
def test_the_baseline_is_named(command: str) -> None:
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    text = re.sub(r"[\s│]+", " ", result.output)
    assert re.search(r"baseline|compared with", text, re.I), text
    if command == "report":
        assert "the first is the baseline the others are paired against" in text
    if command == "analyze":
        assert "The first is the baseline" in text
