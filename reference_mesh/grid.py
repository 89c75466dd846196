"""Grid lines of the reference mesh in (u, v): where the tessellation puts its vertices.

The reconstruction's creases (``docs/design.md``, Reconstructions) are the lines through the sample
centres, ``u_j = (j + 1/2) / W`` and ``v_i = (i + 1/2) / H``, i.e. the integer
lines of the texel coordinates ``x = u W - 1/2``, ``y = v H - 1/2``; for
``midpoint4`` also the cell diagonals ``x - y`` and ``x + y`` integer.  The
uniform grid used here is the lattice of step ``1/k`` texel aligned with the
integer lines, clipped to the domain ``[0, 1]`` with the domain edges (the
poles, the seam ``u = 0 = 1``, the plane's edges, the open ends) added.  For
odd ``k`` the edge at ``x = -1/2`` falls in the middle of a lattice step, so the
first and last steps are half steps: the lattice itself stays square in texel
units, which is what keeps the ``midpoint4`` diagonals on grid vertices.

The tessellation takes explicit grid lines per object (see
``tessellate.tessellate``): a dicing by screen-space rate can pass other,
non-uniform lines (any lines that contain the creases; for ``midpoint4``, steps
that are square in texel units inside each texel).  A tensor grid is crack-free
by construction; a density that varies inside one object (dense near the
camera, coarse elsewhere) needs transition cells between regions, which
``tessellate`` does not build yet.
"""

from __future__ import annotations

import numpy as np


def axis_grid_lines(n_samples, subdivisions):
    """Grid lines along one parameter axis.

    Parameters
    ----------
    n_samples : int
        Texture samples along the axis (W for u, H for v).
    subdivisions : int
        Steps per texel interval, k >= 1.

    Returns
    -------
    (m,) float64
        Increasing parameter values in [0, 1], starting at exactly 0.0 and ending at
        exactly 1.0, containing every sample centre ``(j + 1/2) / n_samples``; no step is
        longer than ``1 / (k n_samples)``.
    """
    n, k = int(n_samples), int(subdivisions)
    # Positions in units of half a lattice step: texel x = m / (2k), parameter (m + k) / (2 k n).
    lo, hi = -k, (2 * n - 1) * k
    first = lo + (lo % 2)                    # first even m >= lo
    lattice = np.arange(first, hi + 1, 2, dtype=np.int64)
    m = np.unique(np.concatenate([[lo], lattice, [hi]]))
    return (m + k).astype(np.float64) / (2.0 * k * n)      # exact integers over one division


MIN_AXIS_STEPS = 128
"""Fewest grid steps along each parameter axis, whatever the texture size.

k steps per texel resolve the height map, but the base surface needs steps of its own: a
1-texel-wide texture at k = 2 would give a sphere of two meridians (a flat lens, most rays
missing it).  128 steps around a full turn leave a chord sagitta of ``r (1 - cos(pi / 128))
= 3.0e-4 r`` (tolerances: circle cut by a chord), 0.03 px for an object 100 px across;
textures of 64 samples or more along an axis at k >= 2 are not affected."""


def axis_multiplier(n_samples, subdivisions, min_steps=None):
    """Factor m >= 1 such that k m steps per texel give at least ``min_steps`` (default
    ``MIN_AXIS_STEPS``) along the axis."""
    floor = MIN_AXIS_STEPS if min_steps is None else int(min_steps)
    return max(1, -(-floor // (int(n_samples) * int(subdivisions))))


def object_grid_lines(obj, subdivisions, min_steps=None):
    """Uniform grid lines ``(u_lines, v_lines)`` of one scene object at k subdivisions per texel
    (more on an axis with fewer than ``MIN_AXIS_STEPS`` steps; for ``midpoint4`` the same
    factor on both axes, so the steps stay square in texel units).  ``min_steps=1``: the plain
    lattice of k steps per texel (the tolerance dicing of ``adaptive`` refines to a certified
    bound, which covers the base surface's chords itself)."""
    H, W = obj.texture.shape
    k = int(subdivisions)
    mu, mv = axis_multiplier(W, k, min_steps), axis_multiplier(H, k, min_steps)
    if obj.texture.interpolation == "midpoint4":
        mu = mv = max(mu, mv)
    return axis_grid_lines(W, k * mu), axis_grid_lines(H, k * mv)


def grid_triangles(obj, subdivisions):
    """Triangles ``tessellate`` makes of ``obj`` on ``object_grid_lines(obj, k)``, counted without
    building the lines (for the memory check before a build): 2 per grid cell, at most 4 per cell
    for ``midpoint4`` (its fans), so an upper bound there."""
    H, W = obj.texture.shape
    k = int(subdivisions)
    mu, mv = axis_multiplier(W, k), axis_multiplier(H, k)
    if obj.texture.interpolation == "midpoint4":
        mu = mv = max(mu, mv)
    cells = (float(W) * k * mu + 1.0) * (float(H) * k * mv + 1.0)
    return cells * (4 if obj.texture.interpolation == "midpoint4" else 2)
