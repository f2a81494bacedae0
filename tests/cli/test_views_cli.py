"""`mapgpt views render --split demo` with no data, then the one-stage agent on those images over real HTTP."""

from __future__ import annotations

import base64
import hashlib
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from mapgpt_cli.cli.app import app
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.runs.store import load_run
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import candidate_sets_for_scan
from mapgpt_cli.testing import ScriptedChatServer, first_move_responder

runner = CliRunner()
EPISODES = "9001_0,9003_1"


@pytest.fixture(scope="module")
def views_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo_views") / "views"
    result = runner.invoke(app, ["views", "render", "--split", "demo", "--out", str(out)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out


def test_demo_render_writes_exactly_the_candidate_views(views_dir: Path) -> None:
    candidates = candidate_sets_for_scan(load_scan(DEMO_DATA_DIR, "demo_house"))
    expected = {f"{vp}/{c.view_index}.jpg" for vp, cands in candidates.items() for c in cands}
    found = {str(p.relative_to(views_dir / "demo_house")) for p in (views_dir / "demo_house").rglob("*.jpg")}
    assert found == expected
    settings = json.loads((views_dir / "views.json").read_text())["settings"]
    assert (settings["width_px"], settings["height_px"], settings["vfov_deg"]) == (640, 480, 60.0)
    image = cv2.imread(str(views_dir / "demo_house" / sorted(found)[0]), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (480, 640, 3) and float(image.std()) > 5  # a picture, not a fill


def test_demo_objects_appear_inside_their_annotated_boxes(views_dir: Path) -> None:
    """The procedural skyboxes put each object where its REVERIE bbox is: its colour differs from the wall's."""
    bbox = json.loads((DEMO_DATA_DIR / "REVERIE" / "bbox" / "demo_house.json").read_text())
    checked = 0
    for image_path in sorted((views_dir / "demo_house").rglob("*.jpg"))[:60]:
        vp, ix = image_path.parent.name, int(image_path.stem)
        image = cv2.imread(str(image_path), cv2.IMREAD_COLOR).astype(np.int16)
        wall = np.median(image[5:40, 300:340].reshape(-1, 3), axis=0)  # above the horizon, usually bare wall
        for record in bbox.get(vp, {}).values():
            for view, (x, y, w, h) in zip(record["visible_pos"], record["bbox2d"], strict=True):
                if view == ix and w > 60 and h > 60 and x > 0 and y > 0 and x + w < 640 and y + h < 480:
                    centre = image[y + h // 2 - 5 : y + h // 2 + 5, x + w // 2 - 5 : x + w // 2 + 5].reshape(-1, 3)
                    assert np.abs(np.median(centre, axis=0) - wall).max() > 20, (vp, ix, record["name"])
                    checked += 1
    assert checked >= 5


def test_one_stage_run_sends_the_rendered_images(views_dir: Path, tmp_path: Path) -> None:
    with ScriptedChatServer(first_move_responder) as server:
        result = runner.invoke(
            app,
            [
                "run",
                "--split",
                "demo",
                "--llm",
                "openai:scripted-vision",
                "--base-url",
                server.base_url,
                "--observations",
                "images",
                "--images",
                str(views_dir),
                "--episodes",
                EPISODES,
                "--cache",
                "off",
                "--out",
                str(tmp_path / "run"),
                "--quiet",
            ],  # fmt: skip
            env={"OPENAI_BASE_URL": "", "OPENAI_API_KEY": ""},
            catch_exceptions=False,
        )
        requests = server.requests
    assert result.exit_code == 0, result.output
    assert requests, "no request reached the server"
    digests = {hashlib.sha256(p.read_bytes()).hexdigest() for p in views_dir.rglob("*.jpg")}
    sent = 0
    for request in requests:
        assert request.body is not None
        for message in request.body["messages"]:
            content: Any = message.get("content")
            for part in content if isinstance(content, list) else []:
                if part.get("type") == "image_url":
                    url = part["image_url"]["url"]
                    assert url.startswith("data:image/jpeg;base64,")
                    assert hashlib.sha256(base64.b64decode(url.split(",", 1)[1])).hexdigest() in digests
                    sent += 1
    assert sent >= len(requests)  # every step shows at least one candidate view
    lines = load_run(tmp_path / "run").episodes
    assert sorted(line["instr_id"] for line in lines) == sorted(EPISODES.split(","))
    assert all(line["status"] == "ok" for line in lines)
