"""The object source of text observations (--objects): each mode's text on real R2R and REVERIE viewpoints."""

from __future__ import annotations

import pytest

from mapgpt_cli.agent.mapgpt import MapGPTAgent
from mapgpt_cli.agent.mapgpt_options import MapGPTOptions
from mapgpt_cli.agent.observations import (
    MAX_OBJECTS_PER_VIEW,
    NO_DESCRIPTION,
    NO_OBJECTS,
    ObservationSource,
    missing_captions_message,
)
from mapgpt_cli.data.captions import parse_captions
from mapgpt_cli.data.episodes import load_episodes
from mapgpt_cli.data.objects import objects_at, objects_in_view
from mapgpt_cli.errors import ConfigError
from mapgpt_cli.sim.scan import load_scan
from mapgpt_cli.sim.simulator import Simulator


def _annotated_view(data_dir, dataset: str, split: str):
    """The first episode's start viewpoint and a candidate view of it that REVERIE annotates."""
    episode = load_episodes(data_dir, dataset, split)[0]
    scan = load_scan(data_dir, episode.scan)
    start = episode.start_viewpoint
    cand = next(
        c
        for c in Simulator(scan, start, 0.0).candidates()
        if objects_in_view(data_dir, episode.scan, start, c.view_index)
    )
    return episode.scan, start, cand


@pytest.mark.parametrize(("dataset", "split"), [("r2r", "val_unseen"), ("reverie", "val_unseen")])
def test_each_object_source_on_a_real_viewpoint(data_dir, dataset, split):
    scan_id, start, cand = _annotated_view(data_dir, dataset, split)
    annotated = objects_in_view(data_dir, scan_id, start, cand.view_index)[:MAX_OBJECTS_PER_VIEW]
    key = f"{scan_id}_{start}_{cand.view_index}"
    captions = parse_captions({key: {"scene": "a hallway.", "objects": ["red rug", "brass lamp"]}}, "test")

    def text(objects: str, with_captions: bool) -> str:
        source = ObservationSource(data_dir, scan_id, captions=captions if with_captions else None, objects=objects)
        return source.observe(start, cand.view_index, cand.viewpoint).text

    # captions: only what the caption names; nothing of the ground truth leaks in.
    assert text("captions", True) == "a hallway, which also includes red rug, brass lamp"
    assert text("captions", False) == NO_DESCRIPTION
    # annotations: the ground-truth labels, the caption's scene in front when there is one.
    assert text("annotations", True) == f"a hallway, which also includes {', '.join(annotated)}"
    assert text("annotations", False) == f"a view which includes {', '.join(annotated)}"
    # none: the scene alone.
    assert text("none", True) == "a hallway"
    assert text("none", False) == NO_DESCRIPTION
    assert not any(name in text("captions", True) for name in annotated if name not in ("red rug", "brass lamp"))


def test_reverie_surroundings_follow_the_object_source(data_dir):
    scan_id, start, cand = _annotated_view(data_dir, "reverie", "val_unseen")
    captions = parse_captions(
        {
            f"{scan_id}_{start}_3": {"scene": "a bedroom", "objects": ["bed", "lamp"]},
            f"{scan_id}_{start}_20": {"scene": "a bedroom", "objects": ["lamp", "window"]},
            f"{scan_id}_{start}": "a bedroom",
        },
        "test",
    )
    around = ObservationSource(data_dir, scan_id, captions=captions, objects="annotations").surroundings(start)
    assert around == ", ".join(dict.fromkeys(objects_at(data_dir, scan_id, start)))
    assert ObservationSource(data_dir, scan_id, captions=captions, objects="captions").surroundings(start) == (
        "bed, lamp, window"
    )
    assert ObservationSource(data_dir, scan_id, captions=captions, objects="none").surroundings(start) == NO_OBJECTS


def test_text_observations_from_missing_captions_are_refused(data_dir):
    with pytest.raises(ConfigError) as refused:
        MapGPTAgent(MapGPTOptions(observations="text", objects="captions"), None, data_dir=data_dir, model="m")
    message = str(refused.value)
    assert "\n" not in message and "--captions" in message and "mapgpt views caption" in message
    assert message == missing_captions_message("r2r")
    assert "--objects annotations" in missing_captions_message("reverie")
    # Images carry their own content: only the overflow text lacks a description, which is allowed.
    MapGPTAgent(MapGPTOptions(observations="images", images_dir=data_dir), None, data_dir=data_dir, model="m")
    with pytest.raises(ConfigError, match="--objects must be one of captions, annotations, none"):
        MapGPTOptions(dataset="r2r", observations="text", objects="labels")
