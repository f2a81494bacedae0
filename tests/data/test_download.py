"""`download_data` against a loopback mirror built from the real data in the upstream layout.

The mirror serves per-viewpoint REVERIE BBox files (as the REVERIE repository publishes them)
generated from the merged reference files, and can drop connections mid-file, ignore Range
requests, corrupt files or answer 404, to exercise resume, restart and checksum handling.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from email.utils import formatdate
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote

import pytest

from mapgpt_cli.data.checksums import load_manifest
from mapgpt_cli.data.download import download_data, merge_bbox
from mapgpt_cli.data.sources import (
    MIRROR_ENV,
    bbox_viewpoint_location,
    classify,
    plan_download,
    resolve_mirror,
    source_url,
    upstream_location,
)
from mapgpt_cli.data.transfer import ProgressEvent
from mapgpt_cli.errors import ConfigError, DataError

REPO = Path(__file__).resolve().parents[2]
SCANS = ("gZ6f7yhEvPG", "YmJkqBEsHnH")  # 8 and 11 included viewpoints: small, fast
R2R_TRAIN = "/Matterport3DSimulator/tasks/R2R/data/R2R_train.json"
R2R_VAL_SEEN = "/Matterport3DSimulator/tasks/R2R/data/R2R_val_seen.json"


def _upstream_objects(objects: dict) -> dict:
    """Key order of the REVERIE per-viewpoint files (the merged reference files sort keys)."""
    return {
        obj_id: {"name": o["name"], "visible_pos": o["visible_pos"], "bbox2d": o["bbox2d"]}
        for obj_id, o in objects.items()
    }


def build_mirror(data_dir: Path, root: Path, scans: tuple[str, ...]) -> Path:
    """A mirror folder: BASE/Matterport3DSimulator/... and BASE/REVERIE/... as upstream lays them out."""
    sim, reverie = root / "Matterport3DSimulator", root / "REVERIE"
    for rel in (
        "connectivity/scans.txt",
        "connectivity/README.md",
        *(f"connectivity/{s}_connectivity.json" for s in scans),
    ):
        (sim / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(data_dir / rel, sim / rel)
    for folder, pattern, target in (
        ("R2R", "R2R_*.json", sim / "tasks/R2R/data"),
        ("REVERIE", "REVERIE_*.json", reverie / "tasks/REVERIE/data"),
        ("REVERIE/v2", "REVERIE_*.json", reverie / "tasks/REVERIE/data_v2"),
    ):
        target.mkdir(parents=True, exist_ok=True)
        for path in (data_dir / folder).glob(pattern):
            shutil.copyfile(path, target / path.name)
    bbox_dir = reverie / "tasks/REVERIE/data/BBox"
    bbox_dir.mkdir(parents=True, exist_ok=True)
    for scan in scans:
        merged = json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text())
        for viewpoint, objects in merged.items():
            text = json.dumps({viewpoint: _upstream_objects(objects)}, indent=2)
            (bbox_dir / f"{scan}_{viewpoint}.json").write_text(text)
    return root


class MirrorServer:
    """A threaded HTTP/1.1 file server on 127.0.0.1 with fault injection and a request log."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.requests: list[tuple[str, str | None]] = []  # (path, Range header)
        self.drop_once: dict[str, int] = {}  # path -> bytes sent before the connection is cut
        self.corrupt: set[str] = set()
        self.missing: set[str] = set()
        self.redirects: dict[str, str] = {}  # path -> path it answers 302 Found with
        self.busy_once: set[str] = set()  # paths answered 503 (with `busy_retry_after`) the first time
        self.busy_retry_after: Callable[[], str] = lambda: "0"
        self.ignore_range = False
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: object) -> None:
                return None

            def do_GET(self) -> None:
                path = unquote(self.path.split("?", 1)[0])
                range_header = self.headers.get("Range")
                with server.lock:
                    server.requests.append((path, range_header))
                    drop_at = server.drop_once.pop(path, None)
                with server.lock:
                    busy = path in server.busy_once
                    server.busy_once.discard(path)
                if busy:
                    self._send(503, b"busy", {"Retry-After": server.busy_retry_after()})
                    return
                if path in server.redirects:
                    self._send(302, b"", {"Location": server.redirects[path]})
                    return
                file = server.root / path.lstrip("/")
                if path in server.missing or not file.is_file():
                    self._send(404, b"not found")
                    return
                data = file.read_bytes()
                if path in server.corrupt:
                    data = data[: len(data) // 2] + b"X" + data[len(data) // 2 + 1 :]
                start = 0
                if range_header and not server.ignore_range:
                    start = int(range_header.split("=", 1)[1].split("-", 1)[0])
                    if start >= len(data):
                        self._send(416, b"", {"Content-Range": f"bytes */{len(data)}"})
                        return
                body = data[start:]
                headers = {"Content-Range": f"bytes {start}-{len(data) - 1}/{len(data)}"} if start else {}
                self._send(206 if start else 200, body, headers, drop_at)

            def _send(self, status: int, body: bytes, headers: dict | None = None, drop_at: int | None = None) -> None:
                self.send_response(status)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Accept-Ranges", "bytes")
                for key, value in (headers or {}).items():
                    self.send_header(key, value)
                self.end_headers()
                if drop_at is None:
                    self.wfile.write(body)
                else:
                    self.wfile.write(body[:drop_at])
                    self.wfile.flush()
                    self.close_connection = True

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def requests_for(self, path: str) -> list[str | None]:
        with self.lock:
            return [rng for p, rng in self.requests if p == path]

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture(scope="module")
def mirror_root(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_mirror(data_dir, tmp_path_factory.mktemp("mirror"), SCANS)


@pytest.fixture()
def server(mirror_root: Path) -> Iterator[MirrorServer]:
    srv = MirrorServer(mirror_root)
    yield srv
    srv.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _leftovers(dest: Path) -> list[str]:
    return sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.name.endswith((".part", ".tmp")))


# -- manifest and sources ------------------------------------------------------------


def test_shipped_manifest_matches_the_reference_data(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "checksums.json"
    done = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "make_checksums.py"), "--data-dir", str(data_dir), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    regenerated = json.loads(out.read_text())["files"]
    shipped = load_manifest()
    assert {rel: (e["sha256"], e["size"]) for rel, e in regenerated.items()} == {
        rel: (c.sha256, c.size_bytes) for rel, c in shipped.items()
    }
    groups = [classify(rel)[0] for rel in shipped]
    assert groups.count("connectivity") == 92  # 90 graphs, scans.txt, README.md
    assert groups.count("bbox") == 90
    assert (groups.count("r2r"), groups.count("reverie"), groups.count("reverie-v2")) == (4, 3, 4)


def test_merging_upstream_viewpoint_files_reproduces_every_reference_bbox_file(data_dir: Path) -> None:
    manifest = load_manifest()
    for path in sorted((data_dir / "REVERIE" / "bbox").glob("*.json")):
        reference = path.read_bytes()
        per_viewpoint = {vp: _upstream_objects(objs) for vp, objs in json.loads(reference).items()}
        merged = merge_bbox(per_viewpoint)
        assert merged == reference, path.name
        assert hashlib.sha256(merged).hexdigest() == manifest[f"REVERIE/bbox/{path.name}"].sha256


def test_plan_selects_groups_with_what_they_need_and_rejects_unknown_names() -> None:
    manifest = load_manifest()
    assert [f.rel_path for f in plan_download(manifest, only=["r2r"])] == [
        "R2R/R2R_test.json",
        "R2R/R2R_train.json",
        "R2R/R2R_val_seen.json",
        "R2R/R2R_val_unseen.json",
    ]
    plan = plan_download(manifest, only=["reverie"], scans=["gZ6f7yhEvPG"])
    assert [f.rel_path for f in plan] == [
        "connectivity/README.md",
        "connectivity/gZ6f7yhEvPG_connectivity.json",
        "connectivity/scans.txt",
        "REVERIE/REVERIE_test.json",
        "REVERIE/REVERIE_val_seen.json",
        "REVERIE/REVERIE_val_unseen.json",
        "REVERIE/bbox/gZ6f7yhEvPG.json",
    ]
    assert len(plan_download(manifest)) == len(manifest)
    with pytest.raises(ConfigError, match="unknown --only entry 'r2r_v2'"):
        plan_download(manifest, only=["r2r_v2"])
    with pytest.raises(ConfigError, match="unknown scan 'nope'"):
        plan_download(manifest, scans=["nope"])


def test_upstream_urls_and_mirror_layout(monkeypatch: pytest.MonkeyPatch) -> None:
    assert source_url(*upstream_location("connectivity/scans.txt")) == (
        "https://raw.githubusercontent.com/peteanderson80/Matterport3DSimulator/master/connectivity/scans.txt"
    )
    assert source_url(*upstream_location("R2R/R2R_val_unseen.json")) == (
        "https://www.dropbox.com/s/p6hlckr70a07wka/R2R_val_unseen.json?dl=1"
    )
    assert source_url(*upstream_location("REVERIE/v2/REVERIE_val_unseen.json")) == (
        "https://raw.githubusercontent.com/YuankaiQi/REVERIE/master/tasks/REVERIE/data_v2/REVERIE_val_unseen.json"
    )
    assert source_url(*bbox_viewpoint_location("S", "vp"), "http://m:1/base/") == (
        "http://m:1/base/REVERIE/tasks/REVERIE/data/BBox/S_vp.json"
    )
    assert source_url(*upstream_location("R2R/R2R_test.json"), "http://m:1") == (
        "http://m:1/Matterport3DSimulator/tasks/R2R/data/R2R_test.json"
    )
    monkeypatch.setenv(MIRROR_ENV, "http://127.0.0.1:9/x/")
    assert resolve_mirror(None) == "http://127.0.0.1:9/x"
    assert resolve_mirror("https://other") == "https://other"
    with pytest.raises(ConfigError, match="--mirror must be an http"):
        resolve_mirror("ftp://nope")
    with pytest.raises(DataError, match="no download source"):
        classify("R2R/notes.txt")


# -- downloads -----------------------------------------------------------------------


def test_download_of_a_subset_reproduces_the_reference_files(
    server: MirrorServer, data_dir: Path, tmp_path: Path
) -> None:
    events: list[ProgressEvent] = []
    report = download_data(
        tmp_path, only=["connectivity", "bbox", "r2r"], scans=SCANS, mirror=server.url, progress=events.append
    )
    assert report.ok, report.failure_message()
    assert {o.status for o in report.outcomes} == {"downloaded"}
    expected = [f.rel_path for f in plan_download(load_manifest(), only=["connectivity", "bbox", "r2r"], scans=SCANS)]
    assert [o.rel_path for o in report.outcomes] == expected and len(expected) == 10
    for rel in expected:
        assert (tmp_path / rel).read_bytes() == (data_dir / rel).read_bytes(), rel
    assert _leftovers(tmp_path) == []
    finished = [e.rel_path for e in events if e.kind == "finish"]
    assert finished == expected
    bbox_advances = [
        e.completed for e in events if e.rel_path == "REVERIE/bbox/gZ6f7yhEvPG.json" and e.kind == "advance"
    ]
    assert bbox_advances == list(range(1, 9))  # one per viewpoint of the 8-viewpoint scan
    assert report.bytes_fetched > sum((data_dir / rel).stat().st_size for rel in expected if rel.startswith("R2R/"))


def test_a_second_run_skips_verified_files_without_any_request(server: MirrorServer, tmp_path: Path) -> None:
    assert download_data(tmp_path, only=["bbox"], scans=SCANS, mirror=server.url).ok
    server.requests.clear()
    report = download_data(tmp_path, only=["bbox"], scans=SCANS, mirror=server.url)
    assert {o.status for o in report.outcomes} == {"skipped"}
    assert server.requests == []


def test_an_interrupted_transfer_resumes_with_range_on_the_next_run(
    server: MirrorServer, data_dir: Path, tmp_path: Path
) -> None:
    server.drop_once[R2R_TRAIN] = 1_000_000
    first = download_data(tmp_path, only=["r2r"], mirror=server.url, retries=0)
    failed = {o.rel_path: o for o in first.failed}
    assert list(failed) == ["R2R/R2R_train.json"]
    assert (
        "broke off" in failed["R2R/R2R_train.json"].message
        and "partial file is kept" in failed["R2R/R2R_train.json"].message
    )
    part = tmp_path / "R2R" / "R2R_train.json.part"
    kept = part.stat().st_size
    assert 0 < kept < (data_dir / "R2R" / "R2R_train.json").stat().st_size
    assert not (tmp_path / "R2R" / "R2R_train.json").exists()

    second = download_data(tmp_path, only=["r2r"], mirror=server.url, retries=0)
    assert second.ok
    assert [o.status for o in second.outcomes if o.rel_path == "R2R/R2R_train.json"] == ["resumed"]
    assert server.requests_for(R2R_TRAIN) == [None, f"bytes={kept}-"]
    assert _sha(tmp_path / "R2R" / "R2R_train.json") == load_manifest()["R2R/R2R_train.json"].sha256
    assert {o.status for o in second.outcomes if o.rel_path != "R2R/R2R_train.json"} == {"skipped"}
    assert _leftovers(tmp_path) == []


def test_a_dropped_connection_is_resumed_within_the_same_run(server: MirrorServer, tmp_path: Path) -> None:
    server.drop_once[R2R_TRAIN] = 123_457
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert report.ok
    assert server.requests_for(R2R_TRAIN) == [None, "bytes=123457-"]
    assert _sha(tmp_path / "R2R" / "R2R_train.json") == load_manifest()["R2R/R2R_train.json"].sha256


def test_redirects_are_followed_and_resumes_keep_their_range(
    server: MirrorServer, mirror_root: Path, tmp_path: Path
) -> None:
    # Dropbox share links (?dl=1) answer 302 with the address of the content.
    hidden = "/content/R2R_train.json"
    (mirror_root / "content").mkdir(exist_ok=True)
    shutil.copyfile(mirror_root / R2R_TRAIN.lstrip("/"), mirror_root / "content" / "R2R_train.json")
    server.redirects[R2R_TRAIN] = hidden
    server.drop_once[hidden] = 200_000
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert report.ok
    assert server.requests_for(R2R_TRAIN) == [None, "bytes=200000-"]
    assert server.requests_for(hidden) == [None, "bytes=200000-"]
    assert _sha(tmp_path / "R2R" / "R2R_train.json") == load_manifest()["R2R/R2R_train.json"].sha256


def test_a_server_that_ignores_range_makes_the_download_restart(server: MirrorServer, tmp_path: Path) -> None:
    server.ignore_range = True
    server.drop_once[R2R_TRAIN] = 500_000
    events: list[ProgressEvent] = []
    report = download_data(tmp_path, only=["r2r"], mirror=server.url, progress=events.append)
    assert report.ok
    assert server.requests_for(R2R_TRAIN) == [None, "bytes=500000-"]
    assert any(e.kind == "restart" and e.rel_path == "R2R/R2R_train.json" for e in events)
    assert _sha(tmp_path / "R2R" / "R2R_train.json") == load_manifest()["R2R/R2R_train.json"].sha256


def test_a_busy_server_is_asked_again(server: MirrorServer, data_dir: Path, tmp_path: Path) -> None:
    viewpoint = sorted(json.loads((data_dir / "REVERIE" / "bbox" / "gZ6f7yhEvPG.json").read_text()))[0]
    bbox_path = "/REVERIE/" + bbox_viewpoint_location("gZ6f7yhEvPG", viewpoint)[1]
    server.busy_once.update({R2R_VAL_SEEN, bbox_path})
    report = download_data(tmp_path, only=["r2r", "bbox"], scans=["gZ6f7yhEvPG"], mirror=server.url)
    assert report.ok
    assert len(server.requests_for(R2R_VAL_SEEN)) == len(server.requests_for(bbox_path)) == 2
    server.busy_once.add(R2R_VAL_SEEN)
    failed = download_data(tmp_path / "no-retries", only=["r2r"], mirror=server.url, retries=0).failed
    assert [o.rel_path for o in failed] == ["R2R/R2R_val_seen.json"] and "HTTP 503" in failed[0].message


@pytest.mark.slow  # waits out a real Retry-After date: 2-3 s of wall time
def test_retry_after_as_an_http_date_is_honoured(server: MirrorServer, tmp_path: Path) -> None:
    # Unread, the date would mean the fallback pause of 1 s; read, it means about 3 s.
    server.busy_retry_after = lambda: formatdate(math.ceil(time.time()) + 3, usegmt=True)
    server.busy_once.add(R2R_VAL_SEEN)
    started = time.monotonic()
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert report.ok and len(server.requests_for(R2R_VAL_SEEN)) == 2
    assert time.monotonic() - started >= 2.0


def test_a_corrupted_file_is_fetched_once_more_then_reported_and_not_kept(server: MirrorServer, tmp_path: Path) -> None:
    server.corrupt.add(R2R_VAL_SEEN)
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert [o.rel_path for o in report.failed] == ["R2R/R2R_val_seen.json"]
    assert "checksum mismatch" in report.failed[0].message
    assert report.failure_message().startswith("R2R/R2R_val_seen.json: http://127.0.0.1:")
    assert server.requests_for(R2R_VAL_SEEN) == [None, None]
    assert not (tmp_path / "R2R" / "R2R_val_seen.json").exists()
    assert _leftovers(tmp_path) == []
    assert {o.status for o in report.outcomes if o.rel_path != "R2R/R2R_val_seen.json"} == {"downloaded"}


def test_a_local_file_with_the_wrong_content_is_replaced(server: MirrorServer, data_dir: Path, tmp_path: Path) -> None:
    target = tmp_path / "R2R" / "R2R_val_seen.json"
    target.parent.mkdir(parents=True)
    target.write_text("[]")
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert report.ok
    assert target.read_bytes() == (data_dir / "R2R" / "R2R_val_seen.json").read_bytes()


def test_bbox_merging_resumes_from_the_viewpoints_already_fetched(
    server: MirrorServer, data_dir: Path, tmp_path: Path
) -> None:
    scan = "YmJkqBEsHnH"
    viewpoints = sorted(json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text()))
    cut = "/" + "REVERIE/" + bbox_viewpoint_location(scan, viewpoints[5])[1]
    server.drop_once[cut] = 10
    first = download_data(tmp_path, only=["bbox"], scans=[scan], mirror=server.url, retries=0, workers=1)
    assert [o.rel_path for o in first.failed] == [f"REVERIE/bbox/{scan}.json"]
    staging = tmp_path / "REVERIE" / "bbox" / f"{scan}.json.part"
    assert staging.is_dir() and viewpoints[5] not in {p.stem for p in staging.glob("*.json")}
    assert not (tmp_path / "REVERIE" / "bbox" / f"{scan}.json").exists()
    fetched_before = {p.stem for p in staging.glob("*.json")}

    server.requests.clear()
    second = download_data(tmp_path, only=["bbox"], scans=[scan], mirror=server.url)
    assert second.ok and [o.status for o in second.outcomes][-1] == "resumed"
    bbox_requests = {p for p, _ in server.requests if "/BBox/" in p}
    assert bbox_requests == {
        f"/REVERIE/tasks/REVERIE/data/BBox/{scan}_{vp}.json" for vp in viewpoints if vp not in fetched_before
    }
    rel = f"REVERIE/bbox/{scan}.json"
    assert (tmp_path / rel).read_bytes() == (data_dir / rel).read_bytes()
    assert not staging.exists()


def test_a_corrupted_viewpoint_file_fails_the_scan_after_one_refetch(
    server: MirrorServer, data_dir: Path, tmp_path: Path
) -> None:
    scan = "gZ6f7yhEvPG"
    viewpoint = sorted(json.loads((data_dir / "REVERIE" / "bbox" / f"{scan}.json").read_text()))[2]
    path = f"/REVERIE/tasks/REVERIE/data/BBox/{scan}_{viewpoint}.json"
    server.corrupt.add(path)
    report = download_data(tmp_path, only=["bbox"], scans=[scan], mirror=server.url)
    assert [o.rel_path for o in report.failed] == [f"REVERIE/bbox/{scan}.json"]
    assert "checksum mismatch" in report.failed[0].message
    assert len(server.requests_for(path)) == 2
    assert not (tmp_path / "REVERIE" / "bbox" / f"{scan}.json").exists()
    assert _leftovers(tmp_path) == []


def test_a_missing_file_names_the_url_and_the_other_files_still_download(server: MirrorServer, tmp_path: Path) -> None:
    server.missing.add(R2R_VAL_SEEN)
    report = download_data(tmp_path, only=["r2r"], mirror=server.url)
    assert [o.rel_path for o in report.failed] == ["R2R/R2R_val_seen.json"]
    message = report.failed[0].message
    assert f"{server.url}{R2R_VAL_SEEN} answered HTTP 404" in message and "--mirror" in message
    assert len(report.with_status("downloaded")) == 3


def test_an_unreachable_server_raises_a_data_error_naming_the_url(tmp_path: Path) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(
        DataError,
        match=rf"cannot connect for http://127.0.0.1:{port}/Matterport3DSimulator/connectivity/.*check the network",
    ):
        download_data(
            tmp_path, only=["connectivity"], scans=["gZ6f7yhEvPG"], mirror=f"http://127.0.0.1:{port}", timeout_s=5
        )
