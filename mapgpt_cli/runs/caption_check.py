"""Before a text run sends anything: does its captions file describe the views the agent will be shown?

A file for another dataset, split or scan set would otherwise run to the end with 'no description
available' everywhere, and be paid for. None covered is refused; a partial file is one warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mapgpt_cli.agent.factory import text_captions_file
from mapgpt_cli.agent.registry import spec_of
from mapgpt_cli.config import RunConfig
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.errors import DataError
from mapgpt_cli.views.coverage import caption_coverage, direction_coverage


class CaptionCoverageWarning(UserWarning):
    """The captions file describes only some of the views the run's agent can be shown."""


def check_caption_coverage(config: RunConfig, data_dir: Path, episodes: Sequence[Episode]) -> dict[str, Any] | None:
    """The manifest's `captions` record of a text run (None when no captions are read); refuse a file that covers none."""
    path = text_captions_file(config)
    if path is None:
        return None
    # Deferred: observations pull in the image helpers of llm/, which a baseline run never loads.
    from mapgpt_cli.agent.observations import NO_DESCRIPTION, load_captions

    by_direction = spec_of(config.agent).captions_cover == "directions"
    count = direction_coverage if by_direction else caption_coverage
    coverage = count(data_dir, (ep.scan for ep in episodes), load_captions(path))
    scans = f"{coverage.scans} scan{'s' if coverage.scans != 1 else ''}"
    # Which views were counted, so the figure can be checked (and the file completed).
    unit = "directions" if by_direction else "views"
    counted = f"the agent can be shown on the run's {scans} " + (
        "(each viewpoint's 8 directions, by a caption of one of its `--views navgpt` views or a horizon view)"
        if by_direction
        else "(each viewpoint's candidate views, as `mapgpt views caption --views needed` picks them)"
    )
    if coverage.views and not coverage.covered:
        raise DataError(
            f"captions file {path} describes none of the {coverage.views:,} {unit} {counted}; "
            "give captions of this run's scans (make them with `mapgpt views caption`)"
        )
    if coverage.missing:
        warnings.warn(
            f"captions file {path} describes {coverage.covered:,} of the {coverage.views:,} {unit} "
            f"({coverage.percent:.0f}%) {counted}; the other {coverage.missing:,} will read '{NO_DESCRIPTION}'",
            CaptionCoverageWarning,
            stacklevel=2,
        )
    return {"file": str(path), **coverage.to_json()}
