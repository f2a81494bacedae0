"""Render a camera view of a viewpoint's skybox cube exactly as the Matterport3D Simulator does.

Conventions (shared/golden/render/README.md, checked against the compiled simulator's images):
the camera ray of pixel (i, j) is f + a*r + b*u in the connectivity file's world frame (z up,
heading clockwise from +y); the skybox is looked up at v = -R^T * ray, R the upper-left 3x3 of
the viewpoint's pose; faces are picked and filtered as OpenGL does. The strip holds six N x N
faces side by side in slot order 0..5 (up, four walls, down), as `_skybox_small.jpg` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.geometry import (
    ALL_VIEW_COUNT,
    CAMERA_HEIGHT_PX,
    CAMERA_VFOV_RAD,
    CAMERA_WIDTH_PX,
    VIEW_COUNT,
    navgpt_view_angles,
)
from mapgpt_cli.sim.geometry import view_elevation as sim_view_elevation
from mapgpt_cli.sim.geometry import view_heading as sim_view_heading

FACE_COUNT = 6


@dataclass(frozen=True)
class Camera:
    """Output size and vertical field of view of the rendered views."""

    width_px: int = CAMERA_WIDTH_PX
    height_px: int = CAMERA_HEIGHT_PX
    vfov_rad: float = CAMERA_VFOV_RAD

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise DataError(f"view size must be positive, got {self.width_px}x{self.height_px}")
        if not 0.0 < self.vfov_rad < math.pi:
            raise DataError(f"vertical field of view must be between 0 and 180 degrees, got {self.vfov_rad} rad")


def view_angles(view_index: int) -> tuple[float, float]:
    """Heading and elevation (radians) of a view: 0..35 the simulator's discretised sweep, 36..59 NavGPT's 8 directions."""
    if not 0 <= view_index < ALL_VIEW_COUNT:
        raise DataError(f"view index must be 0..{ALL_VIEW_COUNT - 1}, got {view_index}")
    if view_index >= VIEW_COUNT:
        return navgpt_view_angles(view_index)
    return sim_view_heading(view_index), sim_view_elevation(view_index)


def camera_axes(heading_rad: float, elevation_rad: float) -> np.ndarray:
    """Rows forward, right, up of the camera in the world frame (z up, heading clockwise from +y)."""
    sh, ch = math.sin(heading_rad), math.cos(heading_rad)
    se, ce = math.sin(elevation_rad), math.cos(elevation_rad)
    return np.array([[sh * ce, ch * ce, se], [ch, -sh, 0.0], [-se * sh, -se * ch, ce]], dtype=np.float64)


def check_strip(strip: np.ndarray, source: str = "skybox strip") -> None:
    """A strip is (N, 6N, 3) uint8; anything else raises DataError naming the source."""
    if strip.dtype != np.uint8 or strip.ndim != 3 or strip.shape[2] != 3:
        raise DataError(f"{source} must be an 8-bit 3-channel image, got shape {strip.shape} {strip.dtype}")
    height, width = strip.shape[:2]
    if height == 0 or width != FACE_COUNT * height:
        raise DataError(
            f"{source} is {width}x{height}; a skybox strip holds six square faces side by side (width = 6 x height)"
        )


@dataclass(frozen=True)
class Cubemap:
    """A strip's six faces packed for the kernel: (6, N, N) uint32 texels B | G << 8 | R << 16."""

    faces: np.ndarray

    @property
    def face_px(self) -> int:
        return int(self.faces.shape[1])


def pack_cubemap(strip: np.ndarray, source: str = "skybox strip") -> Cubemap:
    """Check a (N, 6N, 3) uint8 strip and pack it once per viewpoint (about 1 ms for N = 512)."""
    check_strip(strip, source)
    from mapgpt_cli.views.kernel import pack_faces  # numba loads on the first render, not on import

    n = strip.shape[0]
    faces = np.empty((FACE_COUNT, n, n), dtype=np.uint32)
    pack_faces(np.ascontiguousarray(strip), faces)
    faces.flags.writeable = False
    return Cubemap(faces)


@lru_cache(maxsize=8)
def camera_plane(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pose-independent offsets along right (per column) and up (per row) of each pixel centre's ray."""
    tan_half_y = math.tan(camera.vfov_rad / 2.0)
    tan_half_x = tan_half_y * camera.width_px / camera.height_px
    columns = np.arange(camera.width_px, dtype=np.float64)
    rows = np.arange(camera.height_px, dtype=np.float64)
    a_cols = (2.0 * (columns + 0.5) / camera.width_px - 1.0) * tan_half_x
    b_rows = (1.0 - 2.0 * (rows + 0.5) / camera.height_px) * tan_half_y
    a_cols.flags.writeable = False
    b_rows.flags.writeable = False
    return a_cols, b_rows


def render_view(
    cube: np.ndarray | Cubemap,
    pose_rotation: np.ndarray,
    heading_rad: float,
    elevation_rad: float,
    width: int = CAMERA_WIDTH_PX,
    height: int = CAMERA_HEIGHT_PX,
    vfov_rad: float = CAMERA_VFOV_RAD,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """One (height, width, 3) uint8 view of a strip or packed `cube` at any heading/elevation, channels as in the strip."""
    cubemap = cube if isinstance(cube, Cubemap) else pack_cubemap(cube)
    camera = Camera(width, height, vfov_rad)
    rotation = np.asarray(pose_rotation, dtype=np.float64)
    if rotation.shape != (3, 3) or not np.isfinite(rotation).all():
        raise DataError(f"pose rotation must be a finite 3x3 matrix, got shape {rotation.shape}")
    if out is None:
        out = np.empty((camera.height_px, camera.width_px, 3), dtype=np.uint8)
    elif out.shape != (camera.height_px, camera.width_px, 3) or out.dtype != np.uint8:
        raise DataError(f"output buffer must be ({height}, {width}, 3) uint8, got {out.shape} {out.dtype}")
    # v = -R^T (f + a r + b u) = (-R^T f) + a (-R^T r) + b (-R^T u): three vectors per view.
    axes_sky = -(camera_axes(heading_rad, elevation_rad) @ rotation)
    a_cols, b_rows = camera_plane(camera)
    from mapgpt_cli.views.kernel import render_into  # numba loads on the first render, not on import

    render_into(cubemap.faces, a_cols, b_rows, axes_sky[0].copy(), axes_sky[1].copy(), axes_sky[2].copy(), out)
    return out


def render_discretized(
    cube: np.ndarray | Cubemap,
    pose_rotation: np.ndarray,
    view_index: int,
    camera: Camera = Camera(),
    out: np.ndarray | None = None,
) -> np.ndarray:
    """View `view_index`: 0..35 of the simulator's discretised sweep, 36..59 NavGPT's (view_angles)."""
    heading, elevation = view_angles(view_index)
    return render_view(
        cube, pose_rotation, heading, elevation, camera.width_px, camera.height_px, camera.vfov_rad, out=out
    )
