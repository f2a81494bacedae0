#!/usr/bin/env python
"""Write the synthetic two-floor "demo_house" scan and its R2R/REVERIE-style episodes.

The output folder is laid out like the real data folder (connectivity/, REVERIE/bbox/,
R2R/, REVERIE/) so every command can run on it with `--split demo` and no download.
Everything is derived from the floor plan below and one seeded RNG, so two runs with the
same seed write identical bytes.

    python scripts/make_demo_house.py [--out mapgpt_cli/data/demo] [--seed 7]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import networkx as nx

SCAN_ID = "demo_house"
DEFAULT_SEED = 7
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "mapgpt_cli" / "data" / "demo"

# Camera of the Matterport3D Simulator: 640x480, vertical field of view 60 degrees.
IMAGE_W, IMAGE_H = 640, 480
FOCAL_PX = (IMAGE_H / 2) / math.tan(math.radians(30))
NEAR_M = 0.05
MIN_BOX_PX = 2  # a sliver narrower than this is not an annotation anyone would draw

FLOOR_Z_M = {1: 0.0, 2: 3.0}
CAMERA_HEIGHT_M = 1.5
JITTER_M = 0.15
MIN_EDGE_M, MAX_EDGE_M, MAX_STAIR_EDGE_M = 1.5, 3.0, 3.5
OBJECT_RANGE_M = 6.0
DOOR_REACH_M = 2.2  # viewpoints this close to a doorway can step through it
DOOR_VIEW_RANGE_M = 3.5  # viewpoints this close to a doorway see through it
DOOR_VIEW_CONE_RAD = math.radians(25)

R2R_PATH_ID_BASE, REVERIE_PATH_ID_BASE = 9001, 9101
N_R2R, N_R2R_CROSS_FLOOR = 20, 4
N_REVERIE_PATHS, N_REVERIE_CROSS_FLOOR, N_REVERIE_SECOND_TARGETS = 16, 4, 4


# -- floor plan ------------------------------------------------------------------------


@dataclass(frozen=True)
class Room:
    name: str
    floor: int
    points_xy: tuple[tuple[float, float], ...]  # viewpoint layout before jitter
    stair_z_m: tuple[float, ...] = ()  # camera heights of stair viewpoints (stairs only)


@dataclass(frozen=True)
class Door:
    room_a: str
    room_b: str
    point: tuple[float, float, float]  # centre of the opening at camera height


@dataclass(frozen=True)
class ObjectSpec:
    name: str  # '#' for spaces, as in the REVERIE annotations
    room: str
    centre_xy: tuple[float, float]
    bottom_m: float  # height of the object's underside above the room's floor
    size_m: tuple[float, float, float]  # extent along x, y, z


ROOMS: tuple[Room, ...] = (
    Room("entrance hall", 1, ((1.1, 1.3), (3.0, 1.3), (1.1, 3.7), (3.0, 3.7))),
    Room("hallway", 1, ((5.3, 2.5), (7.3, 1.5), (7.6, 3.8))),
    Room("living room", 1, ((1.2, 6.2), (3.2, 6.2), (5.0, 6.2), (1.2, 8.8), (3.2, 8.8), (5.0, 8.8))),
    Room("dining room", 1, ((7.0, 6.3), (9.0, 6.3), (7.0, 8.9), (9.0, 8.9))),
    Room("kitchen", 1, ((11.0, 6.3), (13.0, 6.3), (11.0, 8.9), (13.0, 8.9))),
    Room("laundry room", 1, ((10.3, 3.9),)),
    Room("stairs", 1, ((9.9, 1.3), (11.7, 1.3), (13.3, 1.9)), stair_z_m=(2.25, 3.0, 3.75)),
    Room("upstairs hallway", 2, ((13.2, 3.7), (11.2, 3.8), (9.2, 3.8), (7.2, 3.8), (5.2, 3.8))),
    Room("bedroom", 2, ((3.0, 1.5), (3.0, 3.7), (1.2, 3.7))),
    Room("master bedroom", 2, ((1.2, 6.3), (3.2, 6.3), (5.0, 6.3), (1.2, 8.6), (3.2, 8.6), (5.0, 8.6))),
    Room("bathroom", 2, ((7.4, 6.2), (8.6, 8.2))),
    Room("office", 2, ((11.2, 6.3), (13.0, 6.3), (11.2, 8.8), (13.0, 8.8))),
)

# One viewpoint recorded twice, as happens in Matterport scans; the simulator excludes it.
EXCLUDED_TWIN = ("living room", 1, (0.3, 0.3))  # room, index of the twin, offset

DOORS: tuple[Door, ...] = (
    Door("entrance hall", "hallway", (4.0, 2.5, 1.5)),
    Door("entrance hall", "living room", (2.0, 5.0, 1.5)),
    Door("hallway", "dining room", (7.5, 5.0, 1.5)),
    Door("hallway", "laundry room", (9.4, 3.9, 1.5)),
    Door("hallway", "stairs", (8.6, 1.4, 1.5)),
    Door("living room", "dining room", (6.0, 7.8, 1.5)),
    Door("dining room", "kitchen", (10.0, 8.2, 1.5)),
    Door("stairs", "upstairs hallway", (13.25, 2.8, 4.1)),
    Door("upstairs hallway", "bedroom", (4.0, 3.8, 4.5)),
    Door("upstairs hallway", "master bedroom", (5.3, 5.0, 4.5)),
    Door("upstairs hallway", "bathroom", (7.3, 5.0, 4.5)),
    Door("upstairs hallway", "office", (11.2, 5.0, 4.5)),
)

OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec("front#door", "entrance hall", (2.0, 0.05), 0.0, (1.0, 0.1, 2.1)),
    ObjectSpec("coat#rack", "entrance hall", (0.25, 2.5), 0.0, (0.4, 0.4, 1.8)),
    ObjectSpec("shoe#rack", "entrance hall", (3.75, 2.5), 0.0, (0.4, 0.9, 0.5)),
    ObjectSpec("mirror", "entrance hall", (0.03, 1.3), 1.0, (0.05, 0.8, 1.0)),
    ObjectSpec("plant", "entrance hall", (3.7, 4.6), 0.0, (0.5, 0.5, 1.1)),
    ObjectSpec("painting", "hallway", (6.0, 0.03), 1.2, (0.8, 0.05, 0.6)),
    ObjectSpec("radiator", "hallway", (5.5, 4.9), 0.1, (1.0, 0.12, 0.6)),
    ObjectSpec("umbrella#stand", "hallway", (4.3, 0.4), 0.0, (0.3, 0.3, 0.6)),
    ObjectSpec("side#table", "hallway", (8.9, 0.3), 0.0, (0.8, 0.4, 0.8)),
    ObjectSpec("washing#machine", "laundry room", (12.0, 4.65), 0.0, (0.6, 0.6, 0.85)),
    ObjectSpec("dryer", "laundry room", (12.7, 4.65), 0.0, (0.6, 0.6, 0.85)),
    ObjectSpec("laundry#basket", "laundry room", (11.3, 3.0), 0.0, (0.5, 0.4, 0.5)),
    ObjectSpec("shelf", "laundry room", (13.8, 3.8), 0.0, (0.3, 1.0, 1.8)),
    ObjectSpec("banister", "stairs", (11.5, 0.1), 1.0, (3.6, 0.08, 2.2)),
    ObjectSpec("window", "stairs", (13.97, 1.0), 3.2, (0.05, 1.0, 1.2)),
    ObjectSpec("light", "stairs", (12.0, 1.3), 5.6, (0.4, 0.4, 0.2)),
    ObjectSpec("sofa", "living room", (3.6, 10.3), 0.0, (2.2, 0.9, 0.85)),
    ObjectSpec("tv", "living room", (0.08, 7.5), 0.9, (0.08, 1.2, 0.7)),
    ObjectSpec("coffee#table", "living room", (3.0, 7.5), 0.0, (1.1, 0.6, 0.45)),
    ObjectSpec("fireplace", "living room", (1.2, 10.8), 0.0, (1.4, 0.4, 1.1)),
    ObjectSpec("armchair", "living room", (5.4, 10.3), 0.0, (0.9, 0.9, 0.9)),
    ObjectSpec("bookshelf", "living room", (0.2, 5.6), 0.0, (0.4, 1.0, 1.9)),
    ObjectSpec("lamp", "living room", (5.7, 5.4), 0.0, (0.4, 0.4, 1.6)),
    ObjectSpec("dining#table", "dining room", (8.0, 7.6), 0.0, (1.8, 1.0, 0.75)),
    ObjectSpec("chair", "dining room", (6.75, 7.6), 0.0, (0.45, 0.45, 0.9)),
    ObjectSpec("chair", "dining room", (9.25, 7.6), 0.0, (0.45, 0.45, 0.9)),
    ObjectSpec("sideboard", "dining room", (8.0, 10.75), 0.0, (1.6, 0.45, 0.9)),
    ObjectSpec("vase", "dining room", (8.0, 10.75), 0.9, (0.2, 0.2, 0.35)),
    ObjectSpec("picture", "dining room", (8.0, 10.97), 1.5, (0.9, 0.05, 0.6)),
    ObjectSpec("plant", "dining room", (6.4, 10.6), 0.0, (0.5, 0.5, 1.2)),
    ObjectSpec("clock", "dining room", (9.97, 7.0), 1.8, (0.05, 0.35, 0.35)),
    ObjectSpec("fridge", "kitchen", (13.6, 10.6), 0.0, (0.8, 0.7, 1.85)),
    ObjectSpec("stove", "kitchen", (12.2, 10.7), 0.0, (0.8, 0.6, 0.9)),
    ObjectSpec("sink", "kitchen", (10.9, 10.7), 0.0, (0.8, 0.6, 0.9)),
    ObjectSpec("kitchen#cabinet", "kitchen", (13.7, 7.6), 0.0, (0.6, 1.6, 0.9)),
    ObjectSpec("microwave", "kitchen", (13.7, 7.2), 0.9, (0.5, 0.4, 0.3)),
    ObjectSpec("kitchen#island", "kitchen", (12.0, 7.6), 0.0, (1.4, 0.8, 0.9)),
    ObjectSpec("picture", "upstairs hallway", (7.0, 2.63), 1.4, (0.7, 0.05, 0.5)),
    ObjectSpec("plant", "upstairs hallway", (4.3, 2.9), 0.0, (0.4, 0.4, 1.0)),
    ObjectSpec("closet", "upstairs hallway", (9.3, 4.8), 0.0, (1.0, 0.4, 2.0)),
    ObjectSpec("window", "upstairs hallway", (13.97, 4.2), 1.0, (0.05, 1.0, 1.2)),
    ObjectSpec("bed", "bedroom", (0.95, 1.1), 0.0, (1.9, 2.0, 0.6)),
    ObjectSpec("desk", "bedroom", (1.5, 4.7), 0.0, (1.2, 0.6, 0.75)),
    ObjectSpec("lamp", "bedroom", (1.0, 4.75), 0.75, (0.2, 0.2, 0.4)),
    ObjectSpec("wardrobe", "bedroom", (2.9, 0.3), 0.0, (1.2, 0.6, 2.0)),
    ObjectSpec("toy#box", "bedroom", (2.1, 2.6), 0.0, (0.6, 0.4, 0.4)),
    ObjectSpec("bed", "master bedroom", (3.0, 10.05), 0.0, (1.6, 1.9, 0.6)),
    ObjectSpec("pillow", "master bedroom", (2.6, 10.75), 0.6, (0.6, 0.35, 0.15)),
    ObjectSpec("pillow", "master bedroom", (3.4, 10.75), 0.6, (0.6, 0.35, 0.15)),
    ObjectSpec("bedside#table", "master bedroom", (1.8, 10.7), 0.0, (0.45, 0.45, 0.55)),
    ObjectSpec("bedside#table", "master bedroom", (4.2, 10.7), 0.0, (0.45, 0.45, 0.55)),
    ObjectSpec("wardrobe", "master bedroom", (0.3, 6.5), 0.0, (0.6, 1.6, 2.1)),
    ObjectSpec("mirror", "master bedroom", (5.97, 7.5), 1.0, (0.05, 0.6, 1.2)),
    ObjectSpec("armchair", "master bedroom", (5.4, 10.4), 0.0, (0.8, 0.8, 0.9)),
    ObjectSpec("curtain", "master bedroom", (0.03, 9.0), 0.2, (0.05, 1.6, 2.2)),
    ObjectSpec("toilet", "bathroom", (9.65, 6.2), 0.0, (0.7, 0.4, 0.8)),
    ObjectSpec("bathtub", "bathroom", (8.0, 10.6), 0.0, (1.7, 0.75, 0.6)),
    ObjectSpec("sink", "bathroom", (6.3, 8.0), 0.0, (0.5, 0.6, 0.85)),
    ObjectSpec("mirror", "bathroom", (6.03, 8.0), 1.2, (0.05, 0.7, 0.8)),
    ObjectSpec("towel", "bathroom", (9.95, 8.3), 1.0, (0.05, 0.6, 0.8)),
    ObjectSpec("shower", "bathroom", (6.5, 10.5), 0.0, (0.9, 0.9, 2.1)),
    ObjectSpec("desk", "office", (12.1, 10.6), 0.0, (1.6, 0.7, 0.75)),
    ObjectSpec("office#chair", "office", (12.1, 9.9), 0.0, (0.6, 0.6, 1.0)),
    ObjectSpec("computer", "office", (12.1, 10.7), 0.75, (0.5, 0.2, 0.4)),
    ObjectSpec("bookshelf", "office", (13.8, 7.5), 0.0, (0.4, 1.4, 2.0)),
    ObjectSpec("file#cabinet", "office", (10.3, 7.5), 0.0, (0.5, 0.6, 0.7)),
    ObjectSpec("printer", "office", (10.3, 7.5), 0.7, (0.45, 0.4, 0.3)),
    ObjectSpec("lamp", "office", (13.6, 10.6), 0.0, (0.4, 0.4, 1.6)),
)

# Household errands for the REVERIE-style instructions, per object name.
ERRANDS: dict[str, tuple[str, ...]] = {
    "front#door": ("lock {obj}", "open {obj}", "check that {obj} is shut"),
    "coat#rack": ("hang my jacket on {obj}", "bring me the scarf from {obj}"),
    "shoe#rack": ("tidy {obj}", "put the boots on {obj}"),
    "mirror": ("clean {obj}", "wipe {obj}", "polish {obj}"),
    "plant": ("water {obj}", "move {obj} closer to the light", "check the soil of {obj}"),
    "painting": ("straighten {obj}", "dust {obj}"),
    "radiator": ("turn down {obj}", "bleed {obj}"),
    "umbrella#stand": ("put the umbrella in {obj}", "empty {obj}"),
    "side#table": ("bring me the keys from {obj}", "dust {obj}"),
    "washing#machine": ("start {obj}", "empty {obj}"),
    "dryer": ("take the clothes out of {obj}", "clean the lint filter of {obj}"),
    "laundry#basket": ("empty {obj}", "bring me {obj}"),
    "shelf": ("put the detergent on {obj}", "tidy {obj}"),
    "sofa": ("fluff the cushions on {obj}", "vacuum {obj}", "fold the blanket on {obj}"),
    "tv": ("turn off {obj}", "dust {obj}", "switch on {obj}"),
    "coffee#table": ("clear {obj}", "wipe {obj}"),
    "fireplace": ("clean out {obj}", "light {obj}"),
    "armchair": ("bring me the book on {obj}", "straighten the cover of {obj}"),
    "bookshelf": ("dust {obj}", "put the books back on {obj}"),
    "lamp": ("turn on {obj}", "switch off {obj}", "replace the bulb of {obj}"),
    "dining#table": ("set {obj}", "clear {obj}", "wipe {obj}"),
    "chair": ("push in {obj}", "wipe {obj}"),
    "sideboard": ("bring me a plate from {obj}", "dust {obj}"),
    "vase": ("put fresh flowers in {obj}", "empty {obj}"),
    "picture": ("straighten {obj}", "dust the frame of {obj}"),
    "fridge": ("bring me a drink from {obj}", "clean {obj}", "close the door of {obj}"),
    "stove": ("clean {obj}", "turn off {obj}", "wipe down {obj}"),
    "sink": ("clean {obj}", "turn off the tap of {obj}", "wipe {obj}"),
    "kitchen#cabinet": ("put the cups in {obj}", "wipe {obj}"),
    "microwave": ("clean {obj}", "heat up the soup in {obj}"),
    "kitchen#island": ("clear {obj}", "wipe {obj}"),
    "closet": ("bring me a towel from {obj}", "close {obj}"),
    "window": ("open {obj}", "close {obj}", "clean {obj}"),
    "bed": ("make {obj}", "change the sheets on {obj}"),
    "desk": ("tidy {obj}", "bring me the notebook from {obj}"),
    "wardrobe": ("hang the shirt in {obj}", "close {obj}"),
    "toy#box": ("put the toys in {obj}", "close {obj}"),
    "pillow": ("fluff {obj}", "change the pillowcase on {obj}", "bring me {obj}"),
    "bedside#table": ("bring me the glasses from {obj}", "dust {obj}"),
    "curtain": ("open {obj}", "close {obj}"),
    "toilet": ("clean {obj}", "flush {obj}", "scrub {obj}"),
    "bathtub": ("run a bath in {obj}", "scrub {obj}"),
    "towel": ("replace {obj}", "bring me {obj}"),
    "shower": ("clean {obj}", "turn off {obj}"),
    "office#chair": ("push in {obj}", "raise {obj}"),
    "computer": ("turn off {obj}", "wipe the screen of {obj}"),
    "file#cabinet": ("lock {obj}", "bring me the folder from {obj}"),
    "printer": ("refill the paper in {obj}", "bring me the pages from {obj}"),
    "banister": ("dust {obj}", "polish {obj}"),
    "light": ("replace the bulb of {obj}", "switch off {obj}"),
    "clock": ("wind {obj}", "set the time on {obj}"),
}


# -- house records ----------------------------------------------------------------------


@dataclass(frozen=True)
class Viewpoint:
    image_id: str
    room: str
    floor: int
    position: tuple[float, float, float]  # camera, metres
    height_m: float  # camera height above the floor or stair tread beneath it
    yaw_rad: float  # where skybox image 3 faces; only feeds the pose rotation
    included: bool


@dataclass(frozen=True)
class HouseObject:
    obj_id: int
    name: str
    room: str
    lo: tuple[float, float, float]  # axis-aligned box corners, metres
    hi: tuple[float, float, float]

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple((a + b) / 2 for a, b in zip(self.lo, self.hi, strict=False))  # type: ignore[return-value]


@dataclass(frozen=True)
class House:
    viewpoints: tuple[Viewpoint, ...]  # connectivity-json order
    unobstructed: frozenset[tuple[int, int]]  # unordered index pairs, i < j
    visible: frozenset[tuple[int, int]]
    objects: tuple[HouseObject, ...]
    bbox: dict[str, dict[str, dict]]  # image_id -> objId -> {"name", "visible_pos", "bbox2d"}


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=False)))


def _heading_to(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Heading in [0, 2pi) from a towards b, clockwise from +y."""
    return math.atan2(b[0] - a[0], b[1] - a[1]) % (2 * math.pi)


def _place_viewpoints(rng: random.Random) -> list[Viewpoint]:
    placed: list[Viewpoint] = []
    for room in ROOMS:
        for k, (x, y) in enumerate(room.points_xy):
            height = round(CAMERA_HEIGHT_M + rng.uniform(-0.05, 0.08), 4)
            jx, jy = rng.uniform(-JITTER_M, JITTER_M), rng.uniform(-JITTER_M, JITTER_M)
            if room.stair_z_m:
                # Stair treads are fixed by the staircase, the camera sits on the tread.
                z = room.stair_z_m[k] + height - CAMERA_HEIGHT_M
            else:
                z = FLOOR_Z_M[room.floor] + height
            placed.append(
                Viewpoint(
                    image_id=f"{rng.getrandbits(128):032x}",
                    room=room.name,
                    floor=room.floor,
                    position=(round(x + jx, 4), round(y + jy, 4), round(z, 4)),
                    height_m=height,
                    yaw_rad=rng.uniform(0, 2 * math.pi),
                    included=True,
                )
            )
    room_name, twin_k, (dx, dy) = EXCLUDED_TWIN
    twin = [vp for vp in placed if vp.room == room_name][twin_k]
    placed.append(
        Viewpoint(
            image_id=f"{rng.getrandbits(128):032x}",
            room=twin.room,
            floor=twin.floor,
            position=(round(twin.position[0] + dx, 4), round(twin.position[1] + dy, 4), twin.position[2]),
            height_m=twin.height_m,
            yaw_rad=rng.uniform(0, 2 * math.pi),
            included=False,
        )
    )
    rng.shuffle(placed)  # real connectivity files list viewpoints in no particular order
    return placed


def _connect(vps: list[Viewpoint]) -> tuple[set[tuple[int, int]], set[tuple[int, int]]]:
    """Navigable pairs (within rooms, through doorways, along the stairs) and line-of-sight pairs."""
    n = len(vps)
    included = [i for i in range(n) if vps[i].included]
    edges: set[tuple[int, int]] = set()
    for a in included:
        for b in included:
            if a < b and vps[a].room == vps[b].room:
                d = _dist(vps[a].position, vps[b].position)
                if d < MIN_EDGE_M:
                    raise SystemExit(f"viewpoints {a} and {b} in the {vps[a].room} are only {d:.2f} m apart")
                if d <= MAX_EDGE_M:
                    edges.add((a, b))
    for door in DOORS:
        # One edge per doorway: the shortest step through it between viewpoints near it.
        limit = MAX_STAIR_EDGE_M if "stairs" in (door.room_a, door.room_b) else MAX_EDGE_M
        near = {
            room: [i for i in included if vps[i].room == room and _dist(vps[i].position, door.point) <= DOOR_REACH_M]
            for room in (door.room_a, door.room_b)
        }
        steps = sorted(
            (_dist(vps[a].position, vps[b].position), min(a, b), max(a, b))
            for a in near[door.room_a]
            for b in near[door.room_b]
            if MIN_EDGE_M <= _dist(vps[a].position, vps[b].position) <= limit
        )
        if not steps:
            raise SystemExit(
                f"doorway {door.room_a} / {door.room_b} has no viewpoints 1.5-{limit} m apart on its two sides"
            )
        edges.add(steps[0][1:])
    # The excluded twin keeps its flags: the simulator, not the file, drops it.
    twin = next(i for i in range(n) if not vps[i].included)
    original = min(included, key=lambda i: _dist(vps[i].position, vps[twin].position))
    for a, b in list(edges):
        if original in (a, b):
            other = b if a == original else a
            edges.add(tuple(sorted((twin, other))))  # type: ignore[arg-type]
    edges.add(tuple(sorted((twin, original))))  # type: ignore[arg-type]

    visible = set(edges)
    for a in range(n):
        for b in range(a + 1, n):
            if vps[a].room == vps[b].room:
                visible.add((a, b))
                continue
            for door in DOORS:
                if {door.room_a, door.room_b} == {vps[a].room, vps[b].room} and max(
                    _dist(vps[a].position, door.point), _dist(vps[b].position, door.point)
                ) <= DOOR_VIEW_RANGE_M:
                    visible.add((a, b))
    return edges, visible


def _make_objects() -> list[HouseObject]:
    rooms = {room.name: room for room in ROOMS}
    objects = []
    for k, spec in enumerate(OBJECTS):
        # Stair objects sit on the ground floor's frame: their heights are absolute.
        base = FLOOR_Z_M[rooms[spec.room].floor] + spec.bottom_m
        (cx, cy), (sx, sy, sz) = spec.centre_xy, spec.size_m
        objects.append(
            HouseObject(
                obj_id=k + 1,
                name=spec.name,
                room=spec.room,
                lo=(cx - sx / 2, cy - sy / 2, base),
                hi=(cx + sx / 2, cy + sy / 2, base + sz),
            )
        )
    return objects


# -- object annotations -------------------------------------------------------------------


def _camera_axes(heading_rad: float, elevation_rad: float) -> tuple[tuple[float, float, float], ...]:
    """Right, up and forward unit vectors of a camera at a heading (clockwise from +y) and elevation."""
    ch, sh, ce, se = math.cos(heading_rad), math.sin(heading_rad), math.cos(elevation_rad), math.sin(elevation_rad)
    forward = (sh * ce, ch * ce, se)
    right = (ch, -sh, 0.0)
    up = (-sh * se, -ch * se, ce)
    return right, up, forward


def project_box(
    camera: tuple[float, float, float],
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    heading_rad: float,
    elevation_rad: float,
) -> list[int] | None:
    """Pixel box [x, y, w, h] of an axis-aligned 3D box in one 640x480 view, or None if it is not seen."""
    right, up, forward = _camera_axes(heading_rad, elevation_rad)
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    cam = []
    for c in corners:
        rel = (c[0] - camera[0], c[1] - camera[1], c[2] - camera[2])
        cam.append(tuple(sum(r * a for r, a in zip(rel, axis, strict=False)) for axis in (right, up, forward)))
    # Clip the box's edges at the near plane so a box beside or behind the camera still projects correctly.
    points = [p for p in cam if p[2] >= NEAR_M]
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") != 1:
                continue
            p, q = cam[i], cam[j]
            if (p[2] - NEAR_M) * (q[2] - NEAR_M) < 0:
                t = (NEAR_M - p[2]) / (q[2] - p[2])
                points.append(tuple(a + t * (b - a) for a, b in zip(p, q, strict=False)))
    if not points:
        return None
    pixels = [(IMAGE_W / 2 + FOCAL_PX * p[0] / p[2], IMAGE_H / 2 - FOCAL_PX * p[1] / p[2]) for p in points]
    # The box's image is the convex hull of these pixels; only its part inside the frame counts.
    shown = _clip_to_frame(_convex_hull(pixels))
    if not shown:
        return None
    us, vs = [u for u, _ in shown], [v for _, v in shown]
    x0, x1 = max(0, math.floor(min(us))), min(IMAGE_W, math.ceil(max(us)))
    y0, y1 = max(0, math.floor(min(vs))), min(IMAGE_H, math.ceil(max(vs)))
    if x1 - x0 < MIN_BOX_PX or y1 - y0 < MIN_BOX_PX:
        return None
    return [x0, y0, x1 - x0, y1 - y0]


def _convex_hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Counter-clockwise hull (Andrew's monotone chain)."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    upper: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _clip_to_frame(polygon: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Sutherland-Hodgman clip of a convex polygon to the 640x480 image."""
    bounds = ((0, 0.0, 1), (0, float(IMAGE_W), -1), (1, 0.0, 1), (1, float(IMAGE_H), -1))  # axis, limit, keep side
    for axis, limit, side in bounds:
        if not polygon:
            break
        inside = [side * (p[axis] - limit) >= 0 for p in polygon]
        clipped: list[tuple[float, float]] = []
        for k, p in enumerate(polygon):
            q, q_inside = polygon[k - 1], inside[k - 1]
            if inside[k] != q_inside:
                t = (limit - q[axis]) / (p[axis] - q[axis])
                clipped.append((q[0] + t * (p[0] - q[0]), q[1] + t * (p[1] - q[1])))
            if inside[k]:
                clipped.append(p)
        polygon = clipped
    return polygon


def _in_sight(vp: Viewpoint, obj: HouseObject) -> bool:
    """Same room within range, or through a doorway the viewpoint stands near and looks through."""
    centre = obj.centre
    if _dist(vp.position, centre) > OBJECT_RANGE_M:
        return False
    if vp.room == obj.room:
        return True
    for door in DOORS:
        if {door.room_a, door.room_b} != {vp.room, obj.room}:
            continue
        to_door = _dist(vp.position, door.point)
        if to_door > DOOR_VIEW_RANGE_M or to_door >= _dist(vp.position, centre):
            continue
        gap = abs(
            (_heading_to(vp.position, door.point) - _heading_to(vp.position, centre) + math.pi) % (2 * math.pi)
            - math.pi
        )
        if gap <= DOOR_VIEW_CONE_RAD:
            return True
    return False


def _annotate(vps: list[Viewpoint], objects: list[HouseObject]) -> dict[str, dict[str, dict]]:
    bbox: dict[str, dict[str, dict]] = {}
    for vp in vps:
        if not vp.included:
            continue
        entry: dict[str, dict] = {}
        for obj in objects:
            if not _in_sight(vp, obj):
                continue
            views, boxes = [], []
            for view in range(36):
                level, step = divmod(view, 12)
                box = project_box(vp.position, obj.lo, obj.hi, step * math.pi / 6, (level - 1) * math.pi / 6)
                if box is not None:
                    views.append(view)
                    boxes.append(box)
            if views:
                entry[str(obj.obj_id)] = {"name": obj.name, "visible_pos": views, "bbox2d": boxes}
        bbox[vp.image_id] = entry
    return bbox


def build_house(seed: int = DEFAULT_SEED) -> tuple[House, random.Random]:
    """The demo house for a seed, plus the RNG positioned for drawing episodes."""
    rng = random.Random(seed)
    vps = _place_viewpoints(rng)
    objects = _make_objects()
    for obj in objects:
        for vp in vps:
            # Only what stands below the camera can be in the way; a ceiling light is not.
            if (
                vp.room == obj.room
                and obj.lo[2] < vp.position[2]
                and all(
                    lo - 0.3 < p < hi + 0.3 for p, lo, hi in zip(vp.position[:2], obj.lo[:2], obj.hi[:2], strict=False)
                )
            ):
                raise SystemExit(f"a viewpoint in the {vp.room} stands inside the {obj.name}")
    edges, visible = _connect(vps)
    bbox = _annotate(vps, objects)
    seen = {obj_id for entry in bbox.values() for obj_id in entry}
    missing = [o.name for o in objects if str(o.obj_id) not in seen]
    if missing:
        raise SystemExit(f"objects visible from no viewpoint: {', '.join(missing)}")
    house = House(tuple(vps), frozenset(edges), frozenset(visible), tuple(objects), bbox)
    return house, rng


def _pose(vp: Viewpoint) -> list[float]:
    """Row-major 4x4 camera-to-world pose: x right, y down, z forward (as Matterport's), yawed."""
    c, s = math.cos(vp.yaw_rad), math.sin(vp.yaw_rad)
    x, y, z = vp.position
    rows = [
        [c, 0.0, s, x],
        [-s, 0.0, c, y],
        [0.0, -1.0, 0.0, z],
        [0.0, 0.0, 0.0, 1.0],
    ]
    return [round(v, 6) + 0.0 for row in rows for v in row]  # + 0.0 turns -0.0 into 0.0


def connectivity_records(house: House) -> list[dict]:
    n = len(house.viewpoints)

    def flags(i: int, pairs: frozenset[tuple[int, int]]) -> list[bool]:
        return [(min(i, j), max(i, j)) in pairs for j in range(n)]

    return [
        {
            "image_id": vp.image_id,
            "pose": _pose(vp),
            "included": vp.included,
            "visible": flags(i, house.visible),
            "unobstructed": flags(i, house.unobstructed),
            "height": vp.height_m,
        }
        for i, vp in enumerate(house.viewpoints)
    ]


# -- episodes ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Route:
    path: tuple[int, ...]  # viewpoint indices, start first
    length_m: float


def _graph(house: House) -> nx.Graph:
    g = nx.Graph()
    vps = house.viewpoints
    g.add_nodes_from(i for i, vp in enumerate(vps) if vp.included)
    for a, b in sorted(house.unobstructed):
        if vps[a].included and vps[b].included:
            g.add_edge(a, b, weight=_dist(vps[a].position, vps[b].position))
    return g


def _display(name: str) -> str:
    return name.replace("#", " ")


def _turn(delta_rad: float) -> str:
    """Name a change of heading: positive is clockwise, to the right."""
    d = math.degrees((delta_rad + math.pi) % (2 * math.pi) - math.pi)
    if abs(d) <= 40:
        return "straight"
    if abs(d) >= 140:
        return "around"
    return "right" if d > 0 else "left"


class Narrator:
    """Step-by-step instructions for a route, from rooms, turns, stairs and landmarks."""

    def __init__(self, house: House) -> None:
        self.house = house
        self.by_id = {str(o.obj_id): o for o in house.objects}

    def landmark(self, vp_index: int, avoid: Collection[str] = ()) -> HouseObject | None:
        """The closest object of the viewpoint's own room that is seen from it."""
        vp = self.house.viewpoints[vp_index]
        seen = [self.by_id[k] for k in self.house.bbox[vp.image_id]]
        mine = [o for o in seen if o.room == vp.room and o.name not in avoid and o.room != "stairs"]
        return min(mine, key=lambda o: (_dist(vp.position, o.centre), o.obj_id), default=None)

    def _turns(self, path: tuple[int, ...], start_heading_rad: float) -> list[str]:
        pos = [self.house.viewpoints[i].position for i in path]
        headings = [start_heading_rad] + [_heading_to(a, b) for a, b in zip(pos, pos[1:], strict=False)]
        return [_turn(b - a) for a, b in zip(headings, headings[1:], strict=False)]  # turns[k]: before step k

    def _segments(self, path: tuple[int, ...]) -> list[tuple[str, list[int]]]:
        segments: list[tuple[str, list[int]]] = []
        for k, i in enumerate(path):
            room = self.house.viewpoints[i].room
            if segments and segments[-1][0] == room:
                segments[-1][1].append(k)
            else:
                segments.append((room, [k]))
        return segments

    def vertical(self, path: tuple[int, ...]) -> str:
        """'up' or 'down' for a route that changes floor, '' for one that does not."""
        dz = self.house.viewpoints[path[-1]].position[2] - self.house.viewpoints[path[0]].position[2]
        return "up" if dz > 1.5 else "down" if dz < -1.5 else ""

    def step_by_step(self, path: tuple[int, ...], heading_rad: float, goal: HouseObject) -> str:
        turns = self._turns(path, heading_rad)
        segments = self._segments(path)
        opening = {
            "straight": "Walk forward",
            "left": "Turn left and walk",
            "right": "Turn right and walk",
            "around": "Turn around and walk",
        }
        entering = {
            "straight": "Go straight into",
            "left": "Turn left into",
            "right": "Turn right into",
            "around": "Turn around and go into",
        }
        goal_text = f"stop next to the {_display(goal.name)}"
        used = {goal.name}
        sentences = []
        room0, steps0 = segments[0]
        if len(segments) == 1:
            return f"{opening[turns[0]]} across the {room0} and {goal_text}."
        if len(steps0) > 1:
            mark = self.landmark(path[steps0[-1]], used)
            past = f" past the {_display(mark.name)}" if mark else ""
            used |= {mark.name} if mark else set()
            sentences.append(f"{opening[turns[0]]} through the {room0}{past}.")
        else:
            sentences.append(f"{opening[turns[0]]} out of the {room0}.")
        for s, (room, steps) in enumerate(segments[1:], start=1):
            first = steps[0]
            # The turn before the path's first step was already said in the opening sentence.
            turn = turns[first - 1] if first > 1 else "straight"
            last = s == len(segments) - 1
            if room == "stairs":
                # Routes start and end in rooms, so a route on the stairs changes floor.
                sentences.append(f"Go {self.vertical(path)} the stairs.")
                continue
            if segments[s - 1][0] == "stairs":
                where = "top" if self.vertical(path) == "up" else "bottom"
                head = f"At the {where} of the stairs, " + ("walk into" if turn == "straight" else f"turn {turn} into")
            else:
                head = entering[turn]
            if last:
                sentences.append(f"{head} the {room} and {goal_text}.")
            elif len(steps) > 1:
                mark = self.landmark(path[steps[-1]], used)
                used |= {mark.name} if mark else set()
                sentences.append(f"{head} the {room}" + (f" and walk past the {_display(mark.name)}." if mark else "."))
            else:
                sentences.append(f"{head} the {room}.")
        return " ".join(sentences)

    def concise(self, path: tuple[int, ...], goal: HouseObject) -> str:
        rooms = [room for room, _ in self._segments(path)]
        start, end = rooms[0], rooms[-1]
        middle = [r for r in rooms[1:-1] if r != "stairs"]
        goal_name = _display(goal.name)
        if len(rooms) == 1:
            return f"Walk to the {goal_name} on the other side of the {start}."
        vertical = self.vertical(path)
        if vertical:
            return f"Leave the {start}, go {vertical}stairs and wait in the {end} by the {goal_name}."
        if middle:
            return f"Leave the {start}, go through the {' and the '.join(middle)} and wait in the {end} by the {goal_name}."
        return f"Go from the {start} into the {end} and wait by the {goal_name}."

    def by_landmarks(self, path: tuple[int, ...], heading_rad: float, goal: HouseObject) -> str:
        turns = self._turns(path, heading_rad)
        lead = {
            "straight": "Head",
            "left": "Turn left and head",
            "right": "Turn right and head",
            "around": "Turn around and head",
        }[turns[0]]
        clauses: list[str] = []
        used = {goal.name}
        climbed = False
        for k in range(1, len(path) - 1):
            vp = self.house.viewpoints[path[k]]
            if vp.room == "stairs":
                if not climbed:
                    clauses.append(f"take the stairs {self.vertical(path)}")
                    climbed = True
                continue
            mark = self.landmark(path[k], used)
            if mark is None:
                continue
            used.add(mark.name)
            clauses.append(
                f"{lead.lower()} toward the {_display(mark.name)}" if not clauses else f"pass the {_display(mark.name)}"
            )
        end_room = self.house.viewpoints[path[-1]].room
        finish = f"stop in front of the {_display(goal.name)} in the {end_room}"
        if not clauses:
            return f"{lead} to the {end_room} and {finish.split(' in the ')[0]}."
        text = ", ".join(clauses) + f", then {finish}."
        return text[0].upper() + text[1:]


def _route(graph: nx.Graph, a: int, b: int) -> Route:
    length, path = nx.single_source_dijkstra(graph, a, b, weight="weight")
    return Route(tuple(path), length)


def _sample_routes(
    rng: random.Random,
    house: House,
    graph: nx.Graph,
    goals: list[int],
    n_total: int,
    n_cross: int,
    min_vps: int,
) -> list[Route]:
    """Shortest routes of min_vps..7 viewpoints between rooms; n_cross change floor, half of them going up."""
    vps = house.viewpoints
    starts = [i for i in sorted(graph.nodes) if vps[i].room != "stairs"]
    up, down, flat = [], [], []
    for g in goals:
        lengths, paths = nx.single_source_dijkstra(graph, g, weight="weight")
        for s in starts:
            if s == g or vps[s].room == vps[g].room or not min_vps <= len(paths[s]) <= 7:
                continue
            route = Route(tuple(reversed(paths[s])), lengths[s])
            (up if vps[g].floor > vps[s].floor else down if vps[g].floor < vps[s].floor else flat).append(route)
    for pool in (up, down, flat):
        rng.shuffle(pool)
    # Spread the routes over the house: at most two share a start or a goal.
    picked: list[Route] = []
    starts_used: dict[int, int] = {}
    goals_used: dict[int, int] = {}
    for pool, wanted in ((up, n_cross // 2), (down, n_cross - n_cross // 2), (flat, n_total - n_cross)):
        taken = 0
        for route in pool:
            s, g = route.path[0], route.path[-1]
            if taken == wanted:
                break
            if starts_used.get(s, 0) >= 2 or goals_used.get(g, 0) >= 2:
                continue
            picked.append(route)
            starts_used[s] = starts_used.get(s, 0) + 1
            goals_used[g] = goals_used.get(g, 0) + 1
            taken += 1
        if taken < wanted:
            raise SystemExit(f"only {taken} of {wanted} routes could be drawn")
    rng.shuffle(picked)
    return picked


def r2r_records(house: House, rng: random.Random) -> list[dict]:
    graph = _graph(house)
    narrator = Narrator(house)
    goals = [i for i in sorted(graph.nodes) if house.viewpoints[i].room != "stairs"]
    records = []
    for k, route in enumerate(_sample_routes(rng, house, graph, goals, N_R2R, N_R2R_CROSS_FLOOR, min_vps=3)):
        heading = round(rng.uniform(0, 2 * math.pi), 3)
        goal = narrator.landmark(route.path[-1])
        if goal is None:
            raise SystemExit(f"goal viewpoint {house.viewpoints[route.path[-1]].image_id} sees no object to stop by")
        records.append(
            {
                "distance": round(route.length_m, 2),
                "scan": SCAN_ID,
                "path_id": R2R_PATH_ID_BASE + k,
                "path": [house.viewpoints[i].image_id for i in route.path],
                "heading": heading,
                "instructions": [
                    narrator.step_by_step(route.path, heading, goal),
                    narrator.concise(route.path, goal),
                    narrator.by_landmarks(route.path, heading, goal),
                ],
            }
        )
    return records


def _reference(house: House, target: HouseObject) -> tuple[str, str]:
    """How to name the target: plainly, and with a nearby object (which also tells twins apart)."""
    room_objects = [o for o in house.objects if o.room == target.room]
    twins = [o for o in room_objects if o.name == target.name and o is not target]
    names = [o.name for o in room_objects]
    # A helper object must have a unique name in the room and be closer to the target than to any twin.
    helpers = [
        o
        for o in room_objects
        if o.name != target.name
        and names.count(o.name) == 1
        and all(_dist(o.centre, target.centre) < _dist(o.centre, t.centre) - 0.1 for t in twins)
    ]
    if not helpers:
        raise SystemExit(f"the {target.name} in the {target.room} cannot be told apart from its twins")
    near = min(helpers, key=lambda o: (_dist(o.centre, target.centre), o.obj_id))
    name = _display(target.name)
    with_helper = (
        f"the {name} closest to the {_display(near.name)}" if twins else f"the {name} next to the {_display(near.name)}"
    )
    return (with_helper if twins else f"the {name}"), with_helper


def _errand_instructions(
    house: House, narrator: Narrator, route: Route, target: HouseObject, rng: random.Random
) -> list[str]:
    """Three high-level, object-centred instructions in the REVERIE style."""
    errands = list(ERRANDS[target.name])
    rng.shuffle(errands)
    first, second, third = (errands[k % len(errands)] for k in range(3))
    plain, detailed = _reference(house, target)
    room = target.room
    vertical = narrator.vertical(route.path)
    if vertical:
        # "Go upstairs to the upstairs hallway" says the floor twice.
        middle = f"Go {vertical}stairs to the {room.removeprefix('upstairs ')} and {second.format(obj=plain)}"
    else:
        text = second.format(obj=plain)
        middle = f"{text[0].upper()}{text[1:]} in the {room}"
    return [
        f"Go to the {room} and {first.format(obj=plain)}",
        middle,
        f"In the {room}, {third.format(obj=detailed)}",
    ]


def reverie_records(house: House, rng: random.Random) -> list[dict]:
    graph = _graph(house)
    narrator = Narrator(house)
    vps = house.viewpoints
    by_id = {str(o.obj_id): o for o in house.objects}

    # Where each object is best seen from: the closest viewpoint of its room that sees it.
    best_view: dict[int, int] = {}
    for obj in house.objects:
        if obj.room == "stairs":
            continue
        seeing = [i for i in graph.nodes if vps[i].room == obj.room and str(obj.obj_id) in house.bbox[vps[i].image_id]]
        best_view[obj.obj_id] = min(seeing, key=lambda i: (_dist(vps[i].position, obj.centre), i))
    goals = sorted(set(best_view.values()))
    routes = _sample_routes(rng, house, graph, goals, N_REVERIE_PATHS, N_REVERIE_CROSS_FLOOR, min_vps=4)

    records = []
    for ix, route in enumerate(routes):
        end = route.path[-1]
        candidates = sorted(obj_id for obj_id, vp in best_view.items() if vp == end)
        seen_here = sorted(
            int(k)
            for k in house.bbox[vps[end].image_id]
            if by_id[k].room == vps[end].room and by_id[k].room != "stairs"
        )
        targets = [rng.choice(candidates)]
        others = [k for k in seen_here if k not in targets]
        if ix < N_REVERIE_SECOND_TARGETS and others:
            targets.append(rng.choice(others))
        heading = round(rng.uniform(0, 2 * math.pi), 3)
        path_id = REVERIE_PATH_ID_BASE + ix
        for obj_id in targets:
            target = by_id[str(obj_id)]
            records.append(
                {
                    "distance": round(route.length_m, 2),
                    "ix": ix,
                    "scan": SCAN_ID,
                    "heading": heading,
                    "instructions_l": [
                        narrator.step_by_step(route.path, heading, target),
                        narrator.concise(route.path, target),
                        narrator.by_landmarks(route.path, heading, target),
                    ],
                    "path_id": path_id,
                    "objId": obj_id,
                    "path": [vps[i].image_id for i in route.path],
                    "id": f"{path_id}_{obj_id}",
                    "instructions": _errand_instructions(house, narrator, route, target, rng),
                }
            )
    return records


# -- output --------------------------------------------------------------------------------

README_TEXT = """\
# demo_house: a synthetic scan for trying mapgpt without a download

This folder is NOT Matterport3D, R2R or REVERIE data. It is a small synthetic house written
by the mapgpt project with `scripts/make_demo_house.py` (deterministic, seed {seed}); rerun
the script to regenerate it byte for byte. It is laid out exactly like the real data folder,
so every command runs on it with `--split demo`.

The house (scan id `demo_house`) has two floors joined by a staircase:

- ground floor (camera about 1.5 m above z = 0): entrance hall, hallway, living room,
  dining room, kitchen, laundry room;
- stairs: three viewpoints on the treads, rising 0.75 m each;
- upper floor (camera about 1.5 m above z = 3): upstairs hallway, bedroom, master bedroom,
  bathroom, office.

Contents:

| file | what |
| --- | --- |
| `connectivity/demo_house_connectivity.json` | {n_vps} viewpoints, {n_included} of them included (the other is an overlapping duplicate, excluded as the simulator does), in the Matterport3D connectivity format. Neighbours are 1.5-3 m apart (stair steps up to 3.5 m); rooms connect through doorways. |
| `connectivity/scans.txt` | the one scan id |
| `REVERIE/bbox/demo_house.json` | {n_objects} objects (furniture and fittings per room); for each included viewpoint, the objects seen in each of its 36 views with a 640x480 pixel box, computed by pinhole projection of the object's 3D box (same room, or through a doorway, within 6 m; occlusion is ignored) |
| `R2R/R2R_demo.json` | {n_r2r} R2R-style episodes: shortest paths of 3-7 viewpoints, 3 generated step-by-step instructions each |
| `REVERIE/REVERIE_demo.json` | {n_reverie} REVERIE-style episodes over {n_reverie_paths} paths: an errand about a target object visible from the path's end, 3 high-level instructions plus 3 step-by-step ones (`instructions_l`) |

The instructions are template-generated from the route (rooms passed, turns, stairs,
landmark objects), so they are regular and unambiguous rather than natural; scores on this
house say whether the toolkit works end to end, not how good an agent is. There are no
panorama images: what an agent sees of a view comes from the object annotations.
"""


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.encode("utf-8"))


def _validate(connectivity: list[dict], bbox: dict, r2r: list[dict], reverie: list[dict]) -> None:
    """Check the episodes against the toolkit's own graph: walkable, shortest, targets seen."""
    from mapgpt_cli.sim.scan import parse_connectivity

    scan = parse_connectivity(SCAN_ID, connectivity)
    for rec in r2r + reverie:
        path = rec["path"]
        for a, b in zip(path, path[1:], strict=False):
            if not scan.is_edge(a, b):
                raise SystemExit(f"episode {rec['path_id']}: {a} -> {b} is not an edge")
        if abs(scan.path_length(path) - scan.distance(path[0], path[-1])) > 1e-6:
            raise SystemExit(f"episode {rec['path_id']} does not follow a shortest path")
    for rec in reverie:
        if str(rec["objId"]) not in bbox[rec["path"][-1]]:
            raise SystemExit(f"episode {rec['id']}: the target is not visible from the path's end")


def write_demo(out_dir: Path, seed: int = DEFAULT_SEED) -> None:
    """Generate the demo house for a seed and write its data folder."""
    house, rng = build_house(seed)
    connectivity = connectivity_records(house)
    r2r = r2r_records(house, rng)
    reverie = reverie_records(house, rng)
    _validate(connectivity, house.bbox, r2r, reverie)

    compact = {"separators": (",", ":")}
    # The episode files keep the original releases' layout (Python 2 json.dump, indent 2).
    pretty = {"indent": 2, "separators": (", ", ": ")}
    _write(out_dir / "connectivity" / f"{SCAN_ID}_connectivity.json", json.dumps(connectivity, **compact))
    _write(out_dir / "connectivity" / "scans.txt", f"{SCAN_ID}\n")
    _write(out_dir / "REVERIE" / "bbox" / f"{SCAN_ID}.json", json.dumps(house.bbox, sort_keys=True, **compact))
    _write(out_dir / "R2R" / "R2R_demo.json", json.dumps(r2r, **pretty))
    _write(out_dir / "REVERIE" / "REVERIE_demo.json", json.dumps(reverie, **pretty))
    _write(
        out_dir / "README.md",
        README_TEXT.format(
            seed=seed,
            n_vps=len(house.viewpoints),
            n_included=sum(vp.included for vp in house.viewpoints),
            n_objects=len(house.objects),
            n_r2r=len(r2r),
            n_reverie=len(reverie),
            n_reverie_paths=len({rec["path_id"] for rec in reverie}),
        ),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"RNG seed (default {DEFAULT_SEED})")
    args = parser.parse_args(argv)
    write_demo(args.out, args.seed)
    print(f"wrote the {SCAN_ID} data folder to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
