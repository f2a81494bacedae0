"""Bad input to `mapgpt views caption` (and captions files given to `mapgpt run`): one error line, no request.

Each case runs `mapgpt ...` in-process through the console entry point, all in one module fixture.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.llm.cache import ResponseCache
from mapgpt_cli.testing import ScriptedChatServer, ScriptedHTTPError
from mapgpt_cli.testing.scripted_captions import caption_responder
from mapgpt_cli.views.select import needed_views
from tests.support.cli import assert_one_line_error, clean_env, run_mapgpt

SCAN = "demo_house"
VP = "bb2d420f0f88080b10a3d6b2aa05e11a"  # the first viewpoint of the demo house


@dataclass(frozen=True)
class Case:
    name: str
    args: tuple[str, ...]  # "{name}" fields are filled from the fixture's paths and servers
    fragments: tuple[str, ...]
    unchanged: str | None = None  # "{name}" of a file that must be left as it was
    absent: str | None = None  # a file that must not be created


def _caption(*args: str, llm: str = "openai:scripted-vision", images: str = "{images}") -> tuple[str, ...]:
    return ("views", "caption", "--quiet", "--images", images, "--llm", llm, "--base-url", "{healthy}", *args)


def _run(*args: str) -> tuple[str, ...]:
    return ("run", "--quiet", "--llm", "openai:any", "--base-url", "{healthy}", "--cache", "off", "--limit", "2", *args)


CASES = [
    Case(
        "an image missing",
        _caption("--split", "demo", "--views", "all", "--out", "{work}/all.json"),
        ("image {images}/demo_house/" + VP + "/0.jpg is missing", "and 1505 more of the 1620 views", "--images"),
    ),
    Case(
        "a text-only model",
        _caption("--split", "demo", "--out", "{work}/o.json", llm="gpt-4"),
        ("gpt-4", "cannot read images"),
    ),
    Case(
        "split and scans", _caption("--split", "demo", "--scans", SCAN, "--out", "{work}/o.json"), ("either --split",)
    ),
    Case("neither split nor scans", _caption("--out", "{work}/o.json"), ("either --split", "--scans")),
    Case(
        "unknown views mode",
        _caption("--split", "demo", "--views", "some", "--out", "{work}/o.json"),
        ("--views", "needed, all"),
    ),
    Case(
        "unknown scan",
        _caption("--scans", "nosuch", "--data-dir", str(DEMO_DATA_DIR), "--out", "{work}/o.json"),
        ("scan nosuch is unknown", "nosuch_connectivity.json"),
    ),
    Case(
        "images not a folder",
        _caption("--split", "demo", "--out", "{work}/o.json", images="{work}/none"),
        ("--images",),
    ),
    Case(
        "output of another shape",
        _caption("--split", "demo", "--out", "{list_out}"),
        ("captions file {list_out} must be", "not a JSON list"),
        unchanged="{list_out}",
    ),
    Case(
        "output with a bad key",
        _caption("--split", "demo", "--out", "{badkey_out}"),
        ("captions file {badkey_out}", "key 'kitchen' is not of the form"),
        unchanged="{badkey_out}",
    ),
    Case(
        "a read-only cache miss",
        _caption("--split", "demo", "--out", "{work}/ro.json", "--cache", "read-only", "--cache-dir", "{empty_cache}"),
        ("cache miss in read-only mode", "captioning stopped; nothing was saved; the same command resumes"),
        absent="{work}/ro.json",
    ),
    Case(
        "a refused key",
        ("views", "caption", "--quiet", "--images", "{images}", "--llm", "openai:scripted-vision")
        + ("--base-url", "{refusing}", "--split", "demo", "--out", "{work}/refused.json", "--cache", "off"),
        ("HTTP 401", "captioning stopped", "the same command resumes"),
    ),
    Case(
        "run: captions of another shape",
        _run("--captions", "{list_out}"),
        ("captions file {list_out} must be", "not a JSON list"),
    ),
    Case(
        "run: a caption value of the wrong type",
        _run("--captions", "{badvalue}"),
        ("captions file {badvalue}", f"the value of '{SCAN}_{VP}_3' must be"),
    ),
    Case(
        "run: a bad captions key", _run("--captions", "{badkey_out}"), ("captions file {badkey_out}", "key 'kitchen'")
    ),
]


def _refuse(request: dict[str, Any]) -> str:
    raise ScriptedHTTPError(401, "Incorrect API key provided.")


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    work = tmp_path_factory.mktemp("caption_bad_input")
    images = work / "images"
    for vp, indices in needed_views(DEMO_DATA_DIR, SCAN).items():
        for ix in indices:
            (images / SCAN / vp).mkdir(parents=True, exist_ok=True)
            Image.new("RGB", (8, 8), (ix * 7, 0, 0)).save(images / SCAN / vp / f"{ix}.jpg", "JPEG")
    (work / "list.json").write_text(json.dumps(["a kitchen"]))
    (work / "badkey.json").write_text(json.dumps({f"{SCAN}_{VP}_3": "a hall", "kitchen": "a kitchen"}))
    (work / "badvalue.json").write_text(json.dumps({f"{SCAN}_{VP}_2": "a hall", f"{SCAN}_{VP}_3": ["a kitchen"]}))
    (work / "empty_cache").mkdir()
    ResponseCache(work / "empty_cache" / "responses.sqlite").close()
    paths = {
        "work": str(work),
        "images": str(images),
        "list_out": str(work / "list.json"),
        "badkey_out": str(work / "badkey.json"),
        "badvalue": str(work / "badvalue.json"),
        "empty_cache": str(work / "empty_cache"),
    }
    digests = {name: hashlib.sha256(Path(paths[name]).read_bytes()).hexdigest() for name in ("list_out", "badkey_out")}
    with ScriptedChatServer(caption_responder) as healthy, ScriptedChatServer(_refuse) as refusing:
        paths.update(healthy=healthy.base_url, refusing=refusing.base_url)

        results = {
            case.name: run_mapgpt(*(a.format(**paths) for a in case.args), env=clean_env(drop_data=True), cwd=work)
            for case in CASES
        }
        healthy_requests = len(healthy.requests)
    return {"results": results, "paths": paths, "digests": digests, "healthy_requests": healthy_requests}


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_fails_with_one_clear_line(case: Case, outcomes):
    result, paths = outcomes["results"][case.name], outcomes["paths"]
    assert_one_line_error(result, *(fragment.format(**paths) for fragment in case.fragments), code=1)
    if case.unchanged is not None:
        name = case.unchanged.strip("{}")
        assert hashlib.sha256(Path(paths[name]).read_bytes()).hexdigest() == outcomes["digests"][name]
    if case.absent is not None:
        assert not Path(case.absent.format(**paths)).exists()


def test_no_bad_input_reached_the_model(outcomes):
    assert outcomes["healthy_requests"] == 0
