"""The per-pixel cube-map lookup of the Matterport3D Simulator, compiled with numba.

One output pixel: camera ray -> skybox direction -> OpenGL face selection -> plain bilinear
filtering on that face with edge clamp (no mipmaps, no seamless filtering), as llvmpipe does
for the simulator's GL_LINEAR cube map. Directions are float64; filter weights are rounded to
1/256 like llvmpipe's 8-bit filtering (0.8 % of golden pixels off by one, against 1.5 % with
exact float weights). The function releases the GIL, so threads render views in parallel.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, cast

import numpy as np
from platformdirs import user_cache_dir

# numba caches compiled code beside the module; an installed package may sit in a read-only
# folder, so keep the cache in the per-user cache folder unless the user chose one.
os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(user_cache_dir("mapgpt")) / "numba"))

import numba  # noqa: E402

# Strip slot of each OpenGL face (render/README.md): +X 2, -X 4, +Y 0, -Y 5, +Z 1, -Z 3.
SLOT_POS_X, SLOT_NEG_X, SLOT_POS_Y, SLOT_NEG_Y, SLOT_POS_Z, SLOT_NEG_Z = 2, 4, 0, 5, 1, 3


def _render_into(
    strip: np.ndarray,
    forward: np.ndarray,
    right: np.ndarray,
    up: np.ndarray,
    tan_half_x: float,
    tan_half_y: float,
    out: np.ndarray,
) -> None:
    """Fill out (H, W, 3) from strip (N, 6N, 3); forward/right/up are already in the skybox frame."""
    height = out.shape[0]
    width = out.shape[1]
    n = strip.shape[0]
    last = n - 1
    half_n = 0.5 * n
    centre = half_n - 0.5
    for i in range(height):
        b = (1.0 - 2.0 * (i + 0.5) / height) * tan_half_y
        bx = forward[0] + b * up[0]
        by = forward[1] + b * up[1]
        bz = forward[2] + b * up[2]
        for j in range(width):
            a = (2.0 * (j + 0.5) / width - 1.0) * tan_half_x
            vx = bx + a * right[0]
            vy = by + a * right[1]
            vz = bz + a * right[2]
            ax = abs(vx)
            ay = abs(vy)
            az = abs(vz)
            # OpenGL's major axis; ties (exact cube edges) go x, then y, then z.
            if ax >= ay and ax >= az:
                ma = ax
                tc = -vy
                if vx > 0.0:
                    slot = SLOT_POS_X
                    sc = -vz
                else:
                    slot = SLOT_NEG_X
                    sc = vz
            elif ay >= az:
                ma = ay
                sc = vx
                if vy > 0.0:
                    slot = SLOT_POS_Y
                    tc = vz
                else:
                    slot = SLOT_NEG_Y
                    tc = -vz
            else:
                ma = az
                tc = -vy
                if vz > 0.0:
                    slot = SLOT_POS_Z
                    sc = vx
                else:
                    slot = SLOT_NEG_Z
                    sc = -vx
            # s = (sc/ma + 1)/2, sampled at column s*N - 0.5 (and the same for t and rows).
            scale = half_n / ma
            x = sc * scale + centre
            y = tc * scale + centre
            # x, y >= -0.5, so int(x + 1) - 1 is floor(x) without a libm call.
            x0 = int(x + 1.0) - 1
            y0 = int(y + 1.0) - 1
            # Weights in 1/256 steps, as llvmpipe's 8-bit texture filtering: integer arithmetic is
            # twice as fast here as float, and its rounding is the one the golden images show.
            wx = int((x - x0) * 256.0 + 0.5)
            wy = int((y - y0) * 256.0 + 0.5)
            x1 = min(x0 + 1, last)
            y1 = min(y0 + 1, last)
            x0 = max(x0, 0)
            y0 = max(y0, 0)
            left = slot * n + x0
            right_ = slot * n + x1
            vx_ = 256 - wx
            vy_ = 256 - wy
            for c in range(3):
                top = vx_ * np.int32(strip[y0, left, c]) + wx * np.int32(strip[y0, right_, c])
                bottom = vx_ * np.int32(strip[y1, left, c]) + wx * np.int32(strip[y1, right_, c])
                out[i, j, c] = np.uint8((vy_ * top + wy * bottom + 32768) >> 16)


# cache=True: compiled once per machine, later processes load it in a fraction of a second.
# error_model="numpy": no zero-division check per pixel (ma > 0 for any ray).
render_into = cast(Any, numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")(_render_into))
