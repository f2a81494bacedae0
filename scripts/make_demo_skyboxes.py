#!/usr/bin/env python
"""Write small procedural skyboxes for the package's demo house, one MatterSim strip per viewpoint.

Each viewpoint's surroundings are painted on an equirectangular panorama (heading clockwise
from +y, as the simulator measures it): walls in the room's own colour, a darker floor and a
lighter ceiling, the room's name on every wall, and every annotated object of
`REVERIE/bbox/demo_house.json` as a coloured box with its name, in the direction of its
annotated 2-D box. The panorama is then resampled into the six cube faces with the pose
rotation of `connectivity/demo_house_connectivity.json` (the inverse of the renderer's
mapping), so `mapgpt views render --split demo` shows each object where its bbox says.
Deterministic: the same inputs give the same bytes (OpenCV's JPEG encoder is deterministic).

    python scripts/make_demo_skyboxes.py [--demo-dir mapgpt_cli/data/demo] [--face-px 128]
"""

from __future__ import annotations

import argparse
import colorsys
import hashlib
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_demo_house import DEFAULT_SEED, SCAN_ID, build_house  # noqa: E402

DEFAULT_DEMO_DIR = Path(__file__).resolve().parents[1] / "mapgpt_cli" / "data" / "demo"
PANO_W, PANO_H = 2048, 1024
IMAGE_W, IMAGE_H = 640, 480  # the camera the bbox annotations were drawn for
TAN_HALF_VFOV = math.tan(math.radians(30))
FONT = cv2.FONT_HERSHEY_DUPLEX
JPEG_QUALITY = 80
SUPERSAMPLE = 2


def _colour(name: str, saturation: float, value: float) -> tuple[int, int, int]:
    """A stable BGR colour per name (hue from its sha256)."""
    hue = int(hashlib.sha256(name.encode()).hexdigest()[:4], 16) / 65535.0
    r, g, b = colorsys.hsv_to_rgb(hue, saturation, value)
    return int(b * 255), int(g * 255), int(r * 255)


def _ray(heading: float, elevation: float, px: float, py: float) -> np.ndarray:
    """World direction through pixel (px, py) of a 640x480 view at heading/elevation (render/README.md)."""
    a = (2.0 * px / IMAGE_W - 1.0) * TAN_HALF_VFOV * IMAGE_W / IMAGE_H
    b = (1.0 - 2.0 * py / IMAGE_H) * TAN_HALF_VFOV
    sh, ch, se, ce = math.sin(heading), math.cos(heading), math.sin(elevation), math.cos(elevation)
    f = np.array([sh * ce, ch * ce, se])
    r = np.array([ch, -sh, 0.0])
    u = np.array([-se * sh, -se * ch, ce])
    return f + a * r + b * u


def _angles(ray: np.ndarray) -> tuple[float, float]:
    return math.atan2(ray[0], ray[1]) % (2 * math.pi), math.atan2(ray[2], math.hypot(ray[0], ray[1]))


def _pano_xy(heading: float, elevation: float) -> tuple[float, float]:
    return heading / (2 * math.pi) * PANO_W, (math.pi / 2 - elevation) / math.pi * PANO_H


def _object_box(record: dict) -> tuple[float, float, float, float]:
    """Heading span and elevation span (radians) of an object, from its largest unclipped annotated box."""
    boxes = list(zip(record["visible_pos"], record["bbox2d"], strict=True))

    def score(item: tuple[int, list[int]]) -> tuple[bool, int]:
        x, y, w, h = item[1]
        inside = x > 0 and y > 0 and x + w < IMAGE_W and y + h < IMAGE_H
        return inside, w * h

    view, (x, y, w, h) = max(boxes, key=score)
    heading, elevation = (view % 12) * math.pi / 6, (view // 12 - 1) * math.pi / 6
    cx, cy = x + w / 2, y + h / 2
    h_left, _ = _angles(_ray(heading, elevation, x, cy))
    h_right, _ = _angles(_ray(heading, elevation, x + w, cy))
    _, e_top = _angles(_ray(heading, elevation, cx, y))
    _, e_bottom = _angles(_ray(heading, elevation, cx, y + h))
    if h_right < h_left:
        h_right += 2 * math.pi
    return h_left, h_right, e_bottom, e_top


def _text(pano: np.ndarray, text: str, centre: tuple[float, float], scale: float, colour: tuple[int, int, int]) -> None:
    (tw, th), _ = cv2.getTextSize(text, FONT, scale, 2)
    for shift in (-PANO_W, 0, PANO_W):  # names near heading 0 wrap around
        org = (int(centre[0] - tw / 2) + shift, int(centre[1] + th / 2))
        cv2.putText(pano, text, org, FONT, scale, (0, 0, 0), 6, cv2.LINE_AA)
        cv2.putText(pano, text, org, FONT, scale, colour, 2, cv2.LINE_AA)


def panorama(room: str, objects: dict[str, dict]) -> np.ndarray:
    """The equirectangular surroundings of one viewpoint (BGR, heading 0 at the left edge)."""
    wall = np.array(_colour(room, 0.45, 0.85), dtype=np.float32)
    rows = np.linspace(math.pi / 2, -math.pi / 2, PANO_H)[:, None]
    shade = np.where(rows > math.radians(35), 1.25, np.where(rows < math.radians(-25), 0.55, 1.0))
    pano = np.clip(wall[None, None, :] * shade[:, :, None] * np.ones((1, PANO_W, 1)), 0, 255).astype(np.uint8)
    for k in range(4):
        _text(pano, room, ((k + 0.5) * PANO_W / 4, PANO_H * 0.32), 2.2, (255, 255, 255))
    for record in sorted(objects.values(), key=lambda r: r["name"]):
        name = record["name"].replace("#", " ")
        h0, h1, e0, e1 = _object_box(record)
        (x0, y1), (x1, y0) = _pano_xy(h0, e0), _pano_xy(h1, e1)
        x1 += PANO_W if x1 < x0 else 0
        for shift in (-PANO_W, 0, PANO_W):
            cv2.rectangle(pano, (int(x0) + shift, int(y0)), (int(x1) + shift, int(y1)), _colour(name, 0.8, 0.7), -1)
        _text(pano, name, ((x0 + x1) / 2 % PANO_W, (y0 + y1) / 2), 1.3, (255, 255, 255))
    return pano


def face_directions(n: int) -> list[np.ndarray]:
    """Per strip slot 0..5, the skybox-frame direction v of every texel centre (n, n, 3), inverting the OpenGL lookup."""
    t, s = np.meshgrid((np.arange(n) + 0.5) / n * 2 - 1, (np.arange(n) + 0.5) / n * 2 - 1, indexing="ij")
    one = np.ones_like(s)
    return [
        np.stack([s, one, t], axis=-1),  # slot 0: +Y, v = (sc, 1, tc)
        np.stack([s, -t, one], axis=-1),  # slot 1: +Z
        np.stack([one, -t, -s], axis=-1),  # slot 2: +X
        np.stack([-s, -t, -one], axis=-1),  # slot 3: -Z
        np.stack([-one, -t, s], axis=-1),  # slot 4: -X
        np.stack([s, -one, -t], axis=-1),  # slot 5: -Y
    ]


def strip_from_panorama(pano: np.ndarray, rotation: np.ndarray, n: int) -> np.ndarray:
    """Six n x n faces side by side: each texel shows the panorama in world direction -R v."""
    big = n * SUPERSAMPLE
    padded = np.concatenate([pano[:, -2:], pano, pano[:, :2]], axis=1)  # wrap the heading seam for bilinear
    faces = []
    for v in face_directions(big):
        ray = -(v @ rotation.T)  # rows: -R v
        heading = np.arctan2(ray[..., 0], ray[..., 1]) % (2 * np.pi)
        elevation = np.arctan2(ray[..., 2], np.hypot(ray[..., 0], ray[..., 1]))
        map_x = (heading / (2 * np.pi) * PANO_W - 0.5 + 2).astype(np.float32)
        map_y = ((np.pi / 2 - elevation) / np.pi * PANO_H - 0.5).astype(np.float32)
        face = cv2.remap(padded, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        faces.append(cv2.resize(face, (n, n), interpolation=cv2.INTER_AREA))
    return np.concatenate(faces, axis=1)


def write_skyboxes(demo_dir: Path, face_px: int, seed: int = DEFAULT_SEED) -> int:
    """Write one `<vp>_skybox_small.jpg` per included viewpoint; returns the total bytes written."""
    records = json.loads((demo_dir / "connectivity" / f"{SCAN_ID}_connectivity.json").read_text())
    bbox = json.loads((demo_dir / "REVERIE" / "bbox" / f"{SCAN_ID}.json").read_text())
    house, _ = build_house(seed)
    rooms = {vp.image_id: vp.room for vp in house.viewpoints}
    out = demo_dir / "skybox" / SCAN_ID / "matterport_skybox_images"
    out.mkdir(parents=True, exist_ok=True)
    total = 0
    for record in records:
        if not record["included"]:
            continue
        vp = record["image_id"]
        rotation = np.array(record["pose"], dtype=np.float64).reshape(4, 4)[:3, :3]
        strip = strip_from_panorama(panorama(rooms[vp], bbox.get(vp, {})), rotation, face_px)
        ok, data = cv2.imencode(".jpg", strip, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        assert ok
        (out / f"{vp}_skybox_small.jpg").write_bytes(data.tobytes())
        total += len(data)
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--demo-dir", type=Path, default=DEFAULT_DEMO_DIR)
    parser.add_argument("--face-px", type=int, default=128)
    args = parser.parse_args(argv)
    total = write_skyboxes(args.demo_dir, args.face_px)
    print(f"wrote skyboxes ({total / 1024:.0f} KiB) under {args.demo_dir / 'skybox'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
