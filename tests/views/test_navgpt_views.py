"""NavGPT's 24 views: their numbering and angles, `--views navgpt` in render and caption, and their coverage."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mapgpt_cli.data.captions import is_caption_key
from mapgpt_cli.errors import DataError
from mapgpt_cli.sim.geometry import navgpt_view_angles, navgpt_view_index
from mapgpt_cli.views.coverage import direction_coverage
from mapgpt_cli.views.render import Camera, pack_cubemap, render_discretized, render_view, view_angles
from mapgpt_cli.views.select import NAVGPT_VIEWS, select_views


def test_navgpt_views_are_8_directions_at_3_elevations_after_the_36() -> None:
    assert NAVGPT_VIEWS == tuple(range(36, 60))
    angles = {view_angles(ix) for ix in NAVGPT_VIEWS}
    expected = {(d * math.pi / 4, (row - 1) * math.pi / 6) for d in range(8) for row in range(3)}
    assert len(angles) == 24 and all(any(math.isclose(a[0], e[0]) and a[1] == e[1] for e in expected) for a in angles)
    assert navgpt_view_index(0, 1) == 44 and navgpt_view_angles(44) == (0.0, 0.0)  # heading 0 at the horizon
    assert navgpt_view_angles(navgpt_view_index(2, 2)) == pytest.approx((math.pi / 2, math.pi / 6))
    assert is_caption_key("demo_house_abc_59") and not is_caption_key("demo_house_abc_60")
    with pytest.raises(DataError, match="0..59"):
        view_angles(60)


def test_a_navgpt_view_renders_at_its_heading_and_elevation() -> None:
    rng = np.random.default_rng(0)
    strip = rng.integers(0, 256, size=(16, 96, 3), dtype=np.uint8)
    cube, rotation, camera = pack_cubemap(strip), np.eye(3), Camera(32, 24)
    ix = navgpt_view_index(3, 0)  # Rear Right, looking down
    got = render_discretized(cube, rotation, ix, camera)
    heading, elevation = 3 * math.pi / 4, -math.pi / 6
    assert np.array_equal(got, render_view(cube, rotation, heading, elevation, 32, 24, camera.vfov_rad))
    # Not one of the simulator's 36: 135 degrees lies between its 120 and 150.
    assert not np.array_equal(got, render_discretized(cube, rotation, 3, camera))


def test_views_navgpt_selects_24_views_per_viewpoint_and_renders_them(tmp_path: Path) -> None:
    from mapgpt_cli.data.paths import DEMO_DATA_DIR
    from tests.support.cli import run_mapgpt

    chosen = select_views(DEMO_DATA_DIR, ["demo_house"], "navgpt")
    assert chosen and all(v.view_indices == NAVGPT_VIEWS for v in chosen)
    out = tmp_path / "views"
    vp = chosen[0].viewpoint
    result = run_mapgpt(
        "views", "render", "--split", "demo", "--views", "navgpt", "--viewpoints", vp, "--out", out,
        "--width", "40", "--height", "30", "--jobs", "1",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert sorted(int(p.stem) for p in (out / "demo_house" / vp).glob("*.jpg")) == list(NAVGPT_VIEWS)


def test_direction_coverage_counts_8_directions_per_viewpoint() -> None:
    from mapgpt_cli.data.paths import DEMO_DATA_DIR
    from mapgpt_cli.sim.scan import load_scan

    vps = load_scan(DEMO_DATA_DIR, "demo_house").viewpoints
    first = vps[0]
    # One NavGPT view of direction 0, one horizon view (heading 90: direction 2) of the same viewpoint.
    keys = {f"demo_house_{first}_{navgpt_view_index(0, 2)}", f"demo_house_{first}_15"}
    coverage = direction_coverage(DEMO_DATA_DIR, ["demo_house"], keys)
    assert (coverage.views, coverage.covered) == (8 * len(vps), 2)
