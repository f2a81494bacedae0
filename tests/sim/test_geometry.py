"""Angles of the simulator: discretisation edge cases, the 36 views, FOV test, direction phrases."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from mapgpt_cli.sim.geometry import (
    ANGLE_TOLERANCE_RAD,
    COS_HALF_HFOV,
    HEADING_INCREMENT_RAD,
    VIEW_COUNT,
    camera_horizon_dirs,
    continuous_pose,
    direction_phrase,
    discretize_elevation,
    discretize_heading,
    discretized_pose,
    edge_geometry,
    lround,
    normalize_heading,
    relative_headings,
    turned_pose,
    view_elevation,
    view_heading,
)

STEP = math.pi / 6


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (0.5, 1),
        (1.5, 2),
        (2.5, 3),
        (-0.5, -1),
        (-2.5, -3),
        (0.49999999999999994, 0),
        (2.4999999999999996, 2),
        (0.0, 0),
        (-0.0, 0),
    ],
)
def test_lround_rounds_halves_away_from_zero(value: float, expected: int) -> None:
    assert lround(value) == expected


def test_normalize_heading_follows_fmod_then_add_two_pi() -> None:
    assert normalize_heading(2 * math.pi) == 0.0
    assert normalize_heading(-math.pi) == math.pi
    assert normalize_heading(6.8067840827778845) == 0.5235987755982983  # fmod result, not 7*pi/6 - 2*pi rounded
    assert math.copysign(1.0, normalize_heading(-0.0)) == -1.0  # the simulator keeps -0.0 in continuous mode
    assert 0.0 <= normalize_heading(-1e-12) < 2 * math.pi


@pytest.mark.parametrize(
    ("heading", "elevation", "expected_heading", "expected_elevation", "expected_view"),
    [
        (0.0, 0.0, 0.0, 0.0, 12),
        (-0.0, -0.0, 0.0, 0.0, 12),
        (2 * math.pi, 0.95, 0.0, STEP, 24),  # a full turn is heading 0; elevation limits are ignored
        (2 * math.pi - 1e-12, -0.95, 0.0, -STEP, 0),  # lround gives 12 steps, which wraps to 0
        (math.pi / 12, math.pi / 12, STEP, 0.0, 13),  # half a heading step rounds up; pi/12 elevation is not > pi/12
        (-math.pi / 12 - 1e-12, -math.pi / 12 - 1e-12, 11 * HEADING_INCREMENT_RAD, -STEP, 11),
        (-STEP, 0.0, 11 * HEADING_INCREMENT_RAD, 0.0, 23),
        (18.94955592153876, 1.5707963257948965, 0.0, STEP, 24),
        (-math.pi, math.pi / 2, 6 * HEADING_INCREMENT_RAD, STEP, 30),
    ],
)
def test_discretized_pose(
    heading: float, elevation: float, expected_heading: float, expected_elevation: float, expected_view: int
) -> None:
    pose = discretized_pose(heading, elevation)
    assert (pose.heading_rad, pose.elevation_rad, pose.view_index) == (
        expected_heading,
        expected_elevation,
        expected_view,
    )
    assert discretize_heading(heading) == expected_heading
    assert discretize_elevation(elevation) == expected_elevation


def test_discretized_headings_are_exact_multiples_of_the_increment() -> None:
    # MapGPT's absolute headings are state.heading values: step * (2pi / 12) in float64, bit for bit.
    for step in range(12):
        assert discretize_heading(step * STEP + 0.1) == float(step) * (math.pi * 2.0 / 12)
    assert discretize_heading(3 * STEP) == math.pi / 2  # the value direction phrases compare against


def test_continuous_pose_wraps_heading_and_clamps_elevation() -> None:
    assert continuous_pose(18.94955592153876, 0.95) == continuous_pose(math.fmod(18.94955592153876, 2 * math.pi), 0.94)
    pose = continuous_pose(-0.0, -0.0)
    assert pose.view_index == 0 and math.copysign(1.0, pose.heading_rad) == -1.0
    assert continuous_pose(1.0, -2.0).elevation_rad == -0.94


def test_the_36_views() -> None:
    headings = [view_heading(v) for v in range(VIEW_COUNT)]
    elevations = [view_elevation(v) for v in range(VIEW_COUNT)]
    assert headings[:12] == headings[12:24] == headings[24:]
    assert headings[3] == math.pi / 2 and headings[6] == math.pi
    assert set(elevations[:12]) == {-STEP} and set(elevations[12:24]) == {0.0} and set(elevations[24:]) == {STEP}
    for v in range(VIEW_COUNT):
        assert discretized_pose(headings[v], elevations[v]).view_index == v


def test_turned_pose_uses_only_the_sign_in_discretized_mode() -> None:
    start = discretized_pose(0.0, 0.0)
    assert turned_pose(start, 0.001, 5.0).view_index == 25
    assert turned_pose(start, -3.0, -0.2).view_index == 11
    assert turned_pose(start, 0.0, 0.0) == start
    top = discretized_pose(0.0, STEP)
    assert turned_pose(top, 0.0, 1.0).elevation_rad == STEP  # no fourth row: snapping keeps +pi/6
    # Continuous mode turns by the given amounts, then clamps.
    cont = turned_pose(continuous_pose(0.5, 0.9), 0.25, 0.25, discretized=False)
    assert (cont.heading_rad, cont.elevation_rad, cont.view_index) == (0.75, 0.94, 0)


def test_fov_half_angle_is_40_degrees_from_the_vertical_fov() -> None:
    assert COS_HALF_HFOV == pytest.approx(math.cos(math.radians(40)), abs=1e-15)


def _geometry(targets: list[tuple[float, float, float]]):
    origins = np.zeros((len(targets), 3), dtype=np.float32)
    return edge_geometry(origins, np.array(targets, dtype=np.float32))


def test_relative_heading_is_clockwise_and_fov_is_40_degrees_either_side() -> None:
    def at(deg: float, r: float = 2.0) -> tuple[float, float, float]:
        return (r * math.sin(math.radians(deg)), r * math.cos(math.radians(deg)), 0.0)

    geom = _geometry([at(0), at(90), at(39.9), at(40.1), at(-39.9), at(180)])
    visible, rel = relative_headings(geom, *camera_horizon_dirs([0.0, math.pi / 2]))
    assert visible[0].tolist() == [True, False, True, False, True, False]
    assert rel[0, 1] == pytest.approx(math.pi / 2, abs=1e-6)  # +x is to the right of +y
    assert rel[0, 4] == pytest.approx(math.radians(-39.9), abs=1e-6)
    assert abs(rel[0, 5]) == pytest.approx(math.pi, abs=1e-6)
    assert visible[1, 1] and rel[1, 1] == pytest.approx(0.0, abs=1e-6)
    assert rel.dtype == np.float64 and np.all(rel.astype(np.float32) == rel)  # float32 results, as atan2f gives


def test_elevation_and_distance_use_the_camera_positions() -> None:
    geom = _geometry([(0.0, 3.0, 4.0), (0.0, 0.0, 2.0)])
    assert geom.distance.dtype == np.float32 and geom.distance[0] == np.float32(5.0)
    assert geom.base_elevation_rad[0] == math.atan2(4.0, 3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a target straight above must not warn...
        visible, _ = relative_headings(geom, *camera_horizon_dirs([h * STEP for h in range(12)]))
    assert not visible[:, 1].any()  # ...and is in no view's field of view


@pytest.mark.parametrize(
    ("view_heading_rad", "agent_heading_rad", "elevation", "phrase"),
    [
        (0.0, 0.0, 0.0, "go forward to"),
        (STEP, 0.0, 0.0, "turn right to"),
        (math.pi / 2, 0.0, 0.0, "turn right to"),  # pi/2 itself is still a right turn
        (4 * STEP, 0.0, 0.0, "turn around to"),
        (math.pi, 0.0, 0.0, "turn around to"),
        (9 * HEADING_INCREMENT_RAD, 0.0, 0.0, "turn left to"),  # 3pi/2 counts as the other side
        (11 * HEADING_INCREMENT_RAD, 0.0, 0.0, "turn left to"),
        (0.0, 11 * HEADING_INCREMENT_RAD, 0.0, "turn right to"),
        (0.0, 9 * HEADING_INCREMENT_RAD, 0.0, "turn right to"),
        (0.0, 6 * HEADING_INCREMENT_RAD, 0.0, "turn around to"),
        (0.0, 3 * HEADING_INCREMENT_RAD, 0.0, "turn left to"),
        (2 * STEP, 2 * STEP, STEP, "go up to"),
        (0.0, math.pi, -STEP, "go down to"),
    ],
)
def test_direction_phrase_follows_mapgpt(
    view_heading_rad: float, agent_heading_rad: float, elevation: float, phrase: str
) -> None:
    assert direction_phrase(view_heading_rad, agent_heading_rad, elevation) == phrase


def _turned_right(times: int) -> float:
    heading = 0.0
    for _ in range(times):  # headings accumulated by repeated 30-degree turns carry float noise
        heading = (heading + STEP) % (2 * math.pi)
    return heading


def test_direction_phrase_compares_without_tolerance_as_mapgpt() -> None:
    # get_action_concept takes the raw difference: 10*pi/6 - pi/6 lies one ulp below 3pi/2, so
    # this exact 90-degree turn reads "turn around" in the paper's prompts, and so it does here.
    step1, step10 = 1 * HEADING_INCREMENT_RAD, 10 * HEADING_INCREMENT_RAD
    assert 0 < 3 * math.pi / 2 - (step10 - step1) < 1e-15
    assert direction_phrase(step10, step1, 0.0) == "turn around to"
    assert direction_phrase(step1, step10, 0.0) == "turn around to"
    assert direction_phrase(_turned_right(15), 0.0, 0.0) == "turn around to"  # noise is not forgiven
    assert direction_phrase(0.0, _turned_right(12), 0.0) == "turn left to"  # -tiny is a left turn
    assert direction_phrase(0.0, 0.0, 1e-12) == "go up to"


def test_direction_phrase_with_a_tolerance_reads_geometrically() -> None:
    tol = ANGLE_TOLERANCE_RAD
    step1, step10 = 1 * HEADING_INCREMENT_RAD, 10 * HEADING_INCREMENT_RAD
    assert direction_phrase(step10, step1, 0.0, tolerance_rad=tol) == "turn left to"
    assert direction_phrase(step1, step10, 0.0, tolerance_rad=tol) == "turn right to"
    noisy_right, noisy_zero = _turned_right(15), _turned_right(12)
    assert noisy_right != math.pi / 2 and noisy_zero != 0.0
    assert direction_phrase(noisy_right, 0.0, 0.0, tolerance_rad=tol) == "turn right to"
    assert direction_phrase(0.0, noisy_zero, 0.0, tolerance_rad=tol) == "go forward to"
    assert direction_phrase(_turned_right(6), 0.0, 0.0, tolerance_rad=tol) == "turn around to"
    assert direction_phrase(9 * HEADING_INCREMENT_RAD + 1e-12, 0.0, 0.0, tolerance_rad=tol) == "turn left to"
    assert direction_phrase(0.0, 9 * HEADING_INCREMENT_RAD + 1e-12, 0.0, tolerance_rad=tol) == "turn right to"
