"""--image-overflow: describe the places past the image limit, or end the episode as the official GPT-4o code does."""

from __future__ import annotations

import asyncio

import cv2
import numpy as np
import pytest

from mapgpt_cli.agent.base import PARSE_IMAGE_LIMIT
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.llm.models import resolve_model
from mapgpt_cli.records import ENDED_BY_IMAGE_LIMIT, EpisodeStatus
from mapgpt_cli.sim.simulator import Simulator, panorama_candidates
from mapgpt_cli.testing import ScriptedChatServer
from tests.agent.test_mapgpt_loop import OracleResponder, Setup, _run


@pytest.fixture()
def images_dir(scan, tmp_path):
    """A tiny JPEG for every view a candidate is seen through, written with OpenCV."""
    pixels = np.full((4, 4, 3), (30, 20, 10), dtype=np.uint8)
    for vp in scan.viewpoints:
        for cand in Simulator(scan, vp, 0.0).candidates():
            path = tmp_path / scan.scan_id / vp / f"{cand.view_index}.jpg"
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                assert cv2.imwrite(str(path), pixels)
    return tmp_path


def _places_on_map(scan, episode) -> list[int]:
    """Places on the map at each step of the annotated walk: the start, then everything seen so far."""
    places = {episode.start_viewpoint}
    counts = []
    for vp in episode.gt_path:
        places |= {c.viewpoint for c in panorama_candidates(scan, vp)}
        counts.append(len(places))
    return counts


def _image_counts(requests) -> list[int]:
    return [sum(1 for p in r["messages"][1]["content"] if p["type"] == "image_url") for r in requests]


def _episode(data_dir, episode, scan, images_dir, *, overflow: str, limit: int):
    spec = resolve_model("gpt-4o")
    config = Setup.for_model(spec, data_dir, images_dir=images_dir, image_limit=limit, image_overflow=overflow)
    responder = OracleResponder(episode, output="json")
    with ScriptedChatServer(responder) as server:
        run = asyncio.run(_run(server.base_url, config, episode, scan, responder, spec=spec))
    return run, responder.seen


def test_describe_keeps_going_past_the_limit(data_dir, episode, scan, images_dir):
    counts = _places_on_map(scan, episode)
    assert counts == [4, 5, 8, 10]  # 4332_0: the map outgrows a limit of 5 at step 2
    run, requests = _episode(data_dir, episode, scan, images_dir, overflow="describe", limit=5)
    assert run.viewpoints == list(episode.gt_path) and run.ended_by is None and run.status == EpisodeStatus.OK
    assert len(requests) == len(episode.gt_path) and max(_image_counts(requests)) == 5


def test_stop_ends_the_episode_where_the_map_passes_the_limit(data_dir, episode, scan, images_dir):
    run, requests = _episode(data_dir, episode, scan, images_dir, overflow="stop", limit=5)
    # Steps 0 and 1 ask the model (4 and 5 places); step 2 would hold 8 places and stops unasked.
    assert len(requests) == 2
    assert run.viewpoints == list(episode.gt_path[:3])
    assert run.ended_by == ENDED_BY_IMAGE_LIMIT and run.status == EpisodeStatus.OK
    last = run.steps[-1]
    assert (last.step, last.action, last.parse_status, last.raw_reply) == (2, "stop", PARSE_IMAGE_LIMIT, None)
    # Under `stop` nothing is held back: every place with an image has it in the request. Place 0 has
    # none at step 0 and one from step 1 on, once it is seen from its neighbour (as in the official code).
    assert _image_counts(requests) == [3, 5]


def test_stop_counts_the_empty_slot_of_place_0(data_dir, episode, scan, images_dir):
    # Three images at step 0 fit a limit of 3, but the official count adds place 0's empty slot: 4 > 3.
    run, requests = _episode(data_dir, episode, scan, images_dir, overflow="stop", limit=3)
    assert requests == [] and run.viewpoints == [episode.start_viewpoint]
    assert [s.parse_status for s in run.steps] == [PARSE_IMAGE_LIMIT] and run.ended_by == ENDED_BY_IMAGE_LIMIT


def test_stop_without_images_or_limit_never_ends_an_episode(data_dir):
    text = MapGPTOptions(observations="text", image_limit=1, image_overflow="stop")
    assert not text.images_overflow(100)
    with pytest.raises(ConfigError, match="--image-overflow must be describe or stop"):
        MapGPTOptions(observations="text", image_overflow="halt")
