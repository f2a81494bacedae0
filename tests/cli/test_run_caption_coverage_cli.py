"""`mapgpt run --observations text --captions FILE` counts the views the file leaves undescribed before any request."""

from __future__ import annotations

import json
from pathlib import Path

from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.runs.store import read_manifest
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import candidate_sets_for_scan
from mapgpt_cli.testing import ScriptedChatServer
from tests.support.cli import CliResult, run_mapgpt

COUNTED = (
    "the agent can be shown on the run's 1 scan (each viewpoint's candidate views, "
    "as `mapgpt views caption --views needed` picks them)"
)


def _views(data_dir: Path, scan: str) -> list[str]:
    """Every `<scan>_<viewpoint>_<view>` key through which a candidate is seen, viewpoint by viewpoint."""
    candidates = candidate_sets_for_scan(load_scan(data_dir, scan))
    return [f"{scan}_{vp}_{ix}" for vp in sorted(candidates) for ix in sorted({c.view_index for c in candidates[vp]})]


def _run(data_dir: Path, tmp_path: Path, captions: Path, server: ScriptedChatServer) -> CliResult:
    args = ["run", "--split", "val_unseen", "--limit", "2", "--llm", "openai:any", "--observations", "text"]
    args += ["--base-url", server.base_url, "--captions", str(captions), "--cache", "off", "--quiet"]
    args += ["--data-dir", str(data_dir), "--out", str(tmp_path / "run")]
    env = {"PATH": "/usr/bin:/bin", "OPENAI_API_KEY": "", "MAPGPT_BACKOFF_BASE_S": "0"}
    return run_mapgpt(*args, env=env, cwd=tmp_path)


def test_captions_of_other_scans_are_refused_before_the_first_request(data_dir: Path, tmp_path: Path) -> None:
    (scan,) = {ep.scan for ep in load_episodes(data_dir, "r2r", "val_unseen")[:2]}
    other = next(s for s in sorted({ep.scan for ep in load_episodes(data_dir, "r2r", "val_unseen")}) if s != scan)
    captions = tmp_path / "captions.json"
    captions.write_text(json.dumps({key: "a hallway" for key in _views(data_dir, other)}))
    with ScriptedChatServer() as server:
        result = _run(data_dir, tmp_path, captions, server)
        assert server.request_count == 0
    assert result.returncode == 1, result.stderr
    views = len(_views(data_dir, scan))
    assert result.stderr.strip().splitlines() == [
        f"error: captions file {captions} describes none of the {views:,} views {COUNTED}; "
        "give captions of this run's scans (make them with `mapgpt views caption`)"
    ]
    assert not (tmp_path / "run").exists()


def test_partial_captions_warn_once_with_the_count_and_the_manifest_records_it(data_dir: Path, tmp_path: Path) -> None:
    (scan,) = {ep.scan for ep in load_episodes(data_dir, "r2r", "val_unseen")[:2]}
    views = _views(data_dir, scan)
    described = views[: len(views) // 3]
    # A place caption describes every view through which that one place is seen.
    candidates = candidate_sets_for_scan(load_scan(data_dir, scan))
    place = sorted(candidates)[-1]
    through_place = {
        f"{scan}_{vp}_{c.view_index}"
        for vp, cands in candidates.items()
        for c in cands
        if c.viewpoint == place and all(o.viewpoint == place for o in cands if o.view_index == c.view_index)
    }
    captions = tmp_path / "captions.json"
    captions.write_text(json.dumps({**{key: "a hallway" for key in described}, f"{scan}_{place}": "a bedroom"}))
    covered = len(set(described) | through_place)
    assert len(described) < covered < len(views)
    with ScriptedChatServer() as server:
        result = _run(data_dir, tmp_path, captions, server)
        assert server.request_count > 0
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert warnings == [
        f"warning: captions file {captions} describes {covered} of the {len(views)} views "
        f"({100 * covered / len(views):.0f}%) {COUNTED}; the other {len(views) - covered} will read "
        "'no description available'"
    ]
    assert read_manifest(tmp_path / "run")["captions"] == {
        "file": str(captions),
        "scans": 1,
        "views": len(views),
        "covered": covered,
    }


def test_full_captions_run_without_a_warning(data_dir: Path, tmp_path: Path) -> None:
    (scan,) = {ep.scan for ep in load_episodes(data_dir, "r2r", "val_unseen")[:2]}
    captions = tmp_path / "captions.json"
    captions.write_text(json.dumps({key: "a hallway" for key in _views(data_dir, scan)}))
    with ScriptedChatServer() as server:
        result = _run(data_dir, tmp_path, captions, server)
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stderr
    recorded = read_manifest(tmp_path / "run")["captions"]
    assert recorded["covered"] == recorded["views"] == len(_views(data_dir, scan))
