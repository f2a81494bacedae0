"""What the agent sees of each place: a text description, an image file, REVERIE surroundings.

A place is observed the way MapGPT observes a candidate: through the view (one of the 36
discretised views of the panorama the agent stands in) that looks most directly at it. So its
image, caption and objects belong to the *observing* viewpoint's view `view_index`.

Captions file (optional, `--captions`, format in data/captions.py): one JSON object mapping a
key to a scene string or `{"scene": ..., "objects": [...]}` (what `mapgpt views caption` writes).
`<scan>_<viewpoint>_<view_index>` captions that view of that viewpoint's panorama;
`<scan>_<viewpoint>` captions a place as a whole and is used, when no per-view caption exists,
for every sighting of that place. E.g.
`{"8194nk5LbLH_c9e8dc09263e4d0da77d16de0ecddd39_14": "a hotel lobby with a bar"}`. A caption's
objects come first in the text, then the REVERIE annotations of that view not already named.

Images folder (optional, `--images`): `DIR/<scan>/<viewpoint>/<view_index>.jpg`, one JPEG
per discretised view of each viewpoint (as the official code reads them), sent to the model
as base64 data URIs with detail "low".
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from mapgpt_cli.data.captions import SceneCaption, as_caption, place_key, read_captions, view_key
from mapgpt_cli.data.objects import objects_at, objects_in_view
from mapgpt_cli.errors import DataError
from mapgpt_cli.llm.messages import image_data_uri

MAX_OBJECTS_PER_VIEW = 8
NO_DESCRIPTION = "no description available"
NO_OBJECTS = "no objects recognised"


@dataclass(frozen=True)
class PlaceObservation:
    """One place as seen from a neighbour: the view that shows it, a text description, an image file."""

    viewpoint: str  # the place seen
    seen_from: str  # the viewpoint whose panorama holds the view
    view_index: int  # 0..35 in seen_from's panorama
    text: str
    image_path: Path | None = None  # set when observations are images


@dataclass(frozen=True)
class ImageRef:
    """An image put into a prompt: which place, which file, and a digest for logs."""

    place_id: int
    path: Path
    sha256: str
    data_uri: str


def text_observation(scene: str | None, objects: Sequence[str]) -> str:
    """'{scene}, which also includes {objects}', degrading to whichever half is known."""
    names = ", ".join(objects)
    scene = scene.strip().rstrip(".") if scene else ""
    if scene and names:
        return f"{scene}, which also includes {names}"
    if scene:
        return scene
    if names:
        return f"a view which includes {names}"
    return NO_DESCRIPTION


def _unique(names: Iterable[str]) -> list[str]:
    seen: dict[str, None] = {}
    for name in names:
        clean = " ".join(name.split())
        if clean:
            seen.setdefault(clean, None)
    return list(seen)


@lru_cache(maxsize=8)
def _load_captions_cached(path: str) -> Mapping[str, SceneCaption]:
    return read_captions(path)


def load_captions(path: Path | str) -> Mapping[str, SceneCaption]:
    """Read (once per process) a captions file; a malformed one raises DataError naming it and the first bad key."""
    return _load_captions_cached(str(path))


def image_file(images_dir: Path, scan: str, viewpoint: str, view_index: int) -> Path:
    return Path(images_dir) / scan / viewpoint / f"{view_index}.jpg"


@lru_cache(maxsize=512)
def _read_image(path: str) -> tuple[str, str]:
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise DataError(
            f"image {path} is missing; check --images (expected <scan>/<viewpoint>/<view_index>.jpg)"
        ) from None
    except OSError as exc:
        raise DataError(f"image {path} cannot be read: {exc}") from None
    return hashlib.sha256(data).hexdigest(), image_data_uri(data)


def load_image(place_id: int, path: Path) -> ImageRef:
    """Read an image file as a data URI; a missing file raises DataError naming it."""
    digest, uri = _read_image(str(path))
    return ImageRef(place_id=place_id, path=Path(path), sha256=digest, data_uri=uri)


class ObservationSource:
    """Builds the observation of a candidate view and the surroundings of a viewpoint in one scan."""

    def __init__(
        self,
        data_dir: Path,
        scan: str,
        *,
        captions: Mapping[str, SceneCaption | str] | None = None,
        images_dir: Path | None = None,
        max_objects: int = MAX_OBJECTS_PER_VIEW,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.scan = scan
        self.captions = captions or {}
        self.images_dir = Path(images_dir) if images_dir is not None else None
        self.max_objects = max_objects

    def caption(self, seen_from: str, view_index: int, place: str) -> SceneCaption | None:
        """The per-view caption of seen_from's view, else the place's own caption."""
        value = self.captions.get(view_key(self.scan, seen_from, view_index)) or self.captions.get(
            place_key(self.scan, place)
        )
        # Plain strings are accepted from callers that build the mapping themselves.
        return as_caption(value) if value is not None else None

    def observe(self, seen_from: str, view_index: int, place: str) -> PlaceObservation:
        """The place `place` as it appears in view `view_index` of the panorama at `seen_from`."""
        caption = self.caption(seen_from, view_index, place)
        annotated = objects_in_view(self.data_dir, self.scan, seen_from, view_index)
        # The caption's own objects (what the captioning model saw) first, then the annotations.
        named = [*caption.objects, *annotated] if caption is not None else annotated
        objects = _unique(named)[: self.max_objects]
        image = image_file(self.images_dir, self.scan, seen_from, view_index) if self.images_dir is not None else None
        return PlaceObservation(
            viewpoint=place,
            seen_from=seen_from,
            view_index=view_index,
            text=text_observation(caption.scene if caption is not None else None, objects),
            image_path=image,
        )

    def surroundings(self, viewpoint: str) -> str:
        """REVERIE 'Surroundings': every object visible from the viewpoint, most salient first."""
        names = _unique(objects_at(self.data_dir, self.scan, viewpoint))
        return ", ".join(names) if names else NO_OBJECTS


def choose_image_places(
    candidate_ids: Sequence[int],
    supplementary_ids_recent_first: Sequence[int],
    visited_ids_recent_first: Sequence[int],
    limit: int | None,
) -> list[int]:
    """Places that get an image under the model's limit, in priority order.

    Current candidates first (they are the action space), then the most recently seen
    supplementary places, then visited places; whatever does not fit is described in text.
    """
    ordered = _unique_ids([*candidate_ids, *supplementary_ids_recent_first, *visited_ids_recent_first])
    return ordered if limit is None else ordered[: max(limit, 0)]


def _unique_ids(ids: Iterable[int]) -> list[int]:
    seen: dict[int, None] = {}
    for i in ids:
        seen.setdefault(i, None)
    return list(seen)
