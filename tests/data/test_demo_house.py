"""The embedded demo house: laid out and formatted like the real data, walkable, reproducible."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mapgpt_cli.data
from mapgpt_cli.data.episodes import available_splits, load_episodes
from mapgpt_cli.data.paths import bbox_file, connectivity_file
from mapgpt_cli.sim.scan import Scan, load_scan, parse_connectivity

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "make_demo_house.py"
DEMO = Path(mapgpt_cli.data.__file__).parent / "demo"
SCAN_ID = "demo_house"
DEMO_FILES = (
    "connectivity/demo_house_connectivity.json",
    "connectivity/scans.txt",
    "REVERIE/bbox/demo_house.json",
    "R2R/R2R_demo.json",
    "REVERIE/REVERIE_demo.json",
    "README.md",
)
# Key order of the original releases' records.
CONNECTIVITY_KEYS = ["image_id", "pose", "included", "visible", "unobstructed", "height"]
R2R_KEYS = ["distance", "scan", "path_id", "path", "heading", "instructions"]
REVERIE_KEYS = ["distance", "ix", "scan", "heading", "instructions_l", "path_id", "objId", "path", "id", "instructions"]


def _read(rel: str):
    return json.loads((DEMO / rel).read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def generator():
    """The generator script as a module, for its floor plan and projection."""
    spec = importlib.util.spec_from_file_location("make_demo_house", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the script loads
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def house(generator):
    built, _ = generator.build_house(generator.DEFAULT_SEED)
    return built


@pytest.fixture(scope="module")
def connectivity() -> list[dict]:
    return _read("connectivity/demo_house_connectivity.json")


@pytest.fixture(scope="module")
def scan(connectivity) -> Scan:
    return parse_connectivity(SCAN_ID, connectivity)


@pytest.fixture(scope="module")
def bbox() -> dict:
    return _read("REVERIE/bbox/demo_house.json")


@pytest.fixture(scope="module")
def r2r() -> list[dict]:
    return _read("R2R/R2R_demo.json")


@pytest.fixture(scope="module")
def reverie() -> list[dict]:
    return _read("REVERIE/REVERIE_demo.json")


def _z(scan: Scan, viewpoint: str) -> float:
    return float(scan.position(viewpoint)[2])


# -- layout ------------------------------------------------------------------------------


def test_folder_is_laid_out_like_the_real_data_and_small():
    sizes = {rel: (DEMO / rel).stat().st_size for rel in DEMO_FILES}
    assert sum(sizes.values()) < 300_000
    assert connectivity_file(DEMO, SCAN_ID).is_file() and bbox_file(DEMO, SCAN_ID).is_file()
    assert (DEMO / "connectivity" / "scans.txt").read_text() == "demo_house\n"
    assert "synthetic" in (DEMO / "README.md").read_text()


def test_load_scan_reads_the_demo_folder():
    loaded = load_scan(DEMO, SCAN_ID)
    assert loaded.scan_id == SCAN_ID and 30 <= len(loaded.viewpoints) <= 60


# -- connectivity ------------------------------------------------------------------------


def test_connectivity_records_have_the_matterport_format(connectivity):
    n = len(connectivity)
    ids = [rec["image_id"] for rec in connectivity]
    assert len(set(ids)) == n
    for rec in connectivity:
        assert list(rec) == CONNECTIVITY_KEYS
        assert len(rec["image_id"]) == 32 and int(rec["image_id"], 16) >= 0
        assert len(rec["visible"]) == len(rec["unobstructed"]) == n
        assert all(isinstance(flag, bool) for flag in rec["visible"] + rec["unobstructed"])
        pose = np.array(rec["pose"], dtype=float).reshape(4, 4)
        assert pose[3].tolist() == [0.0, 0.0, 0.0, 1.0]
        rotation = pose[:3, :3]
        assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5)
        assert np.isclose(np.linalg.det(rotation), 1.0, atol=1e-5)
        # Matterport's camera frame: the camera's y axis points down, the world's z is up.
        assert np.allclose(rotation[:, 1], [0.0, 0.0, -1.0])
        assert 1.4 <= rec["height"] <= 1.65


def test_exactly_one_overlapping_viewpoint_is_excluded_by_the_loader(connectivity, scan):
    excluded = [i for i, rec in enumerate(connectivity) if not rec["included"]]
    assert len(excluded) == 1
    twin = connectivity[excluded[0]]
    # The file still links it, as real files do: the loader must drop it, not the file.
    assert any(twin["unobstructed"])
    assert twin["image_id"] not in scan
    assert all(twin["image_id"] not in scan.neighbours(vp) for vp in scan.viewpoints)
    nearest = min(np.linalg.norm(scan.positions - np.array(twin["pose"])[[3, 7, 11]], axis=1))
    assert nearest < 1.0


def test_flags_are_symmetric_and_visible_covers_unobstructed(connectivity):
    unobstructed = np.array([rec["unobstructed"] for rec in connectivity])
    visible = np.array([rec["visible"] for rec in connectivity])
    assert (unobstructed == unobstructed.T).all()
    assert (visible == visible.T).all()
    assert not unobstructed.diagonal().any() and not visible.diagonal().any()
    assert (visible | ~unobstructed).all()
    assert visible.sum() > unobstructed.sum()


def test_graph_is_connected(scan):
    assert np.isfinite(scan.distances_from(scan.viewpoints[0])).all()


def test_edges_are_realistic_steps(scan):
    lengths_flat, lengths_stairs = [], []
    for i, nbrs in enumerate(scan.neighbour_ids):
        for j in nbrs:
            length = float(np.linalg.norm(scan.positions[i] - scan.positions[j]))
            rise = abs(float(scan.positions[i][2] - scan.positions[j][2]))
            (lengths_stairs if rise > 0.3 else lengths_flat).append(length)
            assert rise < 1.0  # floors are joined only through the stair viewpoints
    assert lengths_flat and lengths_stairs
    assert 1.5 <= min(lengths_flat) and max(lengths_flat) <= 3.0
    assert 1.5 <= min(lengths_stairs) and max(lengths_stairs) <= 3.5


def test_two_floors_three_metres_apart_joined_by_rising_stairs(scan):
    z = scan.positions[:, 2]
    ground, upper = z[(z > 1.4) & (z < 1.7)], z[(z > 4.4) & (z < 4.7)]
    stairs = np.sort(z[(z >= 1.7) & (z <= 4.4)])
    assert len(ground) >= 10 and len(upper) >= 10
    assert len(ground) + len(upper) + len(stairs) == len(z)
    assert abs(upper.mean() - ground.mean() - 3.0) < 0.2
    assert len(stairs) >= 2 and (np.diff(stairs) > 0.3).all()


# -- object annotations ----------------------------------------------------------------------


def test_bbox_has_an_entry_for_exactly_the_included_viewpoints(bbox, scan):
    assert set(bbox) == set(scan.viewpoints)


def test_bbox_records_have_the_reverie_format(bbox):
    raw = (DEMO / "REVERIE" / "bbox" / "demo_house.json").read_text()
    assert raw == json.dumps(bbox, sort_keys=True, separators=(",", ":"))
    names: dict[str, set[str]] = {}
    for objects in bbox.values():
        for obj_id, rec in objects.items():
            assert obj_id.isdigit()
            assert sorted(rec) == ["bbox2d", "name", "visible_pos"]
            names.setdefault(obj_id, set()).add(rec["name"])
            views = rec["visible_pos"]
            assert views == sorted(set(views)) and all(0 <= v < 36 for v in views)
            assert len(rec["bbox2d"]) == len(views) > 0
            for x, y, w, h in rec["bbox2d"]:
                assert x >= 0 and y >= 0 and w > 0 and h > 0 and x + w <= 640 and y + h <= 480
    assert all(len(n) == 1 for n in names.values())  # an id names one object throughout the scan
    all_names = {n for ns in names.values() for n in ns}
    assert {
        "fridge",
        "stove",
        "kitchen#cabinet",
        "sink",
        "sofa",
        "tv",
        "coffee#table",
        "fireplace",
        "bed",
        "toilet",
        "desk",
    } <= all_names


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def test_annotations_agree_with_the_house_geometry(generator, house, bbox):
    """Each annotated view's frustum can hold the object, seen from its room or through a doorway, within 6 m."""
    vps = {vp.image_id: vp for vp in house.viewpoints}
    objects = {str(o.obj_id): o for o in house.objects}
    doors = {frozenset((d.room_a, d.room_b)) for d in generator.DOORS}
    tan_half_h, tan_half_v = 320 / 240 * math.tan(math.radians(30)), math.tan(math.radians(30))
    for image_id, entry in bbox.items():
        vp = vps[image_id]
        cx, cy, cz = vp.position
        for obj_id, rec in entry.items():
            obj = objects[obj_id]
            assert rec["name"] == obj.name
            assert obj.room == vp.room or frozenset((obj.room, vp.room)) in doors
            assert generator._dist(vp.position, obj.centre) <= 6.0
            # Exact azimuth and elevation ranges of the object's box as seen from the camera.
            corners_xy = [(x, y) for x in (obj.lo[0], obj.hi[0]) for y in (obj.lo[1], obj.hi[1])]
            centre_az = generator._heading_to(vp.position, obj.centre)
            offsets = [_wrap(generator._heading_to(vp.position, c) - centre_az) for c in corners_xy]
            near_xy = math.hypot(cx - min(max(cx, obj.lo[0]), obj.hi[0]), cy - min(max(cy, obj.lo[1]), obj.hi[1]))
            far_xy = max(math.dist((cx, cy), c) for c in corners_xy)
            top, bottom = obj.hi[2] - cz, obj.lo[2] - cz
            elev_max = math.atan2(top, near_xy if top > 0 else far_xy)
            elev_min = math.atan2(bottom, near_xy if bottom < 0 else far_xy)
            for view in rec["visible_pos"]:
                level, step = divmod(view, 12)
                tilt = (level - 1) * math.pi / 6
                # Widest azimuth a ray of the view reaches: a corner of the image.
                reach = math.atan2(tan_half_h, math.cos(tilt) - tan_half_v * abs(math.sin(tilt))) + 1e-6
                gap = _wrap(step * math.pi / 6 - centre_az)
                assert min(offsets) - reach <= gap <= max(offsets) + reach, (obj.name, view)
                assert elev_min <= tilt + math.pi / 6 + 1e-6 and elev_max >= tilt - math.pi / 6 - 1e-6, (obj.name, view)


def test_boxes_shrink_with_distance(generator, house, bbox):
    """An object seen head-on at the horizon is drawn smaller from a farther viewpoint."""
    vps = {vp.image_id: vp for vp in house.viewpoints}
    compared = 0
    for obj in house.objects:
        sightings = []
        for image_id, entry in bbox.items():
            rec = entry.get(str(obj.obj_id))
            if rec is None:
                continue
            vp = vps[image_id]
            view = 12 + round(generator._heading_to(vp.position, obj.centre) / (math.pi / 6)) % 12
            if view in rec["visible_pos"]:
                x, y, w, h = rec["bbox2d"][rec["visible_pos"].index(view)]
                if x > 0 and y > 0 and x + w < 640 and y + h < 480:  # not cut by the frame
                    sightings.append((generator._dist(vp.position, obj.centre), w * h))
        for near_m, near_px in sightings:
            for far_m, far_px in sightings:
                if far_m > 1.5 * near_m:
                    assert far_px < near_px, (obj.name, near_m, far_m)
                    compared += 1
    assert compared >= 50


# -- the projection itself, on hand-made boxes --------------------------------------------------


def test_box_straight_ahead_is_centred_and_shrinks_with_distance(generator):
    camera = (0.0, 0.0, 1.5)
    near = generator.project_box(camera, (-0.25, 2.9, 1.25), (0.25, 3.1, 1.75), 0.0, 0.0)
    far = generator.project_box(camera, (-0.25, 5.9, 1.25), (0.25, 6.1, 1.75), 0.0, 0.0)
    for x, y, w, h in (near, far):
        assert abs(x + w / 2 - 320) <= 1 and abs(y + h / 2 - 240) <= 1
    assert far[2] < near[2] and far[3] < near[3]
    # Heading is clockwise from +y: the box due north is out of sight when facing east or south.
    assert generator.project_box(camera, (-0.25, 2.9, 1.25), (0.25, 3.1, 1.75), math.pi / 2, 0.0) is None
    assert generator.project_box(camera, (-0.25, 2.9, 1.25), (0.25, 3.1, 1.75), math.pi, 0.0) is None


def test_box_to_the_east_appears_right_of_centre_when_facing_north_east(generator):
    box = generator.project_box((0.0, 0.0, 1.5), (2.9, -0.25, 1.25), (3.1, 0.25, 1.75), math.radians(60), 0.0)
    assert box is not None and box[0] > 320


def test_box_on_the_floor_sits_low_in_the_horizon_view_and_central_looking_down(generator):
    lo, hi = (-0.3, 1.7, 0.0), (0.3, 2.3, 0.2)
    horizon = generator.project_box((0.0, 0.0, 1.5), lo, hi, 0.0, 0.0)
    down = generator.project_box((0.0, 0.0, 1.5), lo, hi, 0.0, -math.pi / 6)
    assert horizon is not None and horizon[1] > 240 + 100
    assert down is not None and abs(down[1] + down[3] / 2 - 240) < abs(horizon[1] + horizon[3] / 2 - 240)


def test_wall_passing_beside_the_camera_is_clipped_at_the_image_edge(generator):
    # A long wall from behind the camera to 4 m ahead, 1 m to the left: it reaches the left edge.
    box = generator.project_box((0.0, 0.0, 1.5), (-1.05, -2.0, 0.0), (-0.95, 4.0, 2.5), 0.0, 0.0)
    assert box is not None and box[0] == 0 and box[2] < 320


# -- episodes --------------------------------------------------------------------------------


def _assert_shortest_walk(scan: Scan, path: list[str]) -> None:
    assert all(scan.is_edge(a, b) for a, b in zip(path, path[1:], strict=False))
    assert scan.path_length(path) == pytest.approx(scan.distance(path[0], path[-1]), abs=1e-9)


def test_r2r_episodes_are_shortest_paths_in_the_original_format(scan, r2r):
    assert 15 <= len(r2r) <= 25
    assert len({rec["path_id"] for rec in r2r}) == len(r2r)
    raw = (DEMO / "R2R" / "R2R_demo.json").read_text()
    assert raw.startswith('[\n  {\n    "distance": ')  # the releases' indent-2 layout
    for rec in r2r:
        assert list(rec) == R2R_KEYS
        assert rec["scan"] == SCAN_ID and isinstance(rec["path_id"], int)
        assert 3 <= len(rec["path"]) <= 7
        _assert_shortest_walk(scan, rec["path"])
        assert rec["distance"] == round(scan.path_length(rec["path"]), 2)
        assert 0 <= rec["heading"] < 2 * math.pi
        assert len(rec["instructions"]) == 3 and len(set(rec["instructions"])) == 3


def test_r2r_instructions_name_the_goal_room(house, r2r):
    rooms = {vp.image_id: vp.room for vp in house.viewpoints}
    for rec in r2r:
        goal_room = rooms[rec["path"][-1]]
        assert rooms[rec["path"][0]] != goal_room
        for text in rec["instructions"]:
            assert f"the {goal_room}" in text, text


def test_reverie_episodes_end_where_the_target_is_visible(scan, bbox, reverie):
    assert 15 <= len(reverie) <= 25
    assert len({rec["id"] for rec in reverie}) == len(reverie)
    by_path: dict[int, set[tuple]] = {}
    for rec in reverie:
        assert list(rec) == REVERIE_KEYS
        assert isinstance(rec["objId"], int) and isinstance(rec["path_id"], int)
        assert rec["id"] == f"{rec['path_id']}_{rec['objId']}"
        assert rec["scan"] == SCAN_ID and 4 <= len(rec["path"]) <= 7
        _assert_shortest_walk(scan, rec["path"])
        assert rec["distance"] == round(scan.path_length(rec["path"]), 2)
        target = bbox[rec["path"][-1]].get(str(rec["objId"]))
        assert target is not None
        name = target["name"].replace("#", " ")
        assert len(rec["instructions"]) == 3 and len(rec["instructions_l"]) == 3
        assert all(name in text for text in rec["instructions"] + rec["instructions_l"])
        by_path.setdefault(rec["path_id"], set()).add((rec["ix"], tuple(rec["path"]), rec["heading"]))
    # Targets sharing a path share its ix, path and heading, as in the release.
    assert all(len(v) == 1 for v in by_path.values())
    assert len(by_path) < len(reverie)


def test_some_episodes_cross_floors_and_say_so(scan, r2r, reverie):
    for records in (r2r, reverie):
        crossing = [rec for rec in records if abs(_z(scan, rec["path"][-1]) - _z(scan, rec["path"][0])) > 2.0]
        assert len(crossing) >= 2
        assert {_z(scan, rec["path"][-1]) > _z(scan, rec["path"][0]) for rec in crossing} == {True, False}
        for rec in crossing:
            texts = rec["instructions"] + rec.get("instructions_l", [])
            assert any("stairs" in text for text in texts)


def test_load_episodes_reads_the_demo_split(r2r, reverie):
    assert "demo" in available_splits("r2r") and "demo" in available_splits("reverie")
    r2r_eps = load_episodes(DEMO, dataset="r2r", split="demo")
    assert len(r2r_eps) == 3 * len(r2r)
    reverie_eps = load_episodes(DEMO, dataset="reverie", split="demo")
    assert len(reverie_eps) == 3 * len(reverie)
    assert all(ep.goal_viewpoint in ep.goal_viewpoints for ep in reverie_eps)


# -- reproducibility -------------------------------------------------------------------------


def _generate(out: Path, *seed: str) -> dict[str, bytes]:
    subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), *seed], check=True, capture_output=True)
    return {rel: (out / rel).read_bytes() for rel in DEMO_FILES}


@pytest.mark.slow
def test_generator_is_deterministic_and_matches_the_package_data(tmp_path):
    first = _generate(tmp_path / "a")
    second = _generate(tmp_path / "b")
    assert first == second
    assert first == {rel: (DEMO / rel).read_bytes() for rel in DEMO_FILES}


def test_another_seed_gives_another_valid_house(tmp_path):
    files = _generate(tmp_path / "s", "--seed", "3")
    assert (
        files["connectivity/demo_house_connectivity.json"]
        != (DEMO / "connectivity" / "demo_house_connectivity.json").read_bytes()
    )
    other = parse_connectivity(SCAN_ID, json.loads(files["connectivity/demo_house_connectivity.json"]))
    for rec in json.loads(files["R2R/R2R_demo.json"]):
        _assert_shortest_walk(other, rec["path"])
