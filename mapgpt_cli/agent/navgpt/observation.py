"""NavGPT's observation text, built as the official formatting functions build it.

The official agent (nav_src/agent.py) describes a viewpoint as 8 directions (Front, Front Right,
..., Front Left), each 45 degrees wide, with the range of each relative to the agent's heading,
the scene description of that direction, the objects within 3 m (relative heading and distance)
and the navigable viewpoints seen in that direction. The direction bins are absolute: bin k spans
headings 45k - 22.5 to 45k + 22.5 degrees. Angles are degrees, headings clockwise from +y.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

DIRECTIONS = ("Front", "Front Right", "Right", "Rear Right", "Rear", "Rear Left", "Left", "Front Left")
DIRECTION_COUNT = len(DIRECTIONS)
DIRECTION_WIDTH_DEG = 45.0


@dataclass(frozen=True)
class NavCandidate:
    """A navigable viewpoint seen from here: absolute heading and elevation (degrees), distance (m)."""

    heading_deg: float  # not wrapped: the chosen view's heading plus the offset within it
    elevation_deg: float
    distance_m: float


@dataclass(frozen=True)
class SeenObject:
    """An object near the viewpoint: absolute heading (degrees) and distance (None: not known)."""

    heading_deg: float
    distance_m: float | None = None


@dataclass(frozen=True)
class Percept:
    """What perception gives NavGPT at one viewpoint, by absolute direction bin (0 = heading 0)."""

    directions: tuple[str, ...]  # 8 scene descriptions
    objects: tuple[Mapping[str, SeenObject], ...]  # 8 maps of object name -> where it is
    summary: str  # one-line scene summary, for the history


def normalize_angle(angle: float) -> float:
    """Into (-180, 180], by whole turns (the official loop)."""
    while angle > 180:
        angle -= 360
    while angle <= -180:
        angle += 360
    return angle


def left_right(angle: float) -> str:
    """-30.5 -> 'left 30.50', 12 -> 'right 12.00'."""
    return f"left {-angle:.2f}" if angle < 0 else f"right {angle:.2f}"


def heading_bin(heading_deg: float) -> int:
    """The official bin of a heading: int((h - 22.5) // 45) + 1; outside 0..7 for h < -22.5 or h >= 337.5."""
    return int((heading_deg - DIRECTION_WIDTH_DEG / 2) // DIRECTION_WIDTH_DEG) + 1


def object_bin(heading_deg: float) -> int:
    """The direction bin of a heading wrapped into 0..7 (objects; candidates with wrap_headings)."""
    return heading_bin(heading_deg % 360.0) % DIRECTION_COUNT


def direction_text(
    heading_deg: float,
    percept: Percept,
    candidates: Mapping[str, NavCandidate],
    *,
    use_navigable: bool = False,
    wrap_headings: bool = False,
) -> str:
    """The 8 directions relative to `heading_deg` (official `modify_heading_angles`).

    Without `use_navigable` each direction lists its navigable viewpoints (relative heading and
    distance); a candidate whose bin falls outside 0..7 is listed nowhere, as in the official code,
    unless `wrap_headings`.
    """
    first = heading_bin(heading_deg)
    order = [(i + first) % DIRECTION_COUNT for i in range(DIRECTION_COUNT)]
    by_bin: dict[int, dict[str, str]] = {}
    if not use_navigable:
        for viewpoint, cand in candidates.items():
            vp_bin = object_bin(cand.heading_deg) if wrap_headings else heading_bin(cand.heading_deg)
            where = left_right(normalize_angle(cand.heading_deg - heading_deg))
            by_bin.setdefault(vp_bin, {})[viewpoint] = where + f", {cand.distance_m:.2f}m"
    lines = []
    for name, index in zip(DIRECTIONS, order, strict=True):
        low = normalize_angle(index * DIRECTION_WIDTH_DEG - 22.5 - heading_deg)
        high = normalize_angle(index * DIRECTION_WIDTH_DEG + 22.5 - heading_deg)
        text = f"{name}, range ({left_right(low)} to {left_right(high)}): \n'{percept.directions[index]}'"
        objects = percept.objects[index]
        if objects:
            shown = {obj: _object_place(seen, heading_deg) for obj, seen in objects.items()}
            text += f"\n{name} Objects in 3m: {shown}"
        else:
            text += f"\n{name} Objects in 3m: None"
        listed = by_bin.get(index)
        text += f"\n{name} Navigable Viewpoints:{listed}" if listed else f"\n{name} Navigable Viewpoints: None"
        lines.append(text)
    return "\n".join(lines)


def _object_place(seen: SeenObject, heading_deg: float) -> str:
    where = left_right(normalize_angle(seen.heading_deg - heading_deg))
    # Annotations give no distance: the official "heading, d.ddm" loses its second half.
    return where if seen.distance_m is None else f"{where}, {seen.distance_m:.2f}m"


def navigable_text(
    heading_deg: float, elevation_deg: float, candidates: Mapping[str, NavCandidate], *, relative: bool = True
) -> str:
    """The navigable viewpoints block (official `get_navigable_str`); relative angles are not wrapped."""
    out = ""
    for viewpoint, cand in candidates.items():
        heading, elevation = cand.heading_deg, cand.elevation_deg
        if relative:
            heading, elevation = heading - heading_deg, elevation - elevation_deg
        out += f"'{viewpoint}':\nheading: {heading:.2f}, elevation: {elevation:.2f}, distance: {cand.distance_m:.2f}\n"
    return out


def orientation_text(heading_deg: float, elevation_deg: float) -> str:
    """The absolute-angle setting's orientation line."""
    return f"\nheading: {heading_deg:.2f}, elevation: {elevation_deg:.2f}"


def observation_block(
    heading_deg: float,
    elevation_deg: float,
    percept: Percept,
    candidates: Mapping[str, NavCandidate],
    *,
    use_relative_angle: bool,
    use_navigable: bool,
    wrap_headings: bool = False,
) -> tuple[str, str]:
    """(feature, navigable) as the official tools compute them before wording their reply."""
    if use_relative_angle:
        feature = direction_text(
            heading_deg, percept, candidates, use_navigable=use_navigable, wrap_headings=wrap_headings
        )
    else:
        # Without relative angles the official feature is the raw direction list.
        feature = str(list(percept.directions))
    # The official block takes relative angles exactly when the directions do.
    navigable = (
        navigable_text(heading_deg, elevation_deg, candidates, relative=use_relative_angle) if use_navigable else ""
    )
    return feature, navigable


def view_block(
    feature: str, navigable: str, heading_deg: float, elevation_deg: float, *, relative: bool, listed: bool
) -> str:
    """The 'Current Viewpoint' block the official tools return (initial and back-trace shape)."""
    head = "" if relative else f"\n\tCurrent Orientation:\n{orientation_text(heading_deg, elevation_deg)}"
    tail = f"\n\tNavigable Viewpoints:\n{navigable}" if listed else ""
    return f"{head}\n\tCurrent Viewpoint:\n{feature}{tail}"


def candidate_ids(candidates: Mapping[str, NavCandidate]) -> str:
    """The candidates' IDs as the official message prints them (a Python list)."""
    return str(list(candidates))


def degrees(rad: float) -> float:
    """Radians to degrees (numpy's rad2deg, as the official code converts)."""
    return rad * (180.0 / math.pi)


def join_scenes(scenes: Sequence[str]) -> str:
    """Several views' scene descriptions as one direction's text."""
    return " ".join(s.strip() for s in scenes if s.strip())
