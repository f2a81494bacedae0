"""`mapgpt graph candidates`: JSON and table output on real data, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import candidate_rows, panorama_candidates
from tests.support.cli import assert_one_line_error, run_mapgpt

SCAN = "17DRP5sb8fy"
VIEWPOINT = "5e9f4f8654574e699480e90ecdd150c8"  # four candidates, one with an annotated chair in view

runner = CliRunner()


def _json(data_dir: Path, *extra: str) -> list[dict]:
    result = runner.invoke(
        app, ["graph", "candidates", SCAN, VIEWPOINT, "--data-dir", str(data_dir), "--format", "json", *extra]
    )
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_json_lists_every_candidate_with_its_view(data_dir: Path) -> None:
    rows = _json(data_dir)
    cands = panorama_candidates(load_scan(data_dir, SCAN), VIEWPOINT)
    assert [r["viewpoint"] for r in rows] == [c.viewpoint for c in cands]
    for row, cand in zip(rows, cands, strict=False):
        assert {"viewpoint", "view_index", "heading", "elevation", "distance_m", "direction", "objects"} <= set(row)
        assert (row["view_index"], row["heading"], row["elevation"]) == (
            cand.view_index,
            cand.heading_rad,
            cand.elevation_rad,
        )
        assert row["distance_m"] == pytest.approx(cand.distance_m)
    assert [r["direction"] for r in rows] == ["go forward", "turn right", "turn around", "turn left"]
    assert rows[0]["objects"] == ["chair"]


def test_heading_is_discretised_before_directions_are_named(data_dir: Path) -> None:
    # 3.0 rad snaps to 180 degrees: forward becomes around, right becomes left.
    rows = _json(data_dir, "--heading", "3.0")
    assert [r["direction"] for r in rows] == ["turn around", "turn left", "turn left", "turn right"]
    negative = _json(data_dir, "--heading", "-1.6")  # snaps to 270 degrees
    scan = load_scan(data_dir, SCAN)
    expected = [r.direction for r in candidate_rows(scan, VIEWPOINT, 3 * 3.141592653589793 / 2, data_dir)]
    assert [r["direction"] for r in negative] == expected


def test_table_shows_ids_directions_and_objects(data_dir: Path) -> None:
    result = runner.invoke(app, ["graph", "candidates", SCAN, VIEWPOINT, "--data-dir", str(data_dir)])
    assert result.exit_code == 0, result.output
    for cand in panorama_candidates(load_scan(data_dir, SCAN), VIEWPOINT):
        assert cand.viewpoint in result.stdout  # full ids, never folded or cut
    assert "go forward" in result.stdout and "chair" in result.stdout and "4 candidates" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nosuchscan", VIEWPOINT], "scan nosuchscan is unknown"),
        ([SCAN, "nosuchviewpoint"], "viewpoint nosuchviewpoint is not an included viewpoint of scan 17DRP5sb8fy"),
    ],
)
def test_unknown_scan_or_viewpoint_is_a_one_line_error(data_dir: Path, args: list[str], message: str) -> None:
    done = run_mapgpt("graph", "candidates", *args, "--data-dir", str(data_dir))
    assert_one_line_error(done, message, code=1)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--format", "csv"], "unknown --format 'csv'; choose one of table, json"),
        (["--heading", "nan"], "--heading must be a finite number"),
    ],
)
def test_bad_flags_raise_config_errors(data_dir: Path, flags: list[str], message: str) -> None:
    result = runner.invoke(app, ["graph", "candidates", SCAN, VIEWPOINT, "--data-dir", str(data_dir), *flags])
    assert isinstance(result.exception, ConfigError) and message in str(result.exception)


def test_demo_house_needs_no_data_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # Like --split demo: naming the demo scan finds the bundled data, whatever $MAPGPT_DATA says.
    from mapgpt_cli.data.paths import DEMO_DATA_DIR, DEMO_SCAN

    monkeypatch.setenv("MAPGPT_DATA", str(tmp_path / "absent"))
    viewpoint = load_scan(DEMO_DATA_DIR, DEMO_SCAN).viewpoints[0]
    result = runner.invoke(app, ["graph", "candidates", DEMO_SCAN, viewpoint, "--format", "json"])
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert [c["viewpoint"] for c in shown] == [
        c.viewpoint for c in panorama_candidates(load_scan(DEMO_DATA_DIR, DEMO_SCAN), viewpoint)
    ]
    assert shown  # the demo house's first viewpoint has neighbours
