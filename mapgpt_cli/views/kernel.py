"""The per-pixel cube-map lookup of the Matterport3D Simulator, compiled with numba.

One output pixel: camera ray -> skybox direction -> OpenGL face selection -> plain bilinear
filtering on that face with edge clamp (no mipmaps, no seamless filtering), as llvmpipe does
for the simulator's GL_LINEAR cube map. Directions are float64; filter weights are rounded to
1/256 like llvmpipe's 8-bit filtering (1.9 % of golden pixels off by one, about half of what
exact float weights give). The functions release the GIL, so threads render views in parallel.

Speed (scripts/bench_render.py): each image row is done in two passes. The first computes every
pixel's texel index and four filter weights without a branch (selects only), so LLVM turns it
into AVX2 code; the second gathers four packed BGRx texels per pixel from faces laid out as
(6, N, N) uint32 and blends them in integers. Together 1.7-1.9x as fast as one branchy
pass, with byte-identical images.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from platformdirs import user_cache_dir

# numba caches compiled code beside the module; an installed package may sit in a read-only
# folder, so keep the cache in the per-user cache folder unless the user chose one.
os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(user_cache_dir("mapgpt")) / "numba"))

import numba  # noqa: E402

# Strip slot of each OpenGL face (render/README.md): +X 2, -X 4, +Y 0, -Y 5, +Z 1, -Z 3.
SLOT_POS_X, SLOT_NEG_X, SLOT_POS_Y, SLOT_NEG_Y, SLOT_POS_Z, SLOT_NEG_Z = 2, 4, 0, 5, 1, 3

# Only the float flags that cannot change a result here: no NaN/inf (every ray is finite and
# non-zero), no signed zeros, fused multiply-add allowed. Not 'arcp'/'afn'/'reassoc', which
# could move a texel coordinate across a 1/256 weight step. Measured: the 42 golden images
# come out byte-identical with and without these flags.
_FLOAT_FLAGS = {"nnan", "ninf", "nsz", "contract"}


def _compile(function: Any) -> Any:
    """cache=True: compiled once per machine, later processes load it in a fraction of a second;
    error_model="numpy": no zero-division check per pixel (ma > 0 for any ray)."""
    return numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FLOAT_FLAGS)(function)


def _pack_faces(strip: np.ndarray, faces: np.ndarray) -> None:
    """strip (N, 6N, 3) uint8 -> faces (6, N, N) uint32, texel = B | G << 8 | R << 16 (one load per texel)."""
    n = strip.shape[0]
    for slot in range(6):
        for y in range(n):
            for x in range(n):
                col = slot * n + x
                faces[slot, y, x] = (
                    np.uint32(strip[y, col, 0])
                    | (np.uint32(strip[y, col, 1]) << 8)
                    | (np.uint32(strip[y, col, 2]) << 16)
                )


def _row_texels(
    bx: float,
    by: float,
    bz: float,
    right: np.ndarray,
    a_cols: np.ndarray,
    n: int,
    index: np.ndarray,
    step_x: np.ndarray,
    step_y: np.ndarray,
    w00s: np.ndarray,
    w01s: np.ndarray,
    w10s: np.ndarray,
    w11s: np.ndarray,
) -> None:
    """Pass 1 of one row: top-left texel index, steps to its right/lower neighbours and the 4 weights."""
    last = n - 1
    half_n = 0.5 * n
    centre = half_n - 0.5
    face = n * n
    r0, r1, r2 = right[0], right[1], right[2]
    for j in range(a_cols.shape[0]):
        a = a_cols[j]
        vx = bx + a * r0
        vy = by + a * r1
        vz = bz + a * r2
        ax = abs(vx)
        ay = abs(vy)
        az = abs(vz)
        # OpenGL's major axis; ties (exact cube edges) go x, then y, then z. Bitwise & and
        # conditional expressions, not `and`/`if`, keep the loop free of branches.
        is_x = (ax >= ay) & (ax >= az)
        is_y = (~is_x) & (ay >= az)
        ma = ax if is_x else (ay if is_y else az)
        pos_x = vx > 0.0
        pos_y = vy > 0.0
        pos_z = vz > 0.0
        slot_x = SLOT_POS_X if pos_x else SLOT_NEG_X
        slot_y = SLOT_POS_Y if pos_y else SLOT_NEG_Y
        slot_z = SLOT_POS_Z if pos_z else SLOT_NEG_Z
        slot = slot_x if is_x else (slot_y if is_y else slot_z)
        sc = (-vz if pos_x else vz) if is_x else (vx if is_y else (vx if pos_z else -vx))
        tc = (vz if pos_y else -vz) if is_y else -vy
        # s = (sc/ma + 1)/2, sampled at column s*N - 0.5 (and the same for t and rows).
        scale = half_n / ma
        x = sc * scale + centre
        y = tc * scale + centre
        # x, y >= -0.5, so int(x + 1) - 1 is floor(x) without a libm call.
        x0 = np.int32(x + 1.0) - 1
        y0 = np.int32(y + 1.0) - 1
        # Weights in 1/256 steps, as llvmpipe's 8-bit texture filtering (the golden images' rounding).
        wx = np.int32((x - x0) * 256.0 + 0.5)
        wy = np.int32((y - y0) * 256.0 + 0.5)
        x1 = min(x0 + 1, last)
        y1 = min(y0 + 1, last)
        x0 = max(x0, 0)
        y0 = max(y0, 0)
        index[j] = slot * face + y0 * n + x0
        step_x[j] = x1 - x0
        step_y[j] = (y1 - y0) * n
        ux = 256 - wx
        uy = 256 - wy
        w00s[j] = uy * ux
        w01s[j] = uy * wx
        w10s[j] = wy * ux
        w11s[j] = wy * wx


def _render_into(
    faces: np.ndarray,
    a_cols: np.ndarray,
    b_rows: np.ndarray,
    forward: np.ndarray,
    right: np.ndarray,
    up: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill out (H, W, 3) from packed faces (6, N, N); ray of pixel (i, j) = forward + a_cols[j] right + b_rows[i] up.

    forward/right/up are already in the skybox frame; a_cols/b_rows are the pose-independent
    camera-plane offsets, computed once per camera.
    """
    height = out.shape[0]
    width = out.shape[1]
    n = faces.shape[1]
    texels = faces.reshape(-1)
    index = np.empty(width, np.int32)
    step_x = np.empty(width, np.int32)
    step_y = np.empty(width, np.int32)
    w00s = np.empty(width, np.int32)
    w01s = np.empty(width, np.int32)
    w10s = np.empty(width, np.int32)
    w11s = np.empty(width, np.int32)
    for i in range(height):
        b = b_rows[i]
        _row_texels_jit(
            forward[0] + b * up[0],
            forward[1] + b * up[1],
            forward[2] + b * up[2],
            right,
            a_cols,
            n,
            index,
            step_x,
            step_y,
            w00s,
            w01s,
            w10s,
            w11s,
        )
        for j in range(width):
            k00 = index[j]
            k10 = k00 + step_y[j]
            p00 = texels[k00]
            p01 = texels[k00 + step_x[j]]
            p10 = texels[k10]
            p11 = texels[k10 + step_x[j]]
            w00 = w00s[j]
            w01 = w01s[j]
            w10 = w10s[j]
            w11 = w11s[j]
            for c in range(3):
                shift = 8 * c
                total = (
                    w00 * np.int32((p00 >> shift) & 255)
                    + w01 * np.int32((p01 >> shift) & 255)
                    + w10 * np.int32((p10 >> shift) & 255)
                    + w11 * np.int32((p11 >> shift) & 255)
                )
                out[i, j, c] = np.uint8((total + 32768) >> 16)


pack_faces = _compile(_pack_faces)
_row_texels_jit = _compile(_row_texels)
render_into = _compile(_render_into)
