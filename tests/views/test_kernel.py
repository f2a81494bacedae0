"""The compiled two-pass kernel against a plain numpy statement of the same lookup (render/README.md steps 1-6
with llvmpipe's 1/256 weights), on small random strips where every clamp and face is exercised."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapgpt_cli.errors import DataError
from mapgpt_cli.views.render import Camera, Cubemap, camera_axes, camera_plane, pack_cubemap, render_view


def reference_view(
    strip: np.ndarray, rotation: np.ndarray, heading: float, elevation: float, width: int, height: int, vfov: float
) -> np.ndarray:
    """Per-pixel mapping in numpy float64, texel weights rounded to 1/256, edge clamp on each face."""
    n = strip.shape[0]
    tan_y = math.tan(vfov / 2)
    a = (2 * (np.arange(width) + 0.5) / width - 1) * tan_y * width / height
    b = (1 - 2 * (np.arange(height) + 0.5) / height) * tan_y
    f, r, u = -(camera_axes(heading, elevation) @ rotation)
    v = (f + b[:, None, None] * u) + a[None, :, None] * r  # the kernel's order of additions
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    ax, ay, az = np.abs(vx), np.abs(vy), np.abs(vz)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    ma = np.where(is_x, ax, np.where(is_y, ay, az))
    slot = np.where(is_x, np.where(vx > 0, 2, 4), np.where(is_y, np.where(vy > 0, 0, 5), np.where(vz > 0, 1, 3)))
    sc = np.where(is_x, np.where(vx > 0, -vz, vz), np.where(is_y, vx, np.where(vz > 0, vx, -vx)))
    tc = np.where(is_y, np.where(vy > 0, vz, -vz), -vy)
    x = sc * (0.5 * n / ma) + (0.5 * n - 0.5)
    y = tc * (0.5 * n / ma) + (0.5 * n - 0.5)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    wx = np.floor((x - x0) * 256 + 0.5).astype(np.int64)[..., None]
    wy = np.floor((y - y0) * 256 + 0.5).astype(np.int64)[..., None]
    x1, y1 = np.minimum(x0 + 1, n - 1), np.minimum(y0 + 1, n - 1)
    x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
    s = strip.astype(np.int64)
    top = (256 - wx) * s[y0, slot * n + x0] + wx * s[y0, slot * n + x1]
    bottom = (256 - wx) * s[y1, slot * n + x0] + wx * s[y1, slot * n + x1]
    return (((256 - wy) * top + wy * bottom + 32768) >> 16).astype(np.uint8)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@pytest.mark.parametrize("seed", range(4))
def test_kernel_matches_numpy_reference_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.choice([7, 16, 33]))
    strip = rng.integers(0, 256, (n, 6 * n, 3), dtype=np.uint8)
    rotation = random_rotation(rng)
    cubemap = pack_cubemap(strip)
    for heading, elevation in rng.uniform([-math.pi, -1.4], [math.pi, 1.4], (6, 2)):
        expected = reference_view(strip, rotation, heading, elevation, 40, 30, math.radians(100))
        got = render_view(cubemap, rotation, heading, elevation, 40, 30, math.radians(100))
        assert np.array_equal(got, expected), (seed, heading, elevation, int((got != expected).sum()))


def test_views_see_all_six_faces_with_a_wide_lens() -> None:
    # One colour per slot: the reference above is only worth something if every face is reached.
    n = 8
    strip = np.concatenate([np.full((n, n, 3), 40 * slot, np.uint8) for slot in range(6)], axis=1)
    seen = set()
    for heading in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        for elevation in (-1.4, 0.0, 1.4):
            seen |= set(np.unique(render_view(strip, np.eye(3), heading, elevation, 16, 12, math.radians(120))))
    assert seen == {0, 40, 80, 120, 160, 200}


def test_pack_cubemap_lays_faces_out_as_bgr_texels() -> None:
    n = 4
    strip = np.arange(n * 6 * n * 3, dtype=np.int64).reshape(n, 6 * n, 3).astype(np.uint8)
    faces = pack_cubemap(strip).faces
    assert faces.shape == (6, n, n) and faces.dtype == np.uint32 and not faces.flags.writeable
    slot, y, x = 3, 2, 1
    blue, green, red = (int(c) for c in strip[y, slot * n + x])
    assert int(faces[slot, y, x]) == blue | green << 8 | red << 16


def test_a_strip_and_its_packed_cubemap_render_the_same() -> None:
    strip = np.random.default_rng(7).integers(0, 256, (12, 72, 3), dtype=np.uint8)
    packed = pack_cubemap(strip)
    assert isinstance(packed, Cubemap) and packed.face_px == 12
    rotation = random_rotation(np.random.default_rng(8))
    assert np.array_equal(
        render_view(strip, rotation, 1.0, 0.3, 32, 24), render_view(packed, rotation, 1.0, 0.3, 32, 24)
    )


def test_pack_cubemap_rejects_a_strip_that_is_not_six_square_faces() -> None:
    with pytest.raises(DataError, match="six square faces"):
        pack_cubemap(np.zeros((4, 20, 3), np.uint8), "skybox strip x.jpg")


def test_camera_plane_offsets_are_pixel_centres_symmetric_about_the_axis() -> None:
    a_cols, b_rows = camera_plane(Camera(4, 2, math.radians(90)))
    np.testing.assert_allclose(a_cols, [-1.5, -0.5, 0.5, 1.5])  # tan(45 deg) * W/H = 2, centres at -3/4 .. 3/4
    np.testing.assert_allclose(b_rows, [0.5, -0.5])  # row 0 is the top
    assert not a_cols.flags.writeable and camera_plane(Camera(4, 2, math.radians(90)))[0] is a_cols
