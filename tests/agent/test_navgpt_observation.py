"""NavGPT's observation text on a real val_unseen viewpoint, against an independent computation."""

from __future__ import annotations

import json
import math
import re

import pytest

from mapgpt_cli.agent.navgpt.observation import (
    DIRECTIONS,
    NavCandidate,
    Percept,
    SeenObject,
    direction_text,
    heading_bin,
    left_right,
    navigable_text,
    normalize_angle,
)
from mapgpt_cli.agent.navgpt.perception import CaptionPerception, box_heading_deg, horizon_views
from mapgpt_cli.agent.navgpt.tools import navigable_from
from mapgpt_cli.data.captions import SceneCaption

_BLOCK = re.compile(
    r"(?P<name>[A-Za-z ]+), range \((?P<low>(?:left|right) [\d.]+) to (?P<high>(?:left|right) [\d.]+)\): \n"
    r"'(?P<scene>[^\n]*)'\n(?P=name) Objects in 3m: (?P<objects>[^\n]*)\n(?P=name) Navigable Viewpoints:(?P<nav>[^\n]*)"
)


def _positions(data_dir, scan_id):
    records = json.loads((data_dir / "connectivity" / f"{scan_id}_connectivity.json").read_text())
    return {r["image_id"]: (r["pose"][3], r["pose"][7], r["pose"][11]) for r in records if r["included"]}


def _empty_percept(texts=None):
    return Percept(tuple(texts or [f"scene {k}" for k in range(8)]), tuple({} for _ in range(8)), "a hall")


def test_the_eight_directions_match_an_independent_computation(data_dir, episode, scan) -> None:
    start, heading = episode.start_viewpoint, math.degrees(episode.start_heading_rad)
    candidates = navigable_from(scan, start)
    text = direction_text(heading, _empty_percept(), candidates)
    blocks = list(_BLOCK.finditer(text))
    assert [b["name"] for b in blocks] == list(DIRECTIONS)
    positions = _positions(data_dir, episode.scan)
    here = positions[start]
    listed: dict[str, tuple[str, int]] = {}
    for i, block in enumerate(blocks):
        # Direction i starts 45 degrees clockwise per step from the bin the agent faces.
        absolute = (int((heading - 22.5) // 45) + 1 + i) % 8
        assert block["scene"] == f"scene {absolute}"
        low = normalize_angle(absolute * 45 - 22.5 - heading)
        assert block["low"] == left_right(low)
        if block["nav"] != " None":
            for vp, where in eval(block["nav"]).items():  # the official text is a Python dict
                listed[vp] = (where, absolute)
    assert listed, "the start viewpoint lists some navigable viewpoints"
    for vp, (where, absolute) in listed.items():
        dx, dy, dz = (b - a for a, b in zip(here, positions[vp], strict=True))
        true_heading = math.degrees(math.atan2(dx, dy))  # clockwise from +y
        side, value, dist = re.fullmatch(r"(left|right) ([\d.]+), ([\d.]+)m", where).groups()
        relative = float(value) * (-1 if side == "left" else 1)
        assert abs(normalize_angle(relative - normalize_angle(true_heading - heading))) < 0.02
        assert abs(float(dist) - math.sqrt(dx * dx + dy * dy + dz * dz)) < 0.006
        assert heading_bin(true_heading % 360) % 8 == absolute or abs((true_heading % 45) - 22.5) < 1
    # Every neighbour whose heading lies inside 0..337.5 (not at a bin edge) is listed somewhere.
    for vp in scan.neighbours(start):
        dx, dy = positions[vp][0] - here[0], positions[vp][1] - here[1]
        h = math.degrees(math.atan2(dx, dy)) % 360
        if 1 < h < 336.5 and min(abs(h - (45 * k + 22.5)) for k in range(8)) > 1:
            assert vp in listed


def test_a_candidate_heading_past_337_5_is_in_no_direction_unless_wrapped() -> None:
    candidates = {"a" * 32: NavCandidate(350.0, 0.0, 2.0), "b" * 32: NavCandidate(-30.0, 0.0, 1.0)}
    plain = direction_text(0.0, _empty_percept(), candidates)
    assert "a" * 32 not in plain and "b" * 32 not in plain  # the official bins are 8 and -1
    wrapped = direction_text(0.0, _empty_percept(), candidates, wrap_headings=True)
    assert "Front Navigable Viewpoints:{'" + "a" * 32 + "': 'left 10.00, 2.00m'}" in wrapped
    assert "Front Left Navigable Viewpoints:{'" + "b" * 32 + "': 'left 30.00, 1.00m'}" in wrapped


def test_objects_carry_relative_heading_and_distance_when_known() -> None:
    objects = [{} for _ in range(8)]
    objects[2] = {"sofa": SeenObject(100.0, 1.234), "lamp": SeenObject(80.0)}
    percept = Percept(tuple("x" * 8), tuple(objects), "s")
    text = direction_text(90.0, percept, {})
    assert "Front Objects in 3m: {'sofa': 'right 10.00, 1.23m', 'lamp': 'left 10.00'}" in text
    assert "Rear Objects in 3m: None" in text


def test_the_navigable_block_is_relative_or_absolute() -> None:
    cands = {"c" * 32: NavCandidate(200.0, 10.0, 3.0)}
    assert navigable_text(90.0, 5.0, cands) == f"'{'c' * 32}':\nheading: 110.00, elevation: 5.00, distance: 3.00\n"
    assert "heading: 200.00, elevation: 10.00" in navigable_text(90.0, 5.0, cands, relative=False)


def test_perception_reads_horizon_captions_and_annotated_objects(data_dir, episode) -> None:
    start = episode.start_viewpoint
    assert horizon_views(0) == [12] and horizon_views(1) == [13, 14] and horizon_views(7) == [22, 23]
    captions = {
        f"{episode.scan}_{start}_13": SceneCaption("a desk"),
        f"{episode.scan}_{start}_14": SceneCaption("a door"),
    }
    percept = CaptionPerception(data_dir, episode.scan, captions, "annotations").percept(start)
    assert percept.directions[1] == "a desk a door"
    assert percept.directions[0] == "no description available"
    boxes = json.loads((data_dir / "REVERIE" / "bbox" / f"{episode.scan}.json").read_text())[start]
    names = {n for slot in percept.objects for n in slot}
    assert names == {r["name"].replace("#", " ") for r in boxes.values() if r["visible_pos"]}


@pytest.mark.parametrize(("view", "box", "expected"), [(12, [320, 0, 0, 10], 0.0), (15, [0, 0, 0, 5], 90.0 - 37.59)])
def test_a_box_centre_gives_its_heading(view: int, box: list[float], expected: float) -> None:
    assert box_heading_deg(view, box) == pytest.approx(expected, abs=0.01)
