"""Angles of the Matterport3D Simulator: headings, elevations, the 36 views, relative bearings.

Conventions (those of the compiled simulator, checked against the golden references):
heading 0 looks along +y and grows clockwise toward +x; elevation 0 is the horizon. Poses are
float32 and relative bearings are computed in float32 in the C++ code's operation order, so
rel_distance and rel_elevation come out bit-exact and rel_heading within one float32 ulp (the
simulator calls glibc's atan2f, which is not correctly rounded; we round libm's double atan2 to
float32, the correctly rounded atan2f, whatever the libc). Discretisation is float64, as there.
Transcendental functions come from `math` (libm), never numpy's SIMD kernels, whose last bits
differ from libm and vary with the CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HEADING_COUNT = 12  # discretised heading steps per turn
ELEVATION_COUNT = 3  # rows of views: 0 looks down, 1 at the horizon, 2 up
VIEW_COUNT = HEADING_COUNT * ELEVATION_COUNT
HEADING_INCREMENT_RAD = math.pi * 2.0 / HEADING_COUNT  # spelled as the simulator computes it
ELEVATION_INCREMENT_RAD = math.pi / 6.0
TWO_PI = math.pi * 2.0

# Camera of the golden runs (and of MapGPT / DUET): 640x480 px, vertical FOV 60 degrees.
CAMERA_WIDTH_PX = 640
CAMERA_HEIGHT_PX = 480
CAMERA_VFOV_RAD = math.radians(60)
# The simulator's visibility test uses vfov * W / H / 2 (40 degrees here), not the pinhole hfov.
COS_HALF_HFOV = math.cos(CAMERA_VFOV_RAD * CAMERA_WIDTH_PX / CAMERA_HEIGHT_PX / 2.0)

# Continuous-mode elevation limits (the simulator's defaults).
MIN_ELEVATION_RAD = -0.94
MAX_ELEVATION_RAD = 0.94

# A tolerance for comparing headings built from float sums (direction_phrase's geometric reading).
ANGLE_TOLERANCE_RAD = 1e-6


@dataclass(frozen=True)
class Pose:
    """A camera orientation as the simulator stores it after normalisation."""

    heading_rad: float
    elevation_rad: float
    view_index: int  # 0..35 in discretised mode, always 0 in continuous mode


def lround(value: float) -> int:
    """C's lround: nearest integer, halves away from zero (Python's round() is half-to-even)."""
    magnitude = abs(value)
    whole = math.floor(magnitude)
    # magnitude - whole is exact for doubles, so the half test has no rounding error.
    rounded = whole + 1 if magnitude - whole >= 0.5 else whole
    return int(math.copysign(rounded, value)) if rounded else 0


def normalize_heading(heading_rad: float) -> float:
    """Heading wrapped into [0, 2pi) the simulator's way (fmod, then add 2pi while negative)."""
    heading = math.fmod(heading_rad, TWO_PI)
    while heading < 0.0:
        heading += TWO_PI
    return heading  # -0.0 stays -0.0, as in the simulator


def heading_step(heading_rad: float) -> int:
    """Index 0..11 of the discretised heading nearest to a heading (any real number)."""
    step = lround(normalize_heading(heading_rad) / HEADING_INCREMENT_RAD)
    return 0 if step == HEADING_COUNT else step


def elevation_row(elevation_rad: float) -> int:
    """Row of views for an elevation: 0 below -pi/12, 2 above +pi/12 (strict), else 1."""
    if elevation_rad < -ELEVATION_INCREMENT_RAD / 2.0:
        return 0
    if elevation_rad > ELEVATION_INCREMENT_RAD / 2.0:
        return 2
    return 1


def discretize_heading(heading_rad: float) -> float:
    """The discretised heading the simulator snaps a heading to: a multiple of pi/6 in [0, 2pi)."""
    return float(heading_step(heading_rad)) * HEADING_INCREMENT_RAD


def discretize_elevation(elevation_rad: float) -> float:
    """The discretised elevation the simulator snaps an elevation to: -pi/6, 0 or +pi/6."""
    return (elevation_row(elevation_rad) - 1) * ELEVATION_INCREMENT_RAD


def view_index(step: int, row: int) -> int:
    return step + HEADING_COUNT * row


def view_heading(index: int) -> float:
    """Absolute heading of one of the 36 views (a multiple of pi/6)."""
    return float(index % HEADING_COUNT) * HEADING_INCREMENT_RAD


def view_elevation(index: int) -> float:
    """Absolute elevation of one of the 36 views: -pi/6, 0 or +pi/6."""
    return (index // HEADING_COUNT - 1) * ELEVATION_INCREMENT_RAD


# NavGPT's views: 8 directions 45 degrees apart (heading 0 first, clockwise) seen from the same
# three elevations as the 36 views (-30, 0, +30 degrees). They are numbered after those 36, row
# by row as the simulator numbers its own (36..43 look down, 44..51 at the horizon, 52..59 up),
# so a rendered image and its caption key keep the one `<ix>` scheme.
NAVGPT_DIRECTION_COUNT = 8
NAVGPT_VIEW_BASE = VIEW_COUNT
NAVGPT_VIEW_COUNT = NAVGPT_DIRECTION_COUNT * ELEVATION_COUNT
ALL_VIEW_COUNT = NAVGPT_VIEW_BASE + NAVGPT_VIEW_COUNT


def navgpt_view_index(direction: int, row: int) -> int:
    """The index of NavGPT's view of `direction` (0..7, 0 = heading 0) at elevation `row` (0 down .. 2 up)."""
    return NAVGPT_VIEW_BASE + row * NAVGPT_DIRECTION_COUNT + direction


def navgpt_view_angles(index: int) -> tuple[float, float]:
    """Heading and elevation (radians) of NavGPT view `index` (36..59)."""
    offset = index - NAVGPT_VIEW_BASE
    direction, row = offset % NAVGPT_DIRECTION_COUNT, offset // NAVGPT_DIRECTION_COUNT
    return direction * (TWO_PI / NAVGPT_DIRECTION_COUNT), (row - 1) * ELEVATION_INCREMENT_RAD


def discretized_pose(heading_rad: float, elevation_rad: float) -> Pose:
    """The simulator's setHeadingElevation in discretised mode (elevation limits ignored)."""
    step, row = heading_step(heading_rad), elevation_row(elevation_rad)
    return Pose(discretize_heading(heading_rad), discretize_elevation(elevation_rad), view_index(step, row))


def continuous_pose(heading_rad: float, elevation_rad: float) -> Pose:
    """The simulator's setHeadingElevation in continuous mode: wrap heading, clamp elevation."""
    elevation = max(min(elevation_rad, MAX_ELEVATION_RAD), MIN_ELEVATION_RAD)
    return Pose(normalize_heading(heading_rad), elevation, 0)


def set_pose(heading_rad: float, elevation_rad: float, discretized: bool = True) -> Pose:
    return discretized_pose(heading_rad, elevation_rad) if discretized else continuous_pose(heading_rad, elevation_rad)


def turned_pose(pose: Pose, heading_delta: float, elevation_delta: float, discretized: bool = True) -> Pose:
    """The rotation part of makeAction: discretised mode uses only the signs of the deltas."""
    if discretized:
        heading_delta = math.copysign(HEADING_INCREMENT_RAD, heading_delta) if heading_delta != 0.0 else 0.0
        elevation_delta = math.copysign(ELEVATION_INCREMENT_RAD, elevation_delta) if elevation_delta != 0.0 else 0.0
    return set_pose(pose.heading_rad + heading_delta, pose.elevation_rad + elevation_delta, discretized)


def camera_horizon_dirs(headings_rad: np.ndarray | list[float]) -> tuple[np.ndarray, np.ndarray]:
    """float32 (x, y) of the horizontal viewing direction for each heading, as the simulator builds it."""
    adjusted = [math.pi / 2.0 - float(h) for h in np.atleast_1d(np.asarray(headings_rad, dtype=np.float64))]
    cos_x = np.array([math.cos(a) for a in adjusted], dtype=np.float64).astype(np.float32)
    sin_y = np.array([math.sin(a) for a in adjusted], dtype=np.float64).astype(np.float32)
    return cos_x, sin_y


# The 12 discretised headings' directions never change: compute them once.
VIEW_HEADINGS_RAD = np.array([float(s) * HEADING_INCREMENT_RAD for s in range(HEADING_COUNT)])
VIEW_DIR_X, VIEW_DIR_Y = camera_horizon_dirs(VIEW_HEADINGS_RAD)


@dataclass(frozen=True)
class EdgeGeometry:
    """Heading-independent float32 geometry of directed edges (origin -> target)."""

    dx: np.ndarray  # float32 target - origin
    dy: np.ndarray
    distance: np.ndarray  # float32 |target - origin|, the simulator's rel_distance
    base_elevation_rad: np.ndarray  # float64 atan2(dz, |dxy|), before subtracting the camera elevation
    unit_x: np.ndarray  # float32 normalised xy direction (NaN when the target is straight above)
    unit_y: np.ndarray


def edge_geometry(origins_f32: np.ndarray, targets_f32: np.ndarray) -> EdgeGeometry:
    """Per edge, what the simulator derives from the two float32 camera positions."""
    delta = np.asarray(targets_f32, dtype=np.float32) - np.asarray(origins_f32, dtype=np.float32)
    dx, dy, dz = delta[:, 0], delta[:, 1], delta[:, 2]
    xy_sq = dx * dx + dy * dy  # glm::dot sums x, y, then z, each step rounded to float32
    distance = np.sqrt(xy_sq + dz * dz)
    xy_len = np.sqrt(xy_sq)
    base_elevation = np.array(
        [math.atan2(float(z), float(r)) for z, r in zip(dz, xy_len, strict=False)], dtype=np.float64
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_len = np.float32(1.0) / xy_len  # glm::normalize = v * (1 / sqrt(dot(v, v)))
        unit_x, unit_y = dx * inv_len, dy * inv_len
    return EdgeGeometry(dx, dy, distance, base_elevation, unit_x, unit_y)


def relative_headings(geom: EdgeGeometry, dir_x: np.ndarray, dir_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visible, rel_heading_rad) arrays of shape (headings, edges) for float32 camera directions.

    visible: the xy angle between the view direction and the target is within half the FOV.
    rel_heading: atan2(cross, dot) of float32 operands, rounded to float32 like atan2f.
    """
    cx, cy = dir_x[:, None], dir_y[:, None]
    with np.errstate(invalid="ignore"):
        cos_angle = geom.unit_x[None, :] * cx + geom.unit_y[None, :] * cy
        visible = cos_angle.astype(np.float64) >= COS_HALF_HFOV  # NaN (straight above) is never visible
    cross = geom.dx[None, :] * cy - geom.dy[None, :] * cx
    dot = geom.dx[None, :] * cx + geom.dy[None, :] * cy
    # libm's double atan2 rounded to float32 is the correctly rounded atan2f: within 1 ulp of the
    # simulator's glibc atan2f, and the same on every platform (numpy's SIMD atan2 is not).
    angles = np.fromiter(map(math.atan2, cross.ravel().tolist(), dot.ravel().tolist()), np.float64, cross.size)
    rel_heading = angles.astype(np.float32).astype(np.float64).reshape(cross.shape)
    return visible, rel_heading


def angular_distance(rel_heading_rad: np.ndarray, rel_elevation_rad: np.ndarray) -> np.ndarray:
    """The simulator's sort key and MapGPT's candidate 'distance': sqrt(dh^2 + de^2)."""
    distance: np.ndarray = np.sqrt(rel_heading_rad * rel_heading_rad + rel_elevation_rad * rel_elevation_rad)
    return distance


def direction_phrase(
    view_heading_rad: float, agent_heading_rad: float, view_elevation_rad: float, *, tolerance_rad: float = 0.0
) -> str:
    """MapGPT's action concept for a view, e.g. 'turn left to' (with the trailing ' to').

    By default bit for bit MapGPT's `get_action_concept`: the unwrapped difference of the
    simulator's doubles against +-pi/2 and +-3pi/2 with no tolerance, so a few exact 90-degree
    turns (agent at heading step 1, view at step 10, or the reverse) read 'turn around', because
    10 * pi/6 - pi/6 is one ulp below 3pi/2. `tolerance_rad` > 0 (e.g. ANGLE_TOLERANCE_RAD) widens
    every boundary by that much instead: the geometric reading, which differs from the paper's prompts.
    """
    tol = tolerance_rad
    if view_elevation_rad > tol:
        concept = "go up"
    elif view_elevation_rad < -tol:
        concept = "go down"
    else:
        rel = view_heading_rad - agent_heading_rad  # unwrapped, in (-2pi, 2pi), as MapGPT compares it
        half, three_halves = math.pi / 2, math.pi * 3 / 2  # spelled as MapGPT computes them
        if abs(rel) <= tol:
            concept = "go forward"
        elif rel > 0:
            # (0, pi/2] right, (pi/2, 3pi/2) around, [3pi/2, 2pi) the other side: left.
            concept = "turn right" if rel <= half + tol else "turn around" if rel < three_halves - tol else "turn left"
        else:
            concept = (
                "turn left" if rel >= -half - tol else "turn around" if rel > -three_halves + tol else "turn right"
            )
    return f"{concept} to"
