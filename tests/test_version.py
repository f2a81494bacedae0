"""One version everywhere: the package, the installed distribution, the newest CHANGELOG release."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

from mapgpt_cli import __version__

CHANGELOG = Path(__file__).resolve().parents[1] / "CHANGELOG.md"


def test_the_installed_distribution_and_the_changelog_carry_the_packages_version() -> None:
    assert re.fullmatch(r"\d+\.\d+\.\d+", __version__)
    assert metadata.version("mapgpt-cli") == __version__  # pyproject.toml reads it from mapgpt_cli
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\]", CHANGELOG.read_text(), flags=re.M)
    assert releases and releases[0] == __version__
