"""A whole `mapgpt run --image-overflow stop`: episodes end at the limit, lines say so, the summary counts them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mapgpt_cli.config import AgentConfig, ClientConfig, ImageOverflow, Observations, RunConfig
from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.runs.execute import execute_run
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator
from mapgpt_cli.testing import ScriptedChatServer, first_move_responder


def _demo_images(folder: Path) -> Path:
    scan = load_scan(DEMO_DATA_DIR, "demo_house")
    pixels = np.zeros((4, 4, 3), dtype=np.uint8)
    for vp in scan.viewpoints:
        for cand in Simulator(scan, vp, 0.0).candidates():
            path = folder / scan.scan_id / vp / f"{cand.view_index}.jpg"
            path.parent.mkdir(parents=True, exist_ok=True)
            assert cv2.imwrite(str(path), pixels)
    return folder


def _run(tmp_path: Path, base_url: str, overflow: ImageOverflow) -> dict:
    agent = AgentConfig(
        llm="openai:scripted",
        observations=Observations.IMAGES,
        images_dir=_demo_images(tmp_path / "images"),
        image_limit=2,
        image_overflow=overflow,
    )
    client = ClientConfig(base_url=base_url, cache_mode="off")
    out = tmp_path / f"run-{overflow}"
    result = execute_run(RunConfig(agent=agent, client=client, split="demo", limit=3, out=out, max_concurrency=1))
    return {"result": result, "manifest": result.run.manifest}


def test_stop_ends_episodes_at_the_limit_and_describe_does_not(tmp_path: Path) -> None:
    with ScriptedChatServer(first_move_responder) as server:
        stop = _run(tmp_path, server.base_url, ImageOverflow.STOP)
        described = _run(tmp_path, server.base_url, ImageOverflow.DESCRIBE)
    lines = stop["result"].run.episodes
    ended = [line for line in lines if line.get("ended_by") == "image_limit"]
    assert ended and stop["result"].summary["run"]["image_limit_episodes"] == len(ended)
    for line in ended:
        assert line["steps"][-1]["parse_status"] == "image_limit" and line["steps"][-1]["raw_reply"] is None
    assert stop["manifest"]["config"]["image_overflow"] == "stop"
    assert described["result"].summary["run"]["image_limit_episodes"] == 0
    assert "image_overflow" not in described["manifest"]["config"]  # the default keeps older runs' identity
    assert all("ended_by" not in line for line in described["result"].run.episodes)
