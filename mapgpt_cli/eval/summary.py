"""Many episodes' metrics -> a per-episode table and the benchmark summary.

REVERIE runs that ground (`--grounding`, or a submission with `predObjId`) add `rgs` and `rgspl`
(percent) after the other keys; other summaries have neither.

Summary units: `ne` and `tl` in metres, `steps` in moves per episode, `episodes` a count, every
other value a percentage (SR 16.01 means 16.01 %, not 0.1601). `backtrack_corrected_ratio` is the
share of the backtracking episodes that corrected, None when no episode backtracked.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import numpy as np

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.eval.metrics import EpisodeMetrics

if TYPE_CHECKING:
    import pandas as pd

SUMMARY_KEYS = (
    "episodes",
    "ne",
    "osr",
    "sr",
    "spl",
    "ndtw",
    "sdtw",
    "cls",
    "tl",
    "steps",
    "backtrack_ratio",
    "backtrack_corrected_ratio",
)
# REVERIE remote grounding: in a summary only when its episodes were grounded (--grounding, or predObjId).
GROUNDING_KEYS = ("rgs", "rgspl")
PERCENT_KEYS = (
    "osr",
    "sr",
    "spl",
    "ndtw",
    "sdtw",
    "cls",
    "backtrack_ratio",
    "backtrack_corrected_ratio",
    *GROUNDING_KEYS,
)
SUMMARY_UNITS = {key: "%" for key in PERCENT_KEYS} | {"episodes": "count", "ne": "m", "tl": "m", "steps": "moves"}
GROUP_KEYS = ("scan",)

# summary key -> the EpisodeMetrics field it averages (percent keys are scaled by 100)
MEAN_FIELDS = {
    "ne": "nav_error",
    "osr": "oracle_success",
    "sr": "success",
    "spl": "spl",
    "ndtw": "ndtw",
    "sdtw": "sdtw",
    "cls": "cls",
    "tl": "trajectory_length",
    "steps": "steps",
    "backtrack_ratio": "backtracked",
    "rgs": "rgs",
    "rgspl": "rgspl",
}


def grounded(metrics: Sequence[EpisodeMetrics]) -> bool:
    """Whether these episodes carry grounding scores (RGS, RGSPL): all of them, and at least one."""
    return bool(metrics) and all(m.rgs is not None for m in metrics)


def episodes_frame(metrics: Sequence[EpisodeMetrics]) -> pd.DataFrame:
    """One row per episode, one column per EpisodeMetrics field (metres, 0/1 flags, scores in [0, 1])."""
    import pandas as pd  # loaded by the tables that need it, not by every command

    columns = [f.name for f in fields(EpisodeMetrics)]
    return pd.DataFrame([m.as_dict() for m in metrics], columns=columns)


def summarize(metrics: Sequence[EpisodeMetrics]) -> dict[str, float | int | None]:
    """The benchmark summary of a set of episodes; see the module docstring for units."""
    summary: dict[str, float | int | None] = {"episodes": len(metrics)}
    keys = SUMMARY_KEYS + GROUNDING_KEYS if grounded(metrics) else SUMMARY_KEYS
    for key, field_name in MEAN_FIELDS.items():
        if key not in keys:
            continue
        if not metrics:
            summary[key] = None
            continue
        mean = float(np.mean([float(getattr(m, field_name)) for m in metrics]))
        summary[key] = mean * 100.0 if key in PERCENT_KEYS else mean
    corrected = [m.backtrack_corrected for m in metrics if m.backtracked]
    summary["backtrack_corrected_ratio"] = 100.0 * sum(map(bool, corrected)) / len(corrected) if corrected else None
    return {key: summary[key] for key in keys}


def summarize_lines(lines: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Summary of run-directory episode records, from their "metrics" (records without metrics are skipped)."""
    known = {f.name for f in fields(EpisodeMetrics)}
    metrics = [
        EpisodeMetrics(**{k: v for k, v in line["metrics"].items() if k in known})
        for line in lines
        if line.get("metrics")
    ]
    return summarize(metrics)


def summarize_by(metrics: Sequence[EpisodeMetrics], by: str = "scan") -> dict[str, dict[str, float | int | None]]:
    """Summaries per group (sorted by group name); `by` is an EpisodeMetrics field such as "scan"."""
    return {name: summarize(items) for name, items in group_metrics(metrics, by).items()}


def group_metrics(metrics: Sequence[EpisodeMetrics], by: str = "scan") -> dict[str, list[EpisodeMetrics]]:
    """Episodes per group, sorted by group name, in their original order within a group."""
    if by not in GROUP_KEYS:
        raise ConfigError(f"cannot break down by {by!r}; choose one of {', '.join(GROUP_KEYS)}")
    groups: dict[str, list[EpisodeMetrics]] = {}
    for m in metrics:
        groups.setdefault(str(getattr(m, by)), []).append(m)
    return dict(sorted(groups.items()))


def summary_frame(metrics: Sequence[EpisodeMetrics], by: str = "scan") -> pd.DataFrame:
    """The `summarize_by` breakdown as a DataFrame indexed by group."""
    import pandas as pd

    keys = SUMMARY_KEYS + GROUNDING_KEYS if grounded(metrics) else SUMMARY_KEYS
    table = pd.DataFrame.from_dict(summarize_by(metrics, by), orient="index", columns=list(keys))
    table.index.name = by
    return table
