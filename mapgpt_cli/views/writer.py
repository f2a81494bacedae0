"""The views folder: `OUT/<scan>/<viewpoint>/<view_index>.<ext>` (what `mapgpt run --images` reads)
and `OUT/views.json` (the settings every image in it was rendered with). Images are written
atomically (temp file + rename), so a killed render never leaves a truncated image behind."""

from __future__ import annotations

import json
import math
import os
import threading
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from mapgpt_cli.errors import ConfigError, DataError

SETTINGS_FILE = "views.json"
FORMATS = ("jpg", "png")
RENDERER = "mattersim-cubemap-1"  # bump when the pixels a setting produces change
TEMP_MARK = ".tmp-"


@dataclass(frozen=True)
class ViewSettings:
    """Everything that decides an image's pixels and bytes; a views folder holds one setting."""

    width_px: int = 640
    height_px: int = 480
    vfov_deg: float = 60.0
    image_format: str = "jpg"
    jpeg_quality: int | None = 95  # None for png
    renderer: str = RENDERER

    def __post_init__(self) -> None:
        if self.image_format not in FORMATS:
            raise ConfigError(f"unknown --format {self.image_format!r}; choose one of {', '.join(FORMATS)}")
        if self.width_px <= 0 or self.height_px <= 0 or self.width_px > 8192 or self.height_px > 8192:
            raise ConfigError(f"--width/--height must be 1..8192 pixels, got {self.width_px}x{self.height_px}")
        if not (math.isfinite(self.vfov_deg) and 0.0 < self.vfov_deg < 180.0):
            raise ConfigError(f"--vfov must be between 0 and 180 degrees, got {self.vfov_deg}")
        if self.image_format == "jpg" and (self.jpeg_quality is None or not 1 <= self.jpeg_quality <= 100):
            raise ConfigError(f"--quality must be 1..100, got {self.jpeg_quality}")

    @property
    def extension(self) -> str:
        return self.image_format

    @property
    def vfov_rad(self) -> float:
        return math.radians(self.vfov_deg)


def view_path(out_dir: Path, scan: str, viewpoint: str, view_index: int, extension: str = "jpg") -> Path:
    return out_dir / scan / viewpoint / f"{view_index}.{extension}"


def prepare_out_dir(out_dir: Path, settings: ViewSettings) -> None:
    """Create OUT and its views.json, or check that an existing one holds the same settings."""
    path = out_dir / SETTINGS_FILE
    wanted = asdict(settings)
    if path.exists():
        try:
            found = json.loads(path.read_text(encoding="utf-8")).get("settings", {})
        except (OSError, ValueError, AttributeError) as exc:
            raise DataError(f"{path} is unreadable ({exc}); delete it or choose another --out") from None
        differ = [f"{k} {found.get(k)!r} -> {v!r}" for k, v in wanted.items() if found.get(k) != v]
        if differ:
            raise ConfigError(
                f"{out_dir} holds views rendered with other settings ({'; '.join(differ)}); choose another --out"
            )
        return
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out_dir}: {exc.strerror or exc}") from None
    write_atomic(path, (json.dumps({"settings": wanted}, indent=2) + "\n").encode("utf-8"))


def encode_view(image: np.ndarray, settings: ViewSettings) -> bytes:
    """JPEG (libjpeg-turbo through OpenCV) or PNG bytes of a BGR view."""
    if settings.image_format == "jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, int(settings.jpeg_quality or 95)]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, encoded = cv2.imencode(f".{settings.extension}", image, params)
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit BGR array
        raise DataError("OpenCV could not encode a view")
    return encoded.tobytes()


def write_atomic(path: Path, data: bytes) -> None:
    """Write to a temp name in the same folder, then rename: readers see the whole file or none."""
    temp = path.with_name(f".{path.name}{TEMP_MARK}{os.getpid()}-{threading.get_ident()}")
    try:
        with open(temp, "wb") as handle:
            handle.write(data)
        os.replace(temp, path)
    except OSError as exc:
        temp.unlink(missing_ok=True)
        raise DataError(f"cannot write {path}: {exc.strerror or exc}") from None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(folder: Path) -> None:
    """Delete temp files left by a killed render (their writer process is gone)."""
    for temp in folder.glob(f".*{TEMP_MARK}*"):
        pid_text = temp.name.rsplit(TEMP_MARK, 1)[1].split("-", 1)[0]
        if pid_text.isdigit() and (int(pid_text) == os.getpid() or _pid_alive(int(pid_text))):
            continue
        temp.unlink(missing_ok=True)
