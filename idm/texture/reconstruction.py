"""Height reconstruction from texture samples (``docs/design.md``, Reconstructions).

A height texture is an array ``A[i, j]`` of ``H`` rows by ``W`` columns; column
``j`` is centred at ``u_j = (j + 1/2) / W``, row ``i`` at ``v_i = (i + 1/2) / H``.
Columns wrap modulo ``W`` on periodic surfaces and clamp on the plane; rows
always clamp.

With ``x = u W - 1/2`` and ``y = v H - 1/2`` the *cell* holding ``(u, v)`` is
``(i, j) = (floor(y), floor(x))``, so cell indices run over ``-1 .. H-1`` and
``-1 .. W-1``.  For a periodic texture cell ``-1`` is the same cell as ``W-1``.

Every reconstruction here returns the value and its analytic partial
derivatives with respect to ``u`` and ``v``; everything is vectorised over
arrays of ``u`` and ``v``.  The numba kernels of the renderer implement the same
formulas and are tested against these.

``cell_bounds`` gives, per cell, a lower and upper bound of the reconstruction
over the cell that is valid for every reconstruction (bicubic Catmull-Rom
overshoots its samples; its bound comes from the Bezier control net of the
patch, whose convex hull contains the patch).
"""

from __future__ import annotations

import numpy as np

INTERPOLATIONS = ("bilinear", "midpoint4", "bicubic")


def _cell_coordinates(A, u, v, periodic_u):
    """Cell indices (unwrapped), fractions and the index arrays of its columns/rows."""
    H, W = A.shape
    x = np.asarray(u, dtype=np.float64) * W - 0.5
    y = np.asarray(v, dtype=np.float64) * H - 0.5
    j = np.floor(x)
    i = np.floor(y)
    f = x - j
    g = y - i
    return i.astype(np.int64), j.astype(np.int64), f, g


def _col(j, W, periodic_u):
    return np.mod(j, W) if periodic_u else np.clip(j, 0, W - 1)


def _row(i, H):
    return np.clip(i, 0, H - 1)


def _corners(A, i, j, periodic_u):
    H, W = A.shape
    j0, j1 = _col(j, W, periodic_u), _col(j + 1, W, periodic_u)
    i0, i1 = _row(i, H), _row(i + 1, H)
    return A[i0, j0], A[i0, j1], A[i1, j0], A[i1, j1]


def _bilinear(A, u, v, periodic_u):
    H, W = A.shape
    i, j, f, g = _cell_coordinates(A, u, v, periodic_u)
    a00, a10, a01, a11 = _corners(A, i, j, periodic_u)
    val = (1 - f) * (1 - g) * a00 + f * (1 - g) * a10 + (1 - f) * g * a01 + f * g * a11
    df = (1 - g) * (a10 - a00) + g * (a11 - a01)
    dg = (1 - f) * (a01 - a00) + f * (a11 - a10)
    return val, df * W, dg * H


def _midpoint4(A, u, v, periodic_u):
    """The paper's reconstruction: mid-point m, four triangles split by the diagonals."""
    H, W = A.shape
    i, j, f, g = _cell_coordinates(A, u, v, periodic_u)
    a00, a10, a01, a11 = _corners(A, i, j, periodic_u)
    m = 0.25 * (a00 + a10 + a01 + a11)
    d1 = g - f          # > 0 above the diagonal (0,0)-(1,1)
    d2 = g + f - 1.0    # > 0 above the diagonal (1,0)-(0,1)
    bottom = (d1 <= 0) & (d2 <= 0)
    top = (d1 > 0) & (d2 > 0)
    left = (d1 > 0) & (d2 <= 0)
    # right: the rest (d1 <= 0, d2 > 0)
    # bottom: a00 + (a10-a00) f + (2m-a00-a10) g
    # top:    a01 + (a11-a01) f + (a01+a11-2m)(g-1)
    # left:   a00 + (a01-a00) g + (2m-a00-a01) f
    # right:  a10 + (a11-a10) g + (a10+a11-2m)(f-1)
    cb_f, cb_g = a10 - a00, 2 * m - a00 - a10
    ct_f, ct_g = a11 - a01, a01 + a11 - 2 * m
    cl_f, cl_g = 2 * m - a00 - a01, a01 - a00
    cr_f, cr_g = a10 + a11 - 2 * m, a11 - a10
    val = np.where(
        bottom, a00 + cb_f * f + cb_g * g,
        np.where(top, a01 + ct_f * f + ct_g * (g - 1),
                 np.where(left, a00 + cl_g * g + cl_f * f,
                          a10 + cr_g * g + cr_f * (f - 1))))
    df = np.where(bottom, cb_f, np.where(top, ct_f, np.where(left, cl_f, cr_f)))
    dg = np.where(bottom, cb_g, np.where(top, ct_g, np.where(left, cl_g, cr_g)))
    return val, df * W, dg * H


def catmull_rom_weights(t):
    """Catmull-Rom weights of samples p[-1], p[0], p[1], p[2] at t in [0, 1], and derivatives."""
    t = np.asarray(t, dtype=np.float64)
    t2, t3 = t * t, t * t * t
    w = np.stack([(-t3 + 2 * t2 - t) * 0.5,
                  (3 * t3 - 5 * t2 + 2) * 0.5,
                  (-3 * t3 + 4 * t2 + t) * 0.5,
                  (t3 - t2) * 0.5])
    dw = np.stack([(-3 * t2 + 4 * t - 1) * 0.5,
                   (9 * t2 - 10 * t) * 0.5,
                   (-9 * t2 + 8 * t + 1) * 0.5,
                   (3 * t2 - 2 * t) * 0.5])
    return w, dw


def _bicubic(A, u, v, periodic_u):
    H, W = A.shape
    i, j, f, g = _cell_coordinates(A, u, v, periodic_u)
    wf, dwf = catmull_rom_weights(f)
    wg, dwg = catmull_rom_weights(g)
    val = np.zeros(np.shape(f))
    df = np.zeros(np.shape(f))
    dg = np.zeros(np.shape(f))
    for a in range(4):
        rows = _row(i + a - 1, H)
        for b in range(4):
            s = A[rows, _col(j + b - 1, W, periodic_u)]
            val = val + wg[a] * wf[b] * s
            df = df + wg[a] * dwf[b] * s
            dg = dg + dwg[a] * wf[b] * s
    return val, df * W, dg * H


_RECONSTRUCTIONS = {"bilinear": _bilinear, "midpoint4": _midpoint4, "bicubic": _bicubic}


def reconstruct(A, u, v, interpolation="bilinear", periodic_u=True):
    """Reconstructed height and its partial derivatives.

    Parameters
    ----------
    A : (H, W) float array of samples, row 0 at the bottom (v = 0 side).
    u, v : float arrays of the same shape, surface parameters.
    interpolation : one of ``INTERPOLATIONS``.
    periodic_u : wrap columns (sphere, cylinder, cone) or clamp them (plane).

    Returns
    -------
    value, d_du, d_dv : float64 arrays shaped like ``u``.
    """
    try:
        fn = _RECONSTRUCTIONS[interpolation]
    except KeyError:
        raise ValueError(f"interpolation: expected one of {INTERPOLATIONS}, got {interpolation!r}") from None
    A = np.asarray(A, dtype=np.float64)
    u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
    return fn(A, u, v, periodic_u)


BLOCK_ELEMENTS = 1 << 16
"""Cells per block of ``cell_bound_blocks`` (bounds the temporaries: the bicubic control
net is 16 arrays of one block, ~0.5 MB each, not of the whole texture)."""


def _padded_rows(A, periodic_u, pad, p0, p1):
    """Rows ``p0 .. p1 - 1`` of the samples padded by ``pad`` on every side (wrap/clamp rules):
    row ``p`` is sample row ``p - pad``."""
    H, W = A.shape
    rows = _row(np.arange(p0 - pad, p1 - pad), H)
    cols = _col(np.arange(-pad, W + pad), W, periodic_u)
    return A[np.ix_(rows, cols)]


def padded_cells(A, periodic_u, pad):
    """Samples padded by ``pad`` on every side with the wrap/clamp index rules: ``P[r, c] =
    A[r - pad, c - pad]``, rows clamped, columns wrapped (``periodic_u``) or clamped."""
    return _padded_rows(A, periodic_u, pad, 0, A.shape[0] + 2 * pad)


def cell_bound_blocks(A, interpolation="bilinear", periodic_u=True, block_elements=BLOCK_ELEMENTS):
    """``cell_bounds`` a block of rows at a time: yields ``(r0, r1, lo, hi)``, the bounds
    of rows ``r0 .. r1 - 1`` of ``cell_bounds``' arrays (the same numbers: every bound is
    computed from its own cell's samples alone), so a caller can consume them without
    holding the whole float64 arrays and their temporaries."""
    A = np.asarray(A, dtype=np.float64)
    H, W = A.shape
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation: expected one of {INTERPOLATIONS}, got {interpolation!r}")
    step = max(1, int(block_elements) // (W + 1))
    for r0 in range(0, H + 1, step):
        r1 = min(H + 1, r0 + step)
        n = r1 - r0
        # output row r (cell i = r - 1) reads padded rows r .. r + 3 (pad 2)
        P = _padded_rows(A, periodic_u, 2, r0, r1 + 3)      # P[q, c] = A[r0 + q - 2, c - 2]
        if interpolation in ("bilinear", "midpoint4"):
            c00 = P[1:n + 1, 1:W + 2]
            c10 = P[1:n + 1, 2:W + 3]
            c01 = P[2:n + 2, 1:W + 2]
            c11 = P[2:n + 2, 2:W + 3]
            lo = np.minimum(np.minimum(c00, c10), np.minimum(c01, c11))
            hi = np.maximum(np.maximum(c00, c10), np.maximum(c01, c11))
        else:
            # s[a][b] = A[i + a - 1, j + b - 1], a, b in 0..3
            s = [[P[a:a + n, b:b + W + 1] for b in range(4)] for a in range(4)]

            def bezier(p):  # p: list of 4 arrays along one direction -> 4 control points
                return [p[1], p[1] + (p[2] - p[0]) / 6.0, p[2] - (p[3] - p[1]) / 6.0, p[2]]

            rows_ctrl = [bezier(s[a]) for a in range(4)]          # along u, per row a
            net = []
            for b in range(4):
                net.extend(bezier([rows_ctrl[a][b] for a in range(4)]))
            lo = net[0].copy()
            hi = net[0].copy()
            for c in net[1:]:
                np.minimum(lo, c, out=lo)
                np.maximum(hi, c, out=hi)
        if periodic_u:
            # cell j = -1 is cell W - 1: keep j = 0..W-1
            lo, hi = lo[:, 1:], hi[:, 1:]
        yield r0, r1, lo, hi


def cell_bounds(A, interpolation="bilinear", periodic_u=True):
    """Conservative per-cell bounds of the reconstruction.

    Returns ``(lo, hi)`` of shape ``(H + 1, Wc)``: row ``r`` is cell ``i = r - 1``;
    column ``c`` is cell ``j = c`` for a periodic texture (``Wc = W``, cell ``-1``
    equals cell ``W - 1``) and ``j = c - 1`` for a clamped one (``Wc = W + 1``).

    bilinear and midpoint4 are convex combinations of the four corners, so the
    corner min/max is exact.  Bicubic: each Catmull-Rom segment between p0 and
    p1 is the cubic Bezier with control points p0, p0 + (p1 - p[-1])/6,
    p1 - (p2 - p0)/6, p1; the tensor-product control net's min/max bounds the
    patch (convex-hull property).  Computed in blocks of rows (``cell_bound_blocks``).
    """
    A = np.asarray(A, dtype=np.float64)
    H, W = A.shape
    Wc = W if periodic_u else W + 1
    lo = np.empty((H + 1, Wc))
    hi = np.empty((H + 1, Wc))
    for r0, r1, lb, hb in cell_bound_blocks(A, interpolation, periodic_u):
        lo[r0:r1] = lb
        hi[r0:r1] = hb
    return lo, hi
