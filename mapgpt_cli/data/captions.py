"""The captions file: one JSON object mapping a view (or a place) to its scene and objects.

Keys are `<scan>_<viewpoint>_<view_index>` (one of the 36 views of that viewpoint's panorama,
or 36..59: one of NavGPT's 24 views, 8 directions x 3 elevations) or `<scan>_<viewpoint>` (a
place as a whole). Values are a plain scene string or `{"scene": "...", "objects": [...]}`;
`mapgpt views caption` writes the second form.
Written atomically (temp file, fsync, rename), so a reader never sees half a file.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.errors import DataError

VIEW_COUNT = 36  # views per panorama (12 headings x 3 elevations), as sim/geometry numbers them
# Indices 36..59 are NavGPT's 8 directions x 3 elevations (sim/geometry.py: navgpt_view_index).
KEY_VIEW_COUNT = VIEW_COUNT + 24
# Scan ids are letters and digits (the demo house's has an underscore, other datasets' a hyphen);
# viewpoint ids are letters and digits (hex in Matterport3D).
_VIEW_KEY = re.compile(r"^(?P<scan>[A-Za-z0-9][\w-]*)_(?P<viewpoint>[A-Za-z0-9]+)_(?P<view>\d{1,2})$")
_PLACE_KEY = re.compile(r"^(?P<scan>[A-Za-z0-9][\w-]*)_(?P<viewpoint>[A-Za-z0-9]+)$")
_FORMAT_HINT = (
    "a JSON object mapping '<scan>_<viewpoint>_<view_index>' (or '<scan>_<viewpoint>') "
    'to a scene string or {"scene": "...", "objects": ["...", ...]}'
)


@dataclass(frozen=True)
class SceneCaption:
    """What one view shows: a short scene description and the objects in view, most salient first."""

    scene: str
    objects: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"scene": self.scene, "objects": list(self.objects)}


def view_key(scan: str, viewpoint: str, view_index: int) -> str:
    """The key of one view: `<scan>_<viewpoint>_<view_index>`."""
    return f"{scan}_{viewpoint}_{view_index}"


def place_key(scan: str, viewpoint: str) -> str:
    """The key of a whole place: `<scan>_<viewpoint>`."""
    return f"{scan}_{viewpoint}"


def is_caption_key(key: str) -> bool:
    """True for `<scan>_<viewpoint>_<view_index>` (index 0..59: the 36, then NavGPT's 24) and `<scan>_<viewpoint>`."""
    view = _VIEW_KEY.match(key)
    if view is not None:
        return int(view.group("view")) < KEY_VIEW_COUNT
    return _PLACE_KEY.match(key) is not None


def as_caption(value: object) -> SceneCaption | None:
    """A file value as a SceneCaption: a string is the scene alone; None when the value has another shape."""
    if isinstance(value, str):
        return SceneCaption(value)
    if isinstance(value, SceneCaption):
        return value
    if not isinstance(value, Mapping) or not set(value) <= {"scene", "objects"} or "scene" not in value:
        return None
    scene, objects = value["scene"], value.get("objects", [])
    if not isinstance(scene, str) or not isinstance(objects, list) or not all(isinstance(o, str) for o in objects):
        return None
    return SceneCaption(scene, tuple(objects))


def parse_captions(data: object, path: Path | str) -> dict[str, SceneCaption]:
    """Validate a parsed captions file; the first bad key (or the wrong top-level shape) raises DataError."""
    if not isinstance(data, dict):
        raise DataError(f"captions file {path} must be {_FORMAT_HINT}, not a JSON {type(data).__name__}")
    captions: dict[str, SceneCaption] = {}
    for key, value in data.items():
        if not is_caption_key(key):
            raise DataError(
                f"captions file {path}: key {key!r} is not of the form '<scan>_<viewpoint>_<view_index>' "
                "(view index 0..59) or '<scan>_<viewpoint>'"
            )
        caption = as_caption(value)
        if caption is None:
            raise DataError(
                f"captions file {path}: the value of {key!r} must be a scene string or "
                '{"scene": "...", "objects": ["...", ...]}'
            )
        captions[key] = caption
    return captions


def read_captions(path: Path | str) -> dict[str, SceneCaption]:
    """Read and validate a captions file; a missing, corrupt or misshapen one raises DataError naming it."""
    return parse_captions(read_json(Path(path), "captions file"), path)


def write_captions(path: Path | str, captions: Mapping[str, SceneCaption]) -> None:
    """Write every caption (keys sorted, dict values) to a temp file, fsync it and rename it into place."""
    target = Path(path)
    # One entry per line: readable, and a rerun's additions show up as whole lines in a diff.
    lines = [
        f" {json.dumps(key)}: {json.dumps(captions[key].to_json(), ensure_ascii=False)}" for key in sorted(captions)
    ]
    text = "{\n" + ",\n".join(lines) + ("\n}\n" if lines else "}\n")
    # One temp name per writer, so two processes never write into the same temp file.
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise DataError(f"captions file {target} cannot be written: {exc.strerror or exc}") from None
