"""`mapgpt data check` and `mapgpt data download`: output, exit codes, one-line errors.

Downloads go to a stdlib file server on 127.0.0.1 serving a one-scan mirror in the upstream
layout; every command gets an unreachable loopback $MAPGPT_DOWNLOAD_BASE, so nothing
can reach the internet even where a test forgets --mirror.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import socket
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.errors import ConfigError
from tests.support.cli import CliResult, assert_one_line_error, run_mapgpt

SCAN = "gZ6f7yhEvPG"
FILES = (
    "connectivity/README.md",
    f"connectivity/{SCAN}_connectivity.json",
    "connectivity/scans.txt",
    f"REVERIE/bbox/{SCAN}.json",
)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MAPGPT_DATA", "MAPGPT_DOWNLOAD_BASE")}
    env["MAPGPT_DOWNLOAD_BASE"] = f"http://127.0.0.1:{_free_port()}"
    env.update(extra)
    return env


def _mapgpt(*args: str, env: dict[str, str] | None = None) -> CliResult:
    return run_mapgpt(*args, env=env or _env())


def _assert_one_line_error(done: CliResult, *fragments: str) -> None:
    assert_one_line_error(done, *fragments, code=1)


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        return None


@pytest.fixture(scope="module")
def mirror(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    root = tmp_path_factory.mktemp("cli-mirror")
    for rel in ("connectivity/scans.txt", "connectivity/README.md", f"connectivity/{SCAN}_connectivity.json"):
        target = root / "Matterport3DSimulator" / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(data_dir / rel, target)
    bbox_dir = root / "REVERIE" / "tasks" / "REVERIE" / "data" / "BBox"
    bbox_dir.mkdir(parents=True)
    for viewpoint, objects in json.loads((data_dir / "REVERIE" / "bbox" / f"{SCAN}.json").read_text()).items():
        (bbox_dir / f"{SCAN}_{viewpoint}.json").write_text(json.dumps({viewpoint: objects}, indent=2))
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=str(root)))
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


# -- check ---------------------------------------------------------------------------


@pytest.mark.slow
def test_check_table_and_json_on_the_real_data(data_dir: Path) -> None:
    runner = CliRunner()
    table = runner.invoke(app, ["data", "check", "--data-dir", str(data_dir)], terminal_width=200)
    assert table.exit_code == 0, table.output
    row = next(line for line in table.output.splitlines() if "r2r" in line and "val_unseen" in line)
    assert [cell.strip() for cell in row.split("│")[1:-1]] == ["r2r", "val_unseen", "783", "2349", "11", "ok"]
    assert "connectivity graphs: 90 of 90 listed in scans.txt; REVERIE object files: 90" in table.output
    assert "data folder OK" in table.output

    as_json = runner.invoke(app, ["data", "check", "--data-dir", str(data_dir), "--format", "json"])
    assert as_json.exit_code == 0
    report = json.loads(as_json.output)
    assert report["ok"] is True and report["problems"] == []
    split = next(s for s in report["splits"] if (s["dataset"], s["split"]) == ("reverie", "val_unseen"))
    assert (split["paths"], split["instructions"], len(split["scans"])) == (1328, 3521, 10)


def test_check_exits_1_with_one_error_line_on_a_broken_folder(data_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "connectivity").mkdir()
    shutil.copyfile(
        data_dir / "connectivity" / f"{SCAN}_connectivity.json", tmp_path / "connectivity" / f"{SCAN}_connectivity.json"
    )
    (tmp_path / "R2R").mkdir()
    (tmp_path / "R2R" / "R2R_val_unseen.json").write_text('[{"scan": "8194nk5LbLH", "instructions": ["a"]')  # truncated
    done = _mapgpt("data", "check", "--data-dir", str(tmp_path))
    _assert_one_line_error(done, "R2R/R2R_val_unseen.json is not valid JSON")
    assert "problem: R2R/R2R_val_unseen.json" in done.stdout


def test_check_rejects_an_unknown_format_and_a_missing_folder(data_dir: Path, tmp_path: Path) -> None:
    bad_format = CliRunner().invoke(app, ["data", "check", "--data-dir", str(data_dir), "--format", "xml"])
    assert isinstance(bad_format.exception, ConfigError) and "--format must be table or json" in str(
        bad_format.exception
    )
    _assert_one_line_error(
        _mapgpt("data", "check", "--data-dir", str(tmp_path / "nowhere")), "does not exist", "mapgpt data download"
    )


# -- download ------------------------------------------------------------------------


def test_download_fills_the_folder_then_skips_verified_files(mirror: str, data_dir: Path, tmp_path: Path) -> None:
    dest = tmp_path / "data"
    first = _mapgpt(
        "data", "download", "--dest", str(dest), "--mirror", mirror, "--only", "bbox", "--scans", SCAN, "--quiet"
    )
    assert first.returncode == 0, first.stderr
    assert "4 downloaded" in first.stdout and f"mapgpt data check --data-dir {dest}" in first.stdout
    for rel in FILES:
        assert (dest / rel).read_bytes() == (data_dir / rel).read_bytes(), rel
    again = _mapgpt("data", "download", "--dest", str(dest), "--mirror", mirror, "--only", "bbox", "--scans", SCAN)
    assert again.returncode == 0 and "4 skipped" in again.stdout and "0.0 MB fetched" in again.stdout


def test_download_defaults_to_mapgpt_data_and_the_mirror_variable(mirror: str, tmp_path: Path) -> None:
    dest = tmp_path / "from-env"
    done = _mapgpt(
        "data",
        "download",
        "--only",
        "connectivity",
        "--scans",
        SCAN,
        env=_env(MAPGPT_DATA=str(dest), MAPGPT_DOWNLOAD_BASE=mirror),
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()) == sorted(FILES[:3])
    assert f"fetched from {mirror}" in done.stdout


def test_download_errors_are_one_line(mirror: str, tmp_path: Path) -> None:
    port = _free_port()
    unreachable = _mapgpt(
        "data", "download", "--dest", str(tmp_path), "--mirror", f"http://127.0.0.1:{port}", "--only", "connectivity"
    )
    _assert_one_line_error(
        unreachable, f"cannot connect for http://127.0.0.1:{port}/Matterport3DSimulator/connectivity/", "--mirror"
    )
    runner = CliRunner(env=_env())
    for args, message in (
        (["--only", "r2r,objects"], "unknown --only entry 'objects'"),
        (["--mirror", "ftp://x"], "--mirror must be an http"),
        (["--scans", "nope"], "unknown scan 'nope'"),
        (["--workers", "0"], "--workers must be at least 1"),
    ):
        result = runner.invoke(app, ["data", "download", "--dest", str(tmp_path / "rejected"), *args])
        assert isinstance(result.exception, ConfigError) and message in str(result.exception), args
    assert not (tmp_path / "rejected").exists()  # rejected before anything was written
    # The one-scan mirror has no R2R files: each 404 is reported, the run exits 1 naming the first.
    missing = _mapgpt("data", "download", "--dest", str(tmp_path), "--mirror", mirror, "--only", "r2r")
    _assert_one_line_error(missing, "R2R/R2R_test.json:", "answered HTTP 404", "(and 3 more file(s))")
    assert "failed: R2R/R2R_train.json" in missing.stdout
