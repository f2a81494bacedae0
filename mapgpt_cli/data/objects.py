"""REVERIE object annotations: which objects each of a viewpoint's 36 views shows, and how big.

The annotation file of a scan (`REVERIE/bbox/<scan>.json`) maps viewpoint -> object id ->
{name, visible_pos (view indices), bbox2d ([x, y, w, h] per visible view)}. Salience is the
bounding-box area in pixels: larger boxes come first. A scan without a file (R2R-only data)
has no objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from mapgpt_cli.data.jsonio import read_json
from mapgpt_cli.data.paths import bbox_file
from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.geometry import VIEW_COUNT


@dataclass(frozen=True)
class ObjectSighting:
    """One annotated object as seen from one viewpoint."""

    obj_id: str
    name: str  # readable: '#' turned into spaces
    area_by_view: dict[int, float]  # view index -> bbox area in px (empty if never in a view)

    @property
    def max_area(self) -> float:
        return max(self.area_by_view.values(), default=0.0)


def readable_name(raw: str) -> str:
    """'kitchen#cabinet' -> 'kitchen cabinet' (runs of separators collapse to one space)."""
    return " ".join(raw.replace("#", " ").split())


def _parse_viewpoint(path: Path, viewpoint: str, objects: object) -> tuple[ObjectSighting, ...]:
    if not isinstance(objects, dict):
        raise DataError(f"object annotation file {path}: entry of viewpoint {viewpoint} is not an object map")
    sightings = []
    for obj_id, record in objects.items():
        try:
            views = [int(v) for v in record["visible_pos"]]
            boxes = record["bbox2d"]
            if len(views) != len(boxes):
                raise ValueError(f"{len(views)} views but {len(boxes)} boxes")
            areas: dict[int, float] = {}
            for view, box in zip(views, boxes, strict=False):
                if not 0 <= view < VIEW_COUNT:
                    raise ValueError(f"view index {view} outside 0..{VIEW_COUNT - 1}")
                areas[view] = max(areas.get(view, 0.0), float(box[2]) * float(box[3]))
            sightings.append(ObjectSighting(str(obj_id), readable_name(str(record["name"])), areas))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DataError(
                f"object annotation file {path}: object {obj_id} at viewpoint {viewpoint} is malformed ({exc})"
            ) from None
    return tuple(sightings)


@lru_cache(maxsize=128)
def _load(data_dir: str, scan: str) -> dict[str, tuple[ObjectSighting, ...]]:
    path = bbox_file(Path(data_dir), scan)
    if not path.exists():
        return {}
    raw = read_json(path, "object annotation file")
    if not isinstance(raw, dict):
        raise DataError(f"object annotation file {path} must hold a JSON object keyed by viewpoint")
    return {str(vp): _parse_viewpoint(path, vp, objects) for vp, objects in raw.items()}


def sightings_at(data_dir: Path | str, scan: str, viewpoint: str) -> tuple[ObjectSighting, ...]:
    """All annotated objects of a viewpoint (cached per scan); empty without annotations."""
    return _load(str(data_dir), scan).get(viewpoint, ())


def visible_objects(data_dir: Path | str, scan: str, viewpoint: str) -> tuple[ObjectSighting, ...]:
    """The objects a grounding step may name at a viewpoint: those inside at least one of its 36 views, in file order.

    The official evaluation's rule: an annotation with an empty `visible_pos` is not seen from there.
    """
    return tuple(s for s in sightings_at(data_dir, scan, viewpoint) if s.area_by_view)


def _ranked_names(scored: list[tuple[str, float]]) -> list[str]:
    """Names by descending area, each once (its largest area counts); ties keep file order."""
    best: dict[str, float] = {}
    for name, area in scored:
        if area > best.get(name, -1.0):
            best[name] = area
    return sorted(best, key=lambda name: -best[name])


def objects_in_view(data_dir: Path | str, scan: str, viewpoint: str, view_index: int) -> list[str]:
    """Readable names of the objects in one of a viewpoint's 36 views, most salient first."""
    if not 0 <= view_index < VIEW_COUNT:
        raise ValueError(f"view index {view_index} is outside 0..{VIEW_COUNT - 1}")
    return _ranked_names(
        [
            (s.name, s.area_by_view[view_index])
            for s in sightings_at(data_dir, scan, viewpoint)
            if view_index in s.area_by_view
        ]
    )


def objects_at(data_dir: Path | str, scan: str, viewpoint: str) -> list[str]:
    """Readable names of the objects visible in any view of a viewpoint, largest box first.

    Objects annotated at the viewpoint but inside none of its 36 views are left out.
    """
    return _ranked_names([(s.name, s.max_area) for s in sightings_at(data_dir, scan, viewpoint) if s.area_by_view])


def object_name(data_dir: Path | str, scan: str, obj_id: str, viewpoints: tuple[str, ...] | list[str]) -> str | None:
    """Readable name of an annotated object, from the first of `viewpoints` that lists it (None: none does)."""
    for viewpoint in viewpoints:
        for sighting in sightings_at(data_dir, scan, viewpoint):
            if sighting.obj_id == obj_id:
                return sighting.name
    return None
