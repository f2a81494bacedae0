"""`mapgpt report`: one self-contained HTML file (inline CSS, JS and SVG; no network) for one or more runs.

The page holds the score table with bootstrap intervals, the paired comparison when there are
several runs, and a sortable, filterable episode table of the first run. Per-episode details live
in a `<script type="application/json">` block and are rendered by the page's script on click, so a
full val_unseen run opens quickly. Templates are package data under `report/templates/`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape

from mapgpt_cli import __version__
from mapgpt_cli.data.episodes import Episode
from mapgpt_cli.data.objects import sightings_at
from mapgpt_cli.errors import ConfigError, DataError, cannot_write, require_folder_of
from mapgpt_cli.eval.stats import DEFAULT_BOOTSTRAP, Bootstrap
from mapgpt_cli.eval.submission import ScoreReport
from mapgpt_cli.report.compare import LABELS, NamedComparison, compare_reports, format_p
from mapgpt_cli.report.html_analysis import analysis_view, build_analysis
from mapgpt_cli.report.html_data import ImageTable, episode_record, other_outcomes, outcome
from mapgpt_cli.report.tables import columns_for, score_cells
from mapgpt_cli.runs.lookup import run_episodes
from mapgpt_cli.runs.manifest import agent_label
from mapgpt_cli.runs.scoring import ScoreOptions, score_run
from mapgpt_cli.runs.store import LoadedRun, load_run
from mapgpt_cli.sim.scan import Scan, load_scan

TEMPLATE = "report.html.j2"
SWEEP_TEMPLATE = "sweep.html.j2"


@dataclass(frozen=True)
class BuiltReport:
    """The page's HTML, how many episodes it lists, and warnings met while reading the runs."""

    html: str
    episodes: int
    runs: int
    notes: tuple[str, ...] = ()


def _environment() -> Environment:
    return Environment(
        loader=PackageLoader("mapgpt_cli.report", "templates"),
        autoescape=select_autoescape(["html", "j2"]),
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def script_json(payload: Any) -> str:
    """JSON safe inside a <script> element: no `<`, `>` or `&` can end the element or open a comment."""
    text = json.dumps(payload, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _load(path: Path) -> tuple[LoadedRun, tuple[str, ...]]:
    if not path.is_dir():
        raise ConfigError(f"{path} is not a run directory; `mapgpt report` reads run directories made by `mapgpt run`")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = load_run(path)
    if not run.episodes:
        raise DataError(f"run {path} has no finished episode yet; nothing to report")
    return run, tuple(str(w.message) for w in caught)


def _score(run: LoadedRun, name: str, data_dir: Path | None) -> ScoreReport | None:
    try:
        return score_run(run, ScoreOptions(data_dir=data_dir, allow_partial=True), name=name)
    except DataError:
        return None  # a test split has no ground truth: the page shows the episodes without scores


def _target_name(data_dir: Path, episode: Episode) -> str | None:
    if not episode.target_obj_id:
        return None
    for viewpoint in episode.goal_viewpoints:
        for sighting in sightings_at(data_dir, episode.scan, viewpoint):
            if sighting.obj_id == episode.target_obj_id:
                return f"{sighting.name} (object {episode.target_obj_id})"
    return f"object {episode.target_obj_id}"


def _episodes(run: LoadedRun, data_dir: Path | None) -> tuple[Path, dict[str, Episode]]:
    folder, episodes = run_episodes(run, data_dir)
    return folder, {ep.instr_id: ep for ep in episodes}


def _comparison_view(c: NamedComparison) -> dict[str, Any]:
    r = c.result
    return {
        "run": c.run,
        "baseline": c.baseline,
        "episodes": r.episodes,
        "baseline_only": len(r.baseline_only_ids),
        "run_only": len(r.run_only_ids),
        "rows": [
            {
                "label": LABELS.get(key, key),
                "baseline": f"{d.baseline:.2f}",
                "run": f"{d.run:.2f}",
                "delta": f"{d.delta:+.2f}",
                "ci": f"[{d.ci[0]:+.2f}, {d.ci[1]:+.2f}]",
                "clear": d.ci[0] > 0 or d.ci[1] < 0,
            }
            for key, d in r.metrics.items()
        ],
        "success": r.success,
        "p": format_p(r.success.mcnemar_p),
    }


def build_report(
    run_paths: Sequence[Path],
    out: Path,
    *,
    data_dir: Path | None = None,
    embed_images: bool = False,
    bootstrap: Bootstrap = DEFAULT_BOOTSTRAP,
    names: Sequence[str] | None = None,
) -> BuiltReport:
    """The report page for runs (the first one's episodes are listed); `out`, where it will be written, places the image links."""
    if not run_paths:
        raise ConfigError("give at least one run directory")
    require_folder_of(Path(out))
    names = list(names) if names else [Path(p).resolve().name for p in run_paths]
    loaded = [_load(Path(p)) for p in run_paths]
    runs = [run for run, _ in loaded]
    reports = [_score(run, name, data_dir) for run, name in zip(runs, names, strict=True)]
    scored = [r for r in reports if r is not None]
    comparisons: list[NamedComparison] = []
    if len(scored) > 1 and scored[0] is reports[0]:
        comparisons = compare_reports(scored[0], scored[1:], bootstrap)

    analysis, why_not = build_analysis(runs, names, data_dir, bootstrap)
    analysis_page = analysis_view(analysis, why_not) if analysis is not None else None
    first = runs[0]
    folder, episodes = _episodes(first, data_dir)
    images = ImageTable(report_dir=Path(out).parent, embed=embed_images)
    others = [{str(line.get("instr_id")): line for line in run.episodes} for run in runs[1:]]
    scans: dict[str, Scan] = {}
    rows: list[dict[str, Any]] = []
    details: list[dict[str, Any]] = []
    for line in first.episodes:
        instr_id = str(line.get("instr_id"))
        episode = episodes.get(instr_id)
        if episode is None:
            raise DataError(
                f"episode {instr_id} of run {first.path} is not in its split under {folder}; pass --data-dir"
            )
        if episode.scan not in scans:
            scans[episode.scan] = load_scan(folder, episode.scan)
        details.append(episode_record(scans[episode.scan], episode, line, images, _target_name(folder, episode)))
        rows.append(
            {
                "id": instr_id,
                "scan": episode.scan,
                **outcome(line),
                "class": analysis_page["by_id"].get(instr_id) if analysis_page else None,
                "others": other_outcomes(instr_id, others),
            }
        )

    manifest = first.manifest
    payload = {"episodes": details, "images": images.sources, "runs": names}
    html = (
        _environment()
        .get_template(TEMPLATE)
        .render(
            title=f"mapgpt report: {', '.join(names)}",
            names=names,
            dataset=manifest.get("dataset", "?"),
            split=manifest.get("split", "?"),
            agents=[agent_label(run.manifest) for run in runs],
            headers=[header for _, header, _ in columns_for(scored)],
            score_rows=score_cells(scored, bootstrap) if scored else [],
            unscored=[name for name, r in zip(names, reports, strict=True) if r is None],
            ci=bootstrap,
            comparisons=[_comparison_view(c) for c in comparisons],
            analysis=analysis_page,
            analysis_note=why_not,
            rows=rows,
            scans=sorted({row["scan"] for row in rows}),
            payload=script_json(payload),
            version=__version__,
            generated=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        )
    )
    return BuiltReport(
        html=html, episodes=len(rows), runs=len(run_paths), notes=tuple(note for _, notes in loaded for note in notes)
    )


def write_report(built: BuiltReport, out: Path) -> int:
    """Write a built report to `out`, the path it was built for; the file's size in bytes."""
    out = Path(out)
    try:
        out.write_text(built.html, encoding="utf-8")
    except OSError as exc:
        raise cannot_write(out, exc) from None
    return out.stat().st_size
