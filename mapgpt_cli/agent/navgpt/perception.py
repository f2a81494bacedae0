"""Where NavGPT's per-direction text comes from: a captions file, object annotations, optional summaries.

The official agent reads precomputed BLIP-2 descriptions of each of its 8 directions (three views
each, summarised by an LLM), a summary per viewpoint and the objects within 3 m (from the
Matterport3D house segmentations). Here a direction's scene is the captions of NavGPT's own views
of it (`mapgpt views render --views navgpt`: indices 36..59, up / ahead / down) when the captions
file holds any, else those of the horizon views (of the 12 at 30 degree steps) whose heading falls
in it (one view for Front/Right/Rear/Left, two for the diagonals). With the obs_summarizer step on
(agent/navgpt/summary.py) those captions are replaced by the model's one-sentence summary. The
viewpoint summary is the place caption `<scan>_<viewpoint>`, else the model's summary of the 8
directions, else the heading-0 horizon view's scene. Objects come from REVERIE's bbox annotations
(objects visible within 3 m; heading from the box centre in its largest view, distance unknown),
or from the captions' object lists (the view's heading), or none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

from mapgpt_cli.agent.navgpt.observation import (
    DIRECTION_COUNT,
    Percept,
    SeenObject,
    heading_bin,
    join_scenes,
    object_bin,
)
from mapgpt_cli.agent.observations import NO_DESCRIPTION
from mapgpt_cli.data.captions import SceneCaption, place_key, view_key
from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.objects import readable_name
from mapgpt_cli.data.paths import bbox_file
from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.geometry import (
    CAMERA_HEIGHT_PX,
    CAMERA_VFOV_RAD,
    CAMERA_WIDTH_PX,
    ELEVATION_COUNT,
    HEADING_COUNT,
    NAVGPT_VIEW_BASE,
    navgpt_view_angles,
    navgpt_view_index,
)

HORIZON_ROW = 1
VIEW_STEP_DEG = 360.0 / HEADING_COUNT
# Focal length in pixels of the 640x480, 60 degree vertical FOV camera the annotations were drawn in.
FOCAL_PX = (CAMERA_HEIGHT_PX / 2.0) / math.tan(CAMERA_VFOV_RAD / 2.0)


class Perception(Protocol):
    def percept(self, viewpoint: str) -> Percept: ...


def navgpt_views(direction: int) -> list[int]:
    """NavGPT's own views of an absolute direction (0..7), up first, then ahead, then down."""
    return [navgpt_view_index(direction, row) for row in reversed(range(ELEVATION_COUNT))]


def horizon_views(direction: int) -> list[int]:
    """The horizon view indices (12..23) whose heading lies in an absolute direction bin."""
    return [
        HORIZON_ROW * HEADING_COUNT + s for s in range(HEADING_COUNT) if heading_bin(s * VIEW_STEP_DEG) == direction
    ]


@lru_cache(maxsize=32)
def _boxes(data_dir: str, scan: str) -> dict[str, Any]:
    path = bbox_file(Path(data_dir), scan)
    if not path.exists():
        return {}
    raw = read_json(path, "object annotation file")
    if not isinstance(raw, dict):
        raise DataError(f"object annotation file {path} must hold a JSON object keyed by viewpoint")
    return raw


def box_heading_deg(view_index: int, box: list[float]) -> float:
    """The absolute heading of a box's centre in one of the 36 views (x offset through the pinhole)."""
    centre_x = float(box[0]) + float(box[2]) / 2.0
    offset = math.degrees(math.atan((centre_x - CAMERA_WIDTH_PX / 2.0) / FOCAL_PX))
    return (view_index % HEADING_COUNT) * VIEW_STEP_DEG + offset


def annotated_objects(data_dir: Path, scan: str, viewpoint: str) -> list[dict[str, SeenObject]]:
    """The annotated objects by direction bin: name -> heading of the largest box (largest box wins a name)."""
    found: list[dict[str, tuple[float, SeenObject]]] = [{} for _ in range(DIRECTION_COUNT)]
    path = bbox_file(Path(data_dir), scan)
    for obj_id, record in (_boxes(str(data_dir), scan).get(viewpoint) or {}).items():
        try:
            views, boxes = [int(v) for v in record["visible_pos"]], record["bbox2d"]
            scored = [(float(b[2]) * float(b[3]), v, b) for v, b in zip(views, boxes, strict=True)]
            name = readable_name(str(record["name"]))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DataError(
                f"object annotation file {path}: object {obj_id} at {viewpoint} is malformed ({exc})"
            ) from None
        if not scored:
            continue
        area, view, box = max(scored, key=lambda s: (s[0], -s[1]))
        heading = box_heading_deg(view, box)
        slot = found[object_bin(heading)]
        if name not in slot or area > slot[name][0]:
            slot[name] = (area, SeenObject(heading))
    return [{name: seen for name, (_, seen) in slot.items()} for slot in found]


class CaptionPerception:
    """Percepts from a captions file and the chosen object source, cached per viewpoint.

    `set_summaries` lays the obs_summarizer's texts over a viewpoint's captions; it is called
    (by the agent, which awaits the model) before that viewpoint's percept is first read.
    """

    def __init__(self, data_dir: Path, scan: str, captions: Mapping[str, SceneCaption], objects: str) -> None:
        self.data_dir, self.scan, self.captions, self.objects = Path(data_dir), scan, captions, objects
        self._cache: dict[str, Percept] = {}
        self._summaries: dict[str, tuple[tuple[str | None, ...], str | None]] = {}

    def _caption(self, viewpoint: str, view: int) -> SceneCaption | None:
        return self.captions.get(view_key(self.scan, viewpoint, view))

    def direction_views(self, viewpoint: str, direction: int) -> list[tuple[int, SceneCaption]]:
        """The captioned views describing a direction: NavGPT's own views if any is captioned, else the horizon's."""
        for views in (navgpt_views(direction), horizon_views(direction)):
            found = [(view, c) for view in views if (c := self._caption(viewpoint, view)) is not None]
            if found:
                return found
        return []

    def place_caption(self, viewpoint: str) -> SceneCaption | None:
        """The captions file's caption of the whole place, if it has one."""
        return self.captions.get(place_key(self.scan, viewpoint))

    def has_summaries(self, viewpoint: str) -> bool:
        """True once set_summaries was called for the viewpoint."""
        return viewpoint in self._summaries

    def set_summaries(self, viewpoint: str, directions: tuple[str | None, ...], summary: str | None) -> None:
        """The model's text per direction (None: keep the captions) and for the viewpoint (None: the fallback)."""
        self._summaries[viewpoint] = (directions, summary)
        self._cache.pop(viewpoint, None)

    def percept(self, viewpoint: str) -> Percept:
        """The viewpoint's 8 direction texts, objects by direction and summary."""
        cached = self._cache.get(viewpoint)
        if cached is not None:
            return cached
        summarised, summarised_place = self._summaries.get(viewpoint, ((None,) * DIRECTION_COUNT, None))
        directions = []
        caption_objects: list[dict[str, SeenObject]] = [{} for _ in range(DIRECTION_COUNT)]
        for direction in range(DIRECTION_COUNT):
            views = self.direction_views(viewpoint, direction)
            for view, caption in views:
                heading = view_heading_deg(view)
                for name in caption.objects:
                    caption_objects[direction].setdefault(name, SeenObject(heading))
            text = summarised[direction] or join_scenes([caption.scene for _, caption in views])
            directions.append(text or NO_DESCRIPTION)
        if self.objects == "annotations":
            objects = annotated_objects(self.data_dir, self.scan, viewpoint)
        elif self.objects == "captions":
            objects = caption_objects
        else:
            objects = [{} for _ in range(DIRECTION_COUNT)]
        whole = self.place_caption(viewpoint)
        if whole is not None:
            summary = whole.scene
        elif summarised_place is not None:
            summary = summarised_place
        else:
            front = self._caption(viewpoint, HORIZON_ROW * HEADING_COUNT)
            summary = front.scene if front is not None else NO_DESCRIPTION
        found = Percept(tuple(directions), tuple(objects), summary)
        self._cache[viewpoint] = found
        return found


def view_heading_deg(view: int) -> float:
    """The absolute heading of a captioned view: one of the 36 (30 degree steps) or of NavGPT's 24 (45 degree steps)."""
    if view >= NAVGPT_VIEW_BASE:
        return math.degrees(navgpt_view_angles(view)[0])
    return (view % HEADING_COUNT) * VIEW_STEP_DEG
