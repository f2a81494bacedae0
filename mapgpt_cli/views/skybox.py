"""Skybox inputs -> one (N, 6N, 3) BGR strip per viewpoint, the array the simulator uploads.

Three layouts of the Matterport3D download are read, detected per scan:
- MatterSim's strip `<scan>/matterport_skybox_images/<vp>_skybox_small.jpg` (six N x N faces);
- the download's six faces `<vp>_skybox{0..5}_sami.jpg` in that folder, reduced as the
  simulator's `scripts/downsize_skybox.py` does (512 x 512, cv2.INTER_AREA, strip saved as a
  quality-95 JPEG), so the views match what a simulator fed from that script would render;
- the per-scan `matterport_skybox_images.zip` of the download, read in place.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from mapgpt_cli.data.paths import DEMO_DATA_DIR
from mapgpt_cli.errors import DataError
from mapgpt_cli.views.render import FACE_COUNT, check_strip

SKYBOX_FOLDER = "matterport_skybox_images"
STRIP_SUFFIX = "_skybox_small.jpg"
DOWNSIZED_FACE_PX = 512  # downsize_skybox.py's NEW_WIDTH / NEW_HEIGHT
DOWNSIZE_JPEG_QUALITY = 95  # cv2.imwrite's default, which downsize_skybox.py uses

KIND_STRIP = "strip"
KIND_FACES = "faces"
KIND_ZIP = "zip"


def strip_name(viewpoint: str) -> str:
    return f"{viewpoint}{STRIP_SUFFIX}"


def face_name(viewpoint: str, slot: int) -> str:
    return f"{viewpoint}_skybox{slot}_sami.jpg"


@dataclass(frozen=True)
class SkyboxSource:
    """Where one scan's skyboxes are: a folder (strips or six faces per viewpoint) or the download's zip."""

    scan: str
    kind: str  # KIND_STRIP / KIND_FACES (a folder, by what it holds; each viewpoint may use either) or KIND_ZIP
    path: Path  # the folder or the zip file


def find_source(skybox_dir: Path, scan: str) -> SkyboxSource:
    """Detect the layout of a scan's skyboxes under skybox_dir; none found raises DataError naming the paths tried."""
    folder = skybox_dir / scan / SKYBOX_FOLDER
    if folder.is_dir():
        has_strip = next(folder.glob(f"*{STRIP_SUFFIX}"), None) is not None
        return SkyboxSource(scan, KIND_STRIP if has_strip else KIND_FACES, folder)
    for archive in (
        skybox_dir / scan / f"{SKYBOX_FOLDER}.zip",
        skybox_dir / "v1" / "scans" / scan / f"{SKYBOX_FOLDER}.zip",
    ):
        if archive.is_file():
            return SkyboxSource(scan, KIND_ZIP, archive)
    raise DataError(
        f"no skyboxes for scan {scan}: neither {folder}/ nor {skybox_dir / scan / (SKYBOX_FOLDER + '.zip')} exists; "
        "check --skybox-dir (the folder holding <scan>/matterport_skybox_images)"
    )


def decode_image(data: bytes, source: str) -> np.ndarray:
    """Decode JPEG/PNG bytes to BGR uint8; a truncated or corrupt file raises DataError naming it."""
    if data[:2] == b"\xff\xd8" and b"\xff\xd9" not in data[-4096:]:
        # libjpeg would return a grey-padded image with only a warning on stderr.
        raise DataError(f"{source} is a truncated JPEG (no end-of-image marker); download it again")
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None:
        raise DataError(f"{source} is not a readable JPEG or PNG image; download it again")
    return image


def _read_file(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"skybox image {path} is missing; check --skybox-dir") from None
    except OSError as exc:
        raise DataError(f"skybox image {path} cannot be read: {exc.strerror or exc}") from None


def strip_from_faces(faces: list[np.ndarray], source: str) -> np.ndarray:
    """downsize_skybox.py: each face to 512 x 512 with INTER_AREA, side by side, through a quality-95 JPEG."""
    resized = []
    for slot, face in enumerate(faces):
        if face.shape[0] != face.shape[1]:
            raise DataError(f"{source}: skybox face {slot} is {face.shape[1]}x{face.shape[0]}, not square")
        size = (DOWNSIZED_FACE_PX, DOWNSIZED_FACE_PX)
        resized.append(cv2.resize(face, size, interpolation=cv2.INTER_AREA))
    strip = np.concatenate(resized, axis=1)
    ok, encoded = cv2.imencode(".jpg", strip, [cv2.IMWRITE_JPEG_QUALITY, DOWNSIZE_JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit BGR array
        raise DataError(f"{source}: could not encode the downsized strip")
    decoded = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
    assert decoded is not None
    return decoded


@lru_cache(maxsize=4)
def _zip_members(path: str) -> dict[str, str]:
    """Basename -> member name of a skybox zip (members live under <scan>/matterport_skybox_images/)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return {PurePosixPath(name).name: name for name in archive.namelist() if not name.endswith("/")}
    except (zipfile.BadZipFile, OSError) as exc:
        raise DataError(f"skybox zip {path} cannot be read ({exc}); download it again") from None


def _read_zip_members(path: Path, basenames: list[str]) -> list[bytes]:
    members = _zip_members(str(path))
    missing = [name for name in basenames if name not in members]
    if missing:
        raise DataError(f"skybox zip {path} has no member {missing[0]}; is it the zip of this scan?")
    try:
        with zipfile.ZipFile(path) as archive:  # one open per viewpoint: the central directory is parsed once
            return [archive.read(members[name]) for name in basenames]
    except (zipfile.BadZipFile, OSError, EOFError) as exc:  # a CRC error is a BadZipFile
        raise DataError(f"skybox zip {path} cannot be read ({exc}); download it again") from None


def load_strip(source: SkyboxSource, viewpoint: str) -> np.ndarray:
    """The (N, 6N, 3) BGR strip of one viewpoint from its scan's source; any problem raises DataError naming the file."""
    names = [face_name(viewpoint, slot) for slot in range(FACE_COUNT)]
    if source.kind == KIND_ZIP:
        blobs = _read_zip_members(source.path, names)
        labels = [f"{source.path}:{name}" for name in names]
    else:
        strip_path = source.path / strip_name(viewpoint)
        # A folder may mix layouts: the strip when it is there, else the download's six faces.
        if strip_path.exists() or not (source.path / names[0]).exists():
            if not strip_path.exists():
                raise DataError(
                    f"skybox image {strip_path} is missing (nor is there {names[0]} beside it); check --skybox-dir"
                )
            strip = decode_image(_read_file(strip_path), str(strip_path))
            check_strip(strip, f"skybox strip {strip_path}")
            return strip
        labels = [str(source.path / name) for name in names]
        blobs = [_read_file(source.path / name) for name in names]
    faces = [decode_image(data, label) for data, label in zip(blobs, labels, strict=True)]
    return strip_from_faces(faces, f"skyboxes of viewpoint {viewpoint} in {source.path}")


def demo_skybox_dir() -> Path:
    """The procedural skyboxes shipped for the package's demo house (scripts/make_demo_skyboxes.py)."""
    return DEMO_DATA_DIR / "skybox"
