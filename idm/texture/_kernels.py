"""numba versions of ``idm.texture.reconstruction`` (``docs/design.md``, Reconstructions), shared read-only by every method.

``reconstruct(A, interp, periodic, u, v) -> (T, dT/du, dT/dv)`` evaluates the same
formulas, in the same order of operations, as ``idm.texture.reconstruction.reconstruct``
(tested to agree to rounding in ``tests/test_idm_kernels.py``).  ``A`` is the
(H, W) float64 array of heights (``HeightTexture.heights``), ``interp`` one of
the codes below, ``periodic`` wraps columns (else clamps); rows always clamp.

``cell_bounds_float32(A, interp, periodic, lo32, hi32)`` is ``reconstruction.cell_bounds``
(its formulas in its order) rounded outward to float32 straight into the minmax
pyramid's level 0 (the same numbers as ``minmax.outward_float32`` of the numpy bounds,
tested in ``tests/test_reconstruction.py``); ``coarse_levels(lo, hi, offsets, rows,
cols)`` fills the pyramid's levels 1.. from it (min / max of 2 x 2 nodes).
"""

from __future__ import annotations

import math

import numpy as np

from numba import prange

from idm._numba_config import kernel, parallel_kernel

BILINEAR, MIDPOINT4, BICUBIC = 0, 1, 2
INTERP_CODES = {"bilinear": BILINEAR, "midpoint4": MIDPOINT4, "bicubic": BICUBIC}


@kernel(inline="always")
def col_index(j, W, periodic):
    """Sample column of (unwrapped) column index j: wrap or clamp."""
    if periodic:
        j = j % W
        return j + W if j < 0 else j
    return min(max(j, 0), W - 1)


@kernel(inline="always")
def row_index(i, H):
    return min(max(i, 0), H - 1)


@kernel(inline="always")
def _cr_weights(t):
    t2 = t * t
    t3 = t * t * t
    w0 = (-t3 + 2 * t2 - t) * 0.5
    w1 = (3 * t3 - 5 * t2 + 2) * 0.5
    w2 = (-3 * t3 + 4 * t2 + t) * 0.5
    w3 = (t3 - t2) * 0.5
    d0 = (-3 * t2 + 4 * t - 1) * 0.5
    d1 = (9 * t2 - 10 * t) * 0.5
    d2 = (-9 * t2 + 8 * t + 1) * 0.5
    d3 = (3 * t2 - 2 * t) * 0.5
    return w0, w1, w2, w3, d0, d1, d2, d3


@kernel
def cell_of(A, u, v):
    """(i, j, f, g): the cell holding (u, v) (unwrapped indices) and the fractions."""
    H, W = A.shape
    x = u * W - 0.5
    y = v * H - 0.5
    j = math.floor(x)
    i = math.floor(y)
    return int(i), int(j), x - j, y - i


@kernel
def corners(A, i, j, periodic):
    """a00, a10, a01, a11 of cell (i, j)."""
    H, W = A.shape
    j0, j1 = col_index(j, W, periodic), col_index(j + 1, W, periodic)
    i0, i1 = row_index(i, H), row_index(i + 1, H)
    return A[i0, j0], A[i0, j1], A[i1, j0], A[i1, j1]


@kernel(inline="always")
def midpoint4_triangle(f, g):
    """Which of midpoint4's four triangles (the cell cut by its diagonals) holds (f, g):
    0 bottom (a00, a10, m), 1 top (a01, a11, m), 2 left (a00, a01, m), 3 right (a10, a11, m)."""
    d1 = g - f
    d2 = g + f - 1.0
    if d1 <= 0 and d2 <= 0:
        return 0
    if d1 > 0 and d2 > 0:
        return 1
    if d1 > 0:
        return 2
    return 3


@kernel(inline="always")
def midpoint4_plane(tri, a00, a10, a01, a11, f, g):
    """(T, dT/df, dT/dg) at (f, g) of the plane of midpoint4 triangle ``tri`` (an edge of
    the cell and the synthesised mid point m, the mean of the four samples)."""
    m = 0.25 * (a00 + a10 + a01 + a11)
    if tri == 0:
        cf, cg = a10 - a00, 2 * m - a00 - a10
        return a00 + cf * f + cg * g, cf, cg
    if tri == 1:
        cf, cg = a11 - a01, a01 + a11 - 2 * m
        return a01 + cf * f + cg * (g - 1), cf, cg
    if tri == 2:
        cf, cg = 2 * m - a00 - a01, a01 - a00
        return a00 + cg * g + cf * f, cf, cg
    cf, cg = a10 + a11 - 2 * m, a11 - a10
    return a10 + cg * g + cf * (f - 1), cf, cg


@kernel(inline="always")
def bicubic_columns(j, W, periodic):
    """The four sample columns j - 1 .. j + 2 of bicubic cell column j (wrapped or clamped)."""
    return (col_index(j - 1, W, periodic), col_index(j, W, periodic), col_index(j + 1, W, periodic),
            col_index(j + 2, W, periodic))


@kernel(inline="always")
def corner_value(interp, a00, a10, a01, a11, f, g):
    """(T, dT/df, dT/dg) of bilinear or midpoint4 inside a cell, from its four samples
    (``corners``): what ``cell_value`` evaluates for those two, for callers that
    evaluate one cell many times."""
    if interp == BILINEAR:
        val = (1 - f) * (1 - g) * a00 + f * (1 - g) * a10 + (1 - f) * g * a01 + f * g * a11
        df = (1 - g) * (a10 - a00) + g * (a11 - a01)
        dg = (1 - f) * (a01 - a00) + f * (a11 - a10)
        return val, df, dg
    return midpoint4_plane(midpoint4_triangle(f, g), a00, a10, a01, a11, f, g)


@kernel
def cell_value(A, interp, periodic, i, j, f, g):
    """(T, dT/df, dT/dg) inside cell (i, j) at fractions (f, g)."""
    if interp == BICUBIC:
        H, W = A.shape
        wf0, wf1, wf2, wf3, df0, df1, df2, df3 = _cr_weights(f)
        wg0, wg1, wg2, wg3, dg0, dg1, dg2, dg3 = _cr_weights(g)
        wf = (wf0, wf1, wf2, wf3)
        dwf = (df0, df1, df2, df3)
        wg = (wg0, wg1, wg2, wg3)
        dwg = (dg0, dg1, dg2, dg3)
        cols = bicubic_columns(j, W, periodic)
        val = 0.0
        vf = 0.0
        vg = 0.0
        for a in range(4):
            r = row_index(i + a - 1, H)
            for b in range(4):
                s = A[r, cols[b]]
                val = val + wg[a] * wf[b] * s
                vf = vf + wg[a] * dwf[b] * s
                vg = vg + dwg[a] * wf[b] * s
        return val, vf, vg
    a00, a10, a01, a11 = corners(A, i, j, periodic)
    return corner_value(interp, a00, a10, a01, a11, f, g)


@kernel
def reconstruct(A, interp, periodic, u, v):
    """(T, dT/du, dT/dv) at (u, v), as ``idm.texture.reconstruction.reconstruct``."""
    H, W = A.shape
    i, j, f, g = cell_of(A, u, v)
    val, df, dg = cell_value(A, interp, periodic, i, j, f, g)
    return val, df * W, dg * H


@kernel
def cell_value_only(A, interp, periodic, i, j, f, g):
    """T inside cell (i, j) at fractions (f, g): ``cell_value``'s first number, the same
    operations in the same order, without the derivatives' work."""
    if interp == BICUBIC:
        H, W = A.shape
        wf0, wf1, wf2, wf3, _, _, _, _ = _cr_weights(f)
        wg0, wg1, wg2, wg3, _, _, _, _ = _cr_weights(g)
        wf = (wf0, wf1, wf2, wf3)
        wg = (wg0, wg1, wg2, wg3)
        cols = bicubic_columns(j, W, periodic)
        val = 0.0
        for a in range(4):
            r = row_index(i + a - 1, H)
            for b in range(4):
                val = val + wg[a] * wf[b] * A[r, cols[b]]
        return val
    a00, a10, a01, a11 = corners(A, i, j, periodic)
    if interp == BILINEAR:
        return (1 - f) * (1 - g) * a00 + f * (1 - g) * a10 + (1 - f) * g * a01 + f * g * a11
    return midpoint4_plane(midpoint4_triangle(f, g), a00, a10, a01, a11, f, g)[0]


@kernel
def value(A, interp, periodic, u, v):
    """T at (u, v)."""
    i, j, f, g = cell_of(A, u, v)
    return cell_value_only(A, interp, periodic, i, j, f, g)


@kernel(inline="always")
def _bezier(p0, p1, p2, p3):
    """The cubic Bezier control points of the Catmull-Rom segment from p1 to p2."""
    return p1, p1 + (p2 - p0) / 6.0, p2 - (p3 - p1) / 6.0, p2


@kernel(inline="always")
def _down32(x):
    """The largest float32 <= x (x float64; beyond float32's range: -inf or its largest),
    as ``idm.search.minmax.outward_float32``."""
    y = np.float32(x)
    if np.float64(y) > x:
        y = np.nextafter(y, np.float32(-np.inf))
    return y


@kernel(inline="always")
def _up32(x):
    """The smallest float32 >= x."""
    y = np.float32(x)
    if np.float64(y) < x:
        y = np.nextafter(y, np.float32(np.inf))
    return y


@parallel_kernel
def cell_bounds_float32(A, interp, periodic, lo32, hi32):
    """``idm.texture.reconstruction.cell_bounds`` (the same numbers: its formulas in its
    order of operations) rounded outward to float32 into lo32, hi32 ((H + 1, Wc):
    row r is cell i = r - 1, column c is cell j = c (periodic) or c - 1 (clamped)),
    with no float64 temporaries; returns the float64 bounds' (min, max)."""
    H, W = A.shape
    Wc = lo32.shape[1]
    shift = 0 if periodic else 1
    # the sample columns j - 1 .. j + 2 of every cell column (bilinear: 1 and 2)
    K = np.empty((4, Wc), np.int64)
    for c in range(Wc):
        K[0, c], K[1, c], K[2, c], K[3, c] = bicubic_columns(c - shift, W, periodic)
    row_min = np.empty(H + 1)
    row_max = np.empty(H + 1)
    for r in prange(H + 1):          # rows are independent: the same numbers on any thread count
        i = r - 1
        t_min, t_max = np.inf, -np.inf
        r0, r1, r2, r3 = row_index(i - 1, H), row_index(i, H), row_index(i + 1, H), row_index(i + 2, H)
        for c in range(Wc):
            k0, k1, k2, k3 = K[0, c], K[1, c], K[2, c], K[3, c]
            if interp == BICUBIC:
                # along u per sample row, then along v per control column (the numpy order)
                a00, a01, a02, a03 = _bezier(A[r0, k0], A[r0, k1], A[r0, k2], A[r0, k3])
                a10, a11, a12, a13 = _bezier(A[r1, k0], A[r1, k1], A[r1, k2], A[r1, k3])
                a20, a21, a22, a23 = _bezier(A[r2, k0], A[r2, k1], A[r2, k2], A[r2, k3])
                a30, a31, a32, a33 = _bezier(A[r3, k0], A[r3, k1], A[r3, k2], A[r3, k3])
                lo, hi = np.inf, -np.inf
                for b in range(4):
                    if b == 0:
                        p0, p1, p2, p3 = a00, a10, a20, a30
                    elif b == 1:
                        p0, p1, p2, p3 = a01, a11, a21, a31
                    elif b == 2:
                        p0, p1, p2, p3 = a02, a12, a22, a32
                    else:
                        p0, p1, p2, p3 = a03, a13, a23, a33
                    q0, q1, q2, q3 = _bezier(p0, p1, p2, p3)
                    lo = min(lo, q0, q1, q2, q3)
                    hi = max(hi, q0, q1, q2, q3)
            else:
                # bilinear and midpoint4: convex combinations of the corners (``corners``)
                a00, a10, a01, a11 = A[r1, k1], A[r1, k2], A[r2, k1], A[r2, k2]
                lo = min(min(a00, a10), min(a01, a11))
                hi = max(max(a00, a10), max(a01, a11))
            t_min = min(t_min, lo)
            t_max = max(t_max, hi)
            lo32[r, c] = _down32(lo)
            hi32[r, c] = _up32(hi)
        row_min[r], row_max[r] = t_min, t_max
    return row_min.min(), row_max.max()


@parallel_kernel
def coarse_levels(lo, hi, offsets, rows, cols):
    """Levels 1.. of the flat float32 min-max pyramid (lo, hi) from its level 0, in place:
    node (i, j) of level L holds the min / max of nodes 2i..2i+1 x 2j..2j+1 of level L - 1
    that exist (at an odd edge the last row / column alone).  Level L at ``offsets[L]``,
    ``rows[L]`` x ``cols[L]``.  min / max of float32 values are exact, so every level stays
    conservative; rows are independent, so the numbers do not depend on the thread count
    (the bounds are finite or infinite, never NaN: ``cell_bounds_float32``)."""
    for L in range(1, rows.shape[0]):
        o, c = offsets[L - 1], cols[L - 1]
        last_r, last_c = rows[L - 1] - 1, cols[L - 1] - 1
        o2, c2 = offsets[L], cols[L]
        for i in prange(rows[L]):
            a = o + 2 * i * c
            b = o + min(2 * i + 1, last_r) * c
            for j in range(c2):
                j0 = 2 * j
                j1 = min(j0 + 1, last_c)
                k = o2 + i * c2 + j
                lo[k] = min(min(lo[a + j0], lo[a + j1]), min(lo[b + j0], lo[b + j1]))
                hi[k] = max(max(hi[a + j0], hi[a + j1]), max(hi[b + j0], hi[b + j1]))
