"""numba kernels of the paper's method: Patterson, Hoggar & Logie (1991), "Inverse
Displacement Mapping", sections 3 and 4 (private; the public face is
``idm.search.paper``).

Everything here works in the object's local frame ("sphere space" in the paper, §3):
the ray is ``X(t) = o + t d`` with ``t`` in world units, the surface is one of the
four quadrics of the surface contract, and a point's texture-space coordinates
``(u, v, h)`` come from the surface's inverse map (the paper's Appendix 2 "safe
formulae" are ``atan2``-based, as here).

Structure of one ray's search (the section of the paper each step follows):

1. **Bounding volumes (§2, §3, §4).**  The global ``T_min``/``T_max`` of the
   texture (found a priori by scanning the whole texture) give an inner and an outer
   offset surface; for the sphere, cylinder and cone these are again quadrics, so the
   ray meets them by solving a quadratic.  The ray's part inside the shell (and
   inside the surface's domain: the open ends of cylinder/cone, the plane's edges)
   is a list of t-intervals, the *pieces*.
2. **Rays that miss the inner bound (§4, silhouettes).**  A piece is split at the
   ray's point of closest approach to the inner bound (the minimum of the ray's
   height ``h(t)``; the paper's "midpoint between the two intersections with the
   outer bounding volume"), and the halves are searched front first.  Every piece
   therefore has a monotone ray height.
3. **The repetitive step (§4, Figures 11, 12).**  A piece starts as segment HD with
   the bounds ``[T_min, T_max]``; M is the ray's point on the middle offset surface
   (height half-way between the bounds).  The texel rectangle spanned by the
   projections of H and M is *scanned* for its min and max height (no precomputed
   structure: the paper's method); if the ray's heights on HM overlap that range an
   intersection is possible on HM, the min/max become the new bounding volumes (the
   segment is cut to where the ray's height lies between them) and the step repeats
   on HM; otherwise HM is abandoned and MD is tried.  Both failing returns to the
   previous level (backtracking).  The recursion is an explicit stack here.
4. **Search boxes of a curved trajectory (§3 eq. 13, §4, Figures 9, 10).**  The
   projected ray is a curve in (u, v).  The box of the two end points is correct when
   u and v are monotone; the *tangent test* compares the signs of dv/du at the two
   ends, and where they differ (a turning point, case iii) the box is the smallest
   rectangle holding both end points and the intersection of the two tangents.
   Where the end points straddle the equator (case iv; an inflection) the mid point
   is taken on the equator instead.  Rays in a plane containing the axis have a
   vertical trajectory (u constant, jumping by 1/2 at a pole, case i); their boxes
   are single columns and the segment is split at the pole.  The u seam is handled
   by unwrapping u across it.
5. **The final texel (§4).**  When the two end points fall in one texel (the cell
   bounded by four samples), the texel's mid point is synthesised, the projected
   ray is taken as the straight chord between the end points in (u, v, h), it is
   intersected with the one of the four triangles (an edge and the mid point) that
   holds the crossing, and ``t`` follows by linear interpolation along the chord.
   End points in neighbouring texels are split on the shared texel edge (the limit
   the literal recursion approaches, reached in one step).

Robustness that the paper leaves implicit: the end points of segments on a bounding
volume carry that bound's height exactly, and the search keeps the sign of h - T
at its frontier (segments are visited in t order and tile the piece), so a crossing
that rounding puts exactly on a segment's end (a flat texture at a bound's height,
a shell of zero thickness) is found, and found once.

What is not the method's own comes from the shared kernels, so that both methods
see the same surface and texture to the bit: ``idm.surfaces._kernels`` (``sp`` below
is its ``pack_surface`` vector; ``to_uvh``, ``height``, the offset surfaces
``sublevel``, ``domain_intervals``, ``height_argmin``, ``grazes_bound``, ``wrap_u``),
``idm.texture._kernels`` (interpolation codes, the column/row rules, ``cell_value``
for every reconstruction), the flag bits of ``idm.hits`` and the pads, thresholds
and budgets of ``idm.tolerances``.

Choices where the paper is ambiguous are marked ``CHOICE: (n)`` in the code where each
is made, n its number in the list of the module ``idm.search.paper``.  Events of one
ray's search can be recorded into an array (``ev``, the format of ``_kernels_records``)
for ``idm-harness trace``; the batch driver passes an empty one, so traced and untraced
runs execute the same code.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import prange

from idm._numba_config import kernel, parallel_kernel
from idm.hits import (AXIS_PLANE as F_AXIS_PLANE, BUDGET_EXHAUSTED as F_BUDGET, EQUATOR as F_EQUATOR,
                      GRAZING as F_GRAZING, INSIDE_SHELL as F_INSIDE_SHELL, OPEN_END as F_OPEN_END,
                      POLE as F_POLE, SEAM as F_SEAM, SILHOUETTE as F_SILHOUETTE,
                      THROUGH_AXIS as F_THROUGH_AXIS, TURNING_POINT as F_TURNING_POINT)
from idm.surfaces import _kernels as geo
from idm.tolerances import AXIS_PLANE_ULPS, CELL_TOL, DEFAULT_MAX_NODES, EPS, MAX_DEPTH
from idm.surfaces._kernels import CONE, CYLINDER, PLANE, SPHERE
from idm.texture._kernels import BICUBIC, BILINEAR, MIDPOINT4, cell_value, corner_value, corners
from idm.texture._kernels import col_index as _col, row_index as _row   # the contract's wrap/clamp rules

from . import _kernels_records as R
from ._kernels_records import Ray

# ----------------------------------------------------------------------------- constants

STACK_SIZE = 2 * MAX_DEPTH + 8   # a level pushes two halves and maybe a sign marker
MAX_PIECES = 8
BICUBIC_PARTS = 16      # bicubic chords are searched for a sign change in this many equal parts

# event rows (trace): ``_kernels_records``' format; what each type writes: idm.search.paper
N_EV = R.N_EV
EV_PIECE, EV_SCAN, EV_REJECT, EV_REFINE, EV_SPLIT, EV_FINAL, EV_HIT, EV_BUDGET = 1, 2, 3, 4, 5, 6, 7, 8
SPLIT_MIDDLE, SPLIT_EQUATOR, SPLIT_POLE, SPLIT_T, SPLIT_TEXEL = 0, 1, 2, 3, 4
NO_PLACE = (0.0, 0.0, 0.0, 0.0)

TWO_PI = 2.0 * math.pi
INF = np.inf

Chord = namedtuple("Chord", "fa ga ha fb gb hb")
Chord.__doc__ = """The final step's chord in one texel: its ends (f, g, h) in cell coordinates
(f along u, g along v, both in [0, 1]) and the ray's heights."""
Bounds = namedtuple("Bounds", "lo hi")
Bounds.__doc__ = """The texture's global T_min, T_max (the a priori bounding volumes, §4)."""
CellBounds = namedtuple("CellBounds", "lo hi")
CellBounds.__doc__ = """Per-cell bounds of the reconstruction ((H + 1, Wc) float64; filled for bicubic only)."""

# columns of the pieces array (MAX_PIECES, P_COLS) of ``_pieces_at``
P_T0, P_T1, P_CODE, P_H0, P_H1, P_S0, P_S1 = range(7)
P_COLS = 7


# ----------------------------------------------------------------------------- geometry (§3)

@kernel
def _rates(kind, sp, x, y, z, dx, dy, dz, nz):
    """(du/dt, dv/dt) of the projected ray at the point (x, y, z): its tangent in texture
    space (§3, the derivatives of equation 13)."""
    if kind == PLANE:
        return dx / sp[0], dy / sp[1]
    rr = x * x + y * y
    du = nz / (TWO_PI * rr)          # (p x d)_z is the same at every point of the line
    rho = math.sqrt(rr)
    if kind == CYLINDER:
        return du, dz / sp[3]
    drho = (x * dx + y * dy) / rho
    if kind == SPHERE:
        return du, (rho * dz - z * drho) / (math.pi * (rr + z * z))
    ca, sa = sp[4], sp[5]
    return du, ca * (sa * drho + ca * dz) / sp[3]


@kernel
def _level_t(kind, sp, ray, c, ta, tb, decreasing):
    """t in [ta, tb] where the monotone ray height equals c: the ``Ray`` ray's intersection
    with the offset surface at height c (a new bounding volume of §4)."""
    t1, t2 = geo.sublevel(kind, sp, ray.ox, ray.oy, ray.oz, ray.dx, ray.dy, ray.dz, c)
    if t1 > t2:
        # rounding at the very bottom of the ray's height: the level is not reached
        return tb if decreasing else ta
    t = t1 if decreasing else t2
    if not (t == t):
        return 0.5 * (ta + tb)
    return min(max(t, ta), tb)


# ----------------------------------------------------------------------------- texture access

@kernel
def _scan(tex, cells, u_lo, u_hi, v_lo, v_hi):
    """Min and max height over the texel rectangle covering the (u, v) box: the paper's
    scan of the rectangle of sample points (§4, Figure 12), O(area).

    For bilinear and midpoint4 the reconstruction over a cell lies between its corner
    samples, so scanning the samples of every cell the box touches is exact.  Bicubic
    overshoots its samples, so its cells are scanned through their per-cell bounds
    (``idm.texture.reconstruction.cell_bounds``; CHOICE: (9) the paper knew only linear
    interpolation).  tex: the ``Texture``; cells: its ``CellBounds``.  Returns (lo, hi,
    values read).
    """
    A, interp, periodic = tex
    clo, chi = cells
    H, W = A.shape
    if not (math.isfinite(u_lo) and math.isfinite(u_hi) and math.isfinite(v_lo) and math.isfinite(v_hi)):
        u_lo, u_hi, v_lo, v_hi = 0.0, 2.0, -1.0, 2.0      # no usable box: the whole texture
    u_lo = max(u_lo, -2.0)
    u_hi = min(u_hi, 3.0)
    v_lo = max(v_lo, -2.0)
    v_hi = min(v_hi, 3.0)
    j0 = int(math.floor(u_lo * W - 0.5))
    j1 = int(math.floor(u_hi * W - 0.5))
    i0 = int(math.floor(v_lo * H - 0.5))
    i1 = int(math.floor(v_hi * H - 0.5))
    i0 = min(max(i0, -1), H - 1)
    i1 = min(max(i1, -1), H - 1)
    lo = INF
    hi = -INF
    count = 0
    if interp == BICUBIC:
        if periodic:
            if j1 - j0 + 1 >= W:
                j0, j1 = 0, W - 1
        else:
            j0 = min(max(j0, -1), W - 1)
            j1 = min(max(j1, -1), W - 1)
        for i in range(i0, i1 + 1):
            r = i + 1
            for j in range(j0, j1 + 1):
                c = _col(j, W, True) if periodic else j + 1
                a = clo[r, c]
                b = chi[r, c]
                if a < lo:
                    lo = a
                if b > hi:
                    hi = b
                count += 1
        return lo, hi, count
    r0 = _row(i0, H)
    r1 = _row(i1 + 1, H)
    if periodic:
        c0, c1 = j0, j1 + 1
        if c1 - c0 + 1 >= W:
            c0, c1 = 0, W - 1
    else:
        c0 = min(max(j0, 0), W - 1)
        c1 = min(max(j1 + 1, 0), W - 1)
    for r in range(r0, r1 + 1):
        for cj in range(c0, c1 + 1):
            a = A[r, _col(cj, W, periodic)]
            if a < lo:
                lo = a
            if a > hi:
                hi = a
            count += 1
    return lo, hi, count


@kernel
def _crossing(qa, qb, sense):
    """Does h - T change sign from qa to qb in the sense sought?  CHOICE: (12) shadow rays
    use the same probe with the caller's ``sense`` (+1: only into the solid, -1: only out of
    it, 0: either), which excludes the probe's own starting point without an epsilon."""
    if sense > 0:
        return qa > 0.0 and qb <= 0.0
    if sense < 0:
        return qa < 0.0 and qb >= 0.0
    return (qa > 0.0 and qb <= 0.0) or (qa < 0.0 and qb >= 0.0)


@kernel
def _chord_q(tex, i, j, c4, ch, s):
    """h - T on the ``Chord`` ch at s (T: the ``Texture`` tex's reconstruction inside cell
    (i, j), whose four samples are c4 = (a00, a10, a01, a11))."""
    fa, ga, ha, fb, gb, hb = ch
    a00, a10, a01, a11 = c4
    f = fa + s * (fb - fa)
    gg = ga + s * (gb - ga)
    h = ha + s * (hb - ha)
    if tex.interp == BICUBIC:
        return h - cell_value(tex.A, tex.interp, tex.periodic, i, j, f, gg)[0]
    return h - corner_value(tex.interp, a00, a10, a01, a11, f, gg)[0]


@kernel
def _bisect_chord(tex, i, j, c4, ch, lo, hi, qlo):
    """s of the sign change of h - T on [lo, hi] of the chord (qlo: its value at lo), by
    bisection to the resolution of s."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        qm = _chord_q(tex, i, j, c4, ch, mid)
        if qm != 0.0 and (qm > 0.0) == (qlo > 0.0):
            lo, qlo = mid, qm
        else:
            hi = mid
    return 0.5 * (lo + hi)


@kernel
def _chord_cuts(interp, c4, ch, nsub, cuts):
    """Cuts of the chord s in [0, 1] into parts on which the search treats h - T as
    linear (midpoint4) or monotone (bilinear, bicubic); returns their count.

    midpoint4: where the chord crosses the cell's diagonals (on each triangle both the
    surface and the chord are linear, so the root is exact); bilinear: h - T is
    quadratic in s, cut at its vertex; bicubic: ``nsub`` equal parts (CHOICE: (9)).
    """
    fa, ga, ha, fb, gb, hb = ch
    a00, a10, a01, a11 = c4
    df, dg = fb - fa, gb - ga
    cuts[0] = 0.0
    n = 1
    if interp == MIDPOINT4:
        k1, c1d = dg - df, ga - fa          # diagonal g = f
        if k1 != 0.0:
            s = -c1d / k1
            if 0.0 < s < 1.0:
                cuts[n] = s
                n += 1
        k2, c2d = dg + df, ga + fa - 1.0    # diagonal g = 1 - f
        if k2 != 0.0:
            s = -c2d / k2
            if 0.0 < s < 1.0:
                cuts[n] = s
                n += 1
        if n == 3 and cuts[1] > cuts[2]:
            cuts[1], cuts[2] = cuts[2], cuts[1]
    elif interp == BILINEAR:
        c = a00 - a10 - a01 + a11
        # h - T = q0 + q1 s + q2 s^2 along the chord
        q2 = -c * df * dg
        q1 = (hb - ha) - ((a10 - a00) * df + (a01 - a00) * dg + c * (fa * dg + ga * df))
        if q2 != 0.0:
            sv = -q1 / (2.0 * q2)
            if 0.0 < sv < 1.0:
                cuts[n] = sv
                n += 1
    else:
        for k in range(1, nsub):
            cuts[n] = k / nsub
            n += 1
    cuts[n] = 1.0
    return n + 1


@kernel(nrt=True)
def _cell_solve_chord(tex, i, j, ch, sense, q_in):
    """The final step of §4: the projected ray inside one texel (i, j), taken as the
    straight ``Chord`` ch from (fa, ga, ha) to (fb, gb, hb) in cell coordinates,
    intersected with the texel's surface (the ``Texture`` tex).  Returns (found, s, q at
    the chord's end) with s in [0, 1].

    midpoint4 (the paper's): the mid point m = mean of the four samples is synthesised;
    along the chord the triangle changes where the chord crosses a diagonal, and on
    each triangle both the surface and the chord are linear, so the root is the
    paper's linear interpolation.  bilinear and bicubic (CHOICE: (9)): the chord is cut
    into monotone parts (``_chord_cuts``) and the first sign change is bisected.

    ``q_in`` is the sign of h - T just before the chord's start as the search knows it
    (the segments already passed, or a bound: +1 above the rectangle's max, -1 below
    its min; 0 if unknown).  A chord that starts on the surface then still counts as
    the crossing it is (a ray meeting a flat texture exactly at a bound's height, where
    rounding alone decides the sign of h - T at the chord's end point).
    """
    interp = tex.interp
    c4 = corners(tex.A, i, j, tex.periodic)
    if q_in != 0.0:
        q0 = _chord_q(tex, i, j, c4, ch, 0.0)
        if _crossing(q_in, q0, sense):
            return True, 0.0, q0
    cuts = np.empty(BICUBIC_PARTS + 1)
    n = _chord_cuts(interp, c4, ch, BICUBIC_PARTS, cuts)
    s0 = cuts[0]
    q0 = _chord_q(tex, i, j, c4, ch, s0)
    for k in range(1, n):
        s1 = cuts[k]
        q1 = _chord_q(tex, i, j, c4, ch, s1)
        if _crossing(q0, q1, sense):
            if interp == MIDPOINT4:
                # linear on the triangle: the paper's linear interpolation
                if q0 == q1:
                    return True, s0, q1
                s = s0 + (s1 - s0) * (q0 / (q0 - q1))
                return True, min(max(s, s0), s1), q1
            s = _bisect_chord(tex, i, j, c4, ch, s0, s1, q0)
            return True, s, q1
        s0, q0 = s1, q1
    return False, 0.0, q0


@kernel
def _cell_solve(tex, i, j, ch, sense, q_in, q_out):
    """The chord solve of one texel (``_cell_solve_chord``) where the segment was also
    cut at its end: ``q_out`` is the sign of h - T just after the chord's end (0 if
    unknown).  Returns (found, s, q at the chord's end)."""
    found, s, q_end = _cell_solve_chord(tex, i, j, ch, sense, q_in)
    if found or q_out == 0.0:
        return found, s, q_end
    # beyond the cut the ray is on the side q_out of every height of the rectangle, so a
    # crossing there belongs to this chord's end ("continuous sheet", §4)
    if _crossing(q_end, q_out, sense):
        return True, 1.0, q_end
    return False, 0.0, q_end


# ----------------------------------------------------------------------------- search boxes (§4)

@kernel
def _unwrap(ua, ub, s_dir):
    """ub moved by a whole number of turns next to ua: the u seam (CHOICE: (8)).

    A line subtends less than half a turn seen from the axis, so the shorter way
    round is the ray's way, except within rounding of half a turn (a ray passing very
    close to the axis): there the turning direction sign((o x d)_z) decides.
    """
    du = ub - ua
    du = du - math.floor(du + 0.5)
    if s_dir != 0 and abs(du) > 0.25 and (du > 0.0) != (s_dir > 0):
        du = du + (1.0 if s_dir > 0 else -1.0)
    return ua + du


@kernel
def _endpoint_uv(kind, sp, ray, t, axis_plane, u_fixed):
    """(u, v, h) of the ``Ray`` ray's point at t (u = u_fixed in an axis plane)."""
    ox, oy, oz, dx, dy, dz = ray
    x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
    u, v, h = geo.to_uvh(kind, sp, x, y, z)
    if axis_plane:
        u = u_fixed
    return u, v, h


@kernel
def _segment_uv(kind, sp, periodic, ray, s_dir, axis_plane, ta, tb):
    """(ua, va, ub, vb): the projections of the segment's end points, u unwrapped next
    to ua across the seam.  In an axis plane (§4: "a continuous vertical trajectory
    between two points with the same u") both take the u of the segment's middle: the
    segment never holds the pole in its interior (it is split there)."""
    ox, oy, oz, dx, dy, dz = ray
    u_fix = 0.0
    if axis_plane:
        tm = 0.5 * (ta + tb)
        u_fix, _, _ = geo.to_uvh(kind, sp, ox + tm * dx, oy + tm * dy, oz + tm * dz)
    ua, va, _ = _endpoint_uv(kind, sp, ray, ta, axis_plane, u_fix)
    ub, vb, _ = _endpoint_uv(kind, sp, ray, tb, axis_plane, u_fix)
    if periodic:
        ub = _unwrap(ua, ub, s_dir)
    return ua, va, ub, vb


@kernel
def _box(kind, sp, periodic, ray, nz, s_dir, axis_plane, ta, tb):
    """(u_lo, u_hi, v_lo, v_hi, flags) of the texture-space box searched for segment [ta, tb]
    of the ``Ray`` ray.

    u is unwrapped next to the first end point (u_lo may be < 0 or u_hi > 1).
    """
    ox, oy, oz, dx, dy, dz = ray
    flags = 0
    ua, va, ub, vb = _segment_uv(kind, sp, periodic, ray, s_dir, axis_plane, ta, tb)
    u_lo, u_hi = min(ua, ub), max(ua, ub)
    v_lo, v_hi = min(va, vb), max(va, vb)
    if (kind == SPHERE or kind == CONE) and not axis_plane:
        # CHOICE: (6) the tangent test from the analytic rates (du/dt, dv/dt): u is monotone
        # along a line that misses the axis, so the sign of dv/dt decides; applied on the
        # cone too (its v is convex along a ray, so it can turn); cylinder and plane cannot.
        # §4 tangent test: tangents at both ends; dv/du of the same sign -> the box of the
        # two points is right; otherwise there is a turning point between them (case iii)
        # and the box must also hold the intersection of the two tangents.
        xa, ya, za = ox + ta * dx, oy + ta * dy, oz + ta * dz
        xb, yb, zb = ox + tb * dx, oy + tb * dy, oz + tb * dz
        dua, dva = _rates(kind, sp, xa, ya, za, dx, dy, dz, nz)
        dub, dvb = _rates(kind, sp, xb, yb, zb, dx, dy, dz, nz)
        if dva * dvb < 0.0:
            flags |= F_TURNING_POINT
            # a + lam (dua, dva) = b + mu (dub, dvb)
            det = dua * (-dvb) + dub * dva
            ok = False
            if det != 0.0 and det == det:
                lam = ((ub - ua) * (-dvb) + dub * (vb - va)) / det
                xu, xv = ua + lam * dua, va + lam * dva
                if lam >= 0.0 and xu == xu and xv == xv and abs(xu - ua) <= 1.0:
                    ok = True
                    u_lo, u_hi = min(u_lo, xu), max(u_hi, xu)
                    v_lo, v_hi = min(v_lo, xv), max(v_hi, xv)
            if not ok:
                # CHOICE: (6) parallel (or diverging) tangents: extend to the edge of the map
                # in the direction the trajectory turns towards.
                if dva > 0.0:
                    v_hi = 1.0
                else:
                    v_lo = 0.0
    if kind == SPHERE:
        v_lo = max(v_lo, 0.0)
        v_hi = min(v_hi, 1.0)
    if periodic and math.floor(u_lo) != math.floor(u_hi):
        flags |= F_SEAM
    return u_lo, u_hi, v_lo, v_hi, flags


@kernel
def _u_edge_t(kind, sp, ray, x_edge, W):
    """t where the ``Ray`` ray crosses the texel column edge x = u W - 1/2 = x_edge (a
    plane through the axis, or a plane x = const for the plane: linear in t)."""
    ox, oy, oz, dx, dy, dz = ray
    u_e = (x_edge + 0.5) / W
    if kind == PLANE:
        if dx == 0.0:
            return np.nan
        return ((u_e - 0.5) * sp[0] - ox) / dx
    phi = TWO_PI * u_e
    nx, ny = -math.sin(phi), math.cos(phi)
    den = nx * dx + ny * dy
    if den == 0.0:
        return np.nan
    return -(nx * ox + ny * oy) / den


@kernel
def _v_edge_t(kind, sp, ray, ta, tb, ya, y_edge, H):
    """t in (ta, tb) where the ``Ray`` ray crosses the texel row edge y = v H - 1/2 = y_edge,
    by bisection (v is taken as monotone between the two end points)."""
    ox, oy, oz, dx, dy, dz = ray
    side = ya < y_edge
    lo, hi = ta, tb
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        _, v, _ = geo.to_uvh(kind, sp, ox + mid * dx, oy + mid * dy, oz + mid * dz)
        if (v * H - 0.5 < y_edge) == side:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ----------------------------------------------------------------------------- one ray

@kernel
def _bound_height(kind, sp, shell, ray, t, o1, o2, i1, i2):
    """The ``Ray`` ray's height at t: exactly the bound's height where t is on a bounding
    volume (o1, o2: the outer one's, at ``shell.hi``; i1, i2: the inner one's, at
    ``shell.lo``).  CHOICE: (14) end points on a bounding volume carry the bound's height
    exactly (and the search keeps the sign of h - T at its frontier, ``q_front``)."""
    if t == o1 or t == o2:
        return shell.hi
    if t == i1 or t == i2:
        return shell.lo
    ox, oy, oz, dx, dy, dz = ray
    return geo.height(kind, sp, ox + t * dx, oy + t * dy, oz + t * dz)


RECENTRE_RATIO = 1024.0
"""Shift the ray's origin before solving the shell and domain quadratics when the ray passes at
least this many times closer to the local origin than it starts (see ``_pieces``)."""


@kernel
def _pieces(kind, sp, shell, ray, t_min, t_max, out):
    """``_pieces_at`` solved from the ray's point nearest the local origin when the ray starts far
    away, with every t shifted back.

    The quadratics of the bounds have coefficients ~|o|^2; a ray that starts 2.4e11 away and
    passes by a cone of size 1 loses all the bits of its roots to cancellation (a "piece" on the
    zero-thickness shell of a constant map came out 2464 units off the surface, giving hits with
    v = 1439).  From the nearest point, o' = o + tc d, the coefficients are ~|o'|^2 and the roots
    are good to |o'| eps; t = tc + t' adds one rounding of tc (found by the pbrt reintersection
    test, tests/test_peer_suites.py).  Rays that start near the object are solved as they are.
    shell: the ``Bounds`` (T_min, T_max); ray: the ``Ray``.
    """
    ox, oy, oz, dx, dy, dz = ray
    dd = dx * dx + dy * dy + dz * dz
    tc = -(ox * dx + oy * dy + oz * dz) / dd if dd > 0.0 else 0.0
    px, py, pz = ox + tc * dx, oy + tc * dy, oz + tc * dz
    far = (ox * ox + oy * oy + oz * oz) > RECENTRE_RATIO * RECENTRE_RATIO * (px * px + py * py + pz * pz)
    if not (far and math.isfinite(tc)):
        return _pieces_at(kind, sp, shell, ray, t_min, t_max, out)
    n, flags = _pieces_at(kind, sp, shell, Ray(px, py, pz, dx, dy, dz), t_min - tc, t_max - tc, out)
    for k in range(n):
        out[k, P_T0] = max(out[k, P_T0] + tc, t_min)
        out[k, P_T1] = min(out[k, P_T1] + tc, t_max)
    return n, flags


@kernel(nrt=True)
def _pieces_at(kind, sp, shell, ray, t_min, t_max, out):
    """The ``Ray`` ray's pieces inside shell and domain, split where its height is lowest.

    out: (MAX_PIECES, P_COLS) rows (t0, t1, code, h0, h1, s0, s1) (columns P_T0 .. P_S1);
    returns (count, flags).  An
    end on a bounding volume carries that bound's height exactly (H on the outer, D on
    the inner bound, as in §4), other ends the ray's computed height there.  s0 / s1:
    the sign of h - T just outside the piece's start / end where a bound makes it known
    (+1 outside the outer bound, -1 inside the inner bound), else 0.  Pieces may have
    zero length (a shell of zero thickness: a constant texture).
    """
    ox, oy, oz, dx, dy, dz = ray
    t_lo_h, t_hi_h = shell
    flags = 0
    o1, o2 = geo.sublevel(kind, sp, ox, oy, oz, dx, dy, dz, t_hi_h)    # outer bound (H)
    if not (o1 <= o2):
        return 0, flags
    i1, i2 = geo.sublevel(kind, sp, ox, oy, oz, dx, dy, dz, t_lo_h)    # inner bound (D)
    sh = np.empty((2, 2))
    ns = 0
    if not (i1 <= i2):
        sh[0, 0], sh[0, 1] = o1, o2
        ns = 1
        if kind != PLANE:
            flags |= F_SILHOUETTE
    else:
        sh[0, 0], sh[0, 1] = o1, min(i1, o2)
        sh[1, 0], sh[1, 1] = max(i2, o1), o2
        ns = 2
    # CHOICE: (10) the search runs on the ray's parts inside the shell *and* the surface's
    # domain (open ends, the plane's edges); any sign change of h - T there is a hit (the
    # surface is an open sheet, so a cylinder can be hit from inside)
    d1a, d1b, d2a, d2b = geo.domain_intervals(kind, sp, ox, oy, oz, dx, dy, dz)
    dom = np.empty((2, 2))
    dom[0, 0], dom[0, 1], dom[1, 0], dom[1, 1] = d1a, d1b, d2a, d2b
    ts = geo.height_argmin(kind, sp, ox, oy, oz, dx, dy, dz)
    n = 0
    for a in range(ns):
        for b in range(2):
            lo = max(sh[a, 0], dom[b, 0])
            hi = min(sh[a, 1], dom[b, 1])
            if dom[b, 0] > dom[b, 1]:
                continue
            if dom[b, 0] > sh[a, 0] or dom[b, 1] < sh[a, 1]:
                if lo < hi and lo < t_max and hi > t_min:
                    flags |= F_OPEN_END
            if lo < t_min:
                lo = t_min
                if hi > t_min:
                    flags |= F_INSIDE_SHELL
            hi = min(hi, t_max)
            if not (lo <= hi and math.isfinite(lo) and math.isfinite(hi)):
                continue
            s0 = 1.0 if lo == o1 else (-1.0 if lo == i2 else 0.0)
            s1 = -1.0 if hi == i1 else (1.0 if hi == o2 else 0.0)
            h0 = _bound_height(kind, sp, shell, ray, lo, o1, o2, i1, i2)
            h1 = _bound_height(kind, sp, shell, ray, hi, o1, o2, i1, i2)
            # §4: split at the closest approach to the inner bound, front half first
            if ts == ts and lo < ts < hi and n + 2 <= MAX_PIECES:
                hs = geo.height(kind, sp, ox + ts * dx, oy + ts * dy, oz + ts * dz)
                out[n, P_T0], out[n, P_T1], out[n, P_CODE], out[n, P_H0], out[n, P_H1] = lo, ts, 1.0, h0, hs
                out[n, P_S0], out[n, P_S1] = s0, 0.0
                out[n + 1, P_T0], out[n + 1, P_T1], out[n + 1, P_CODE] = ts, hi, 2.0
                out[n + 1, P_H0], out[n + 1, P_H1] = hs, h1
                out[n + 1, P_S0], out[n + 1, P_S1] = 0.0, s1
                n += 2
            elif n < MAX_PIECES:
                out[n, P_T0], out[n, P_T1], out[n, P_CODE], out[n, P_H0], out[n, P_H1] = lo, hi, 0.0, h0, h1
                out[n, P_S0], out[n, P_S1] = s0, s1
                n += 1
    # grazing: the ray's lowest height near a bound (the one definition, idm.tolerances)
    if n > 0 and geo.grazes_bound(kind, sp, ox, oy, oz, dx, dy, dz):
        flags |= F_GRAZING
    # sort by t0 (pieces of different shell parts can interleave with domain parts)
    for a in range(1, n):
        k = a
        while k > 0 and out[k - 1, P_T0] > out[k, P_T0]:
            for c in range(P_COLS):
                out[k - 1, c], out[k, c] = out[k, c], out[k - 1, c]
            k -= 1
    return n, flags


@kernel(nrt=True)
def _search_ray(kind, sp, tex, cells, shell, ray, t_min, t_max, sense, max_nodes, ev):
    """The paper's search for the ``Ray`` ray over the ``Texture`` tex (its ``CellBounds``
    cells, its ``Bounds`` shell) on (t_min, t_max).  Returns (t, u, v, flags, steps,
    n_events)."""
    A, interp, periodic = tex
    t_lo_h, t_hi_h = shell
    ox, oy, oz, dx, dy, dz = ray
    H, W = A.shape
    nev = 0
    if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(oz)
            and math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz)):
        return INF, np.nan, np.nan, 0, 0, nev
    if dx == 0.0 and dy == 0.0 and dz == 0.0:
        return INF, np.nan, np.nan, 0, 0, nev
    pieces = np.empty((MAX_PIECES, P_COLS))
    npieces, flags = _pieces(kind, sp, shell, ray, t_min, t_max, pieces)
    steps = 0
    # §4 "rays in a plane containing the axis": (o x d)_z = 0.  CHOICE: (7) "close to it" is
    # taken as "its sign is not determined by the arithmetic" (|n_z| within the rounding
    # error of its two products); otherwise the tangent machinery is well conditioned.
    nz = ox * dy - oy * dx
    axis_plane = periodic and abs(nz) <= AXIS_PLANE_ULPS * EPS * (abs(ox * dy) + abs(oy * dx))
    s_dir = 0 if axis_plane else (1 if nz > 0.0 else -1)
    if axis_plane and npieces > 0:
        flags |= F_AXIS_PLANE
    # closest approach to the axis (for the pole split and the through-axis flag)
    axy = dx * dx + dy * dy
    t_axis = -(ox * dx + oy * dy) / axy if axy > 0.0 else np.nan
    if kind == SPHERE and t_axis == t_axis:
        px, py, pz = ox + t_axis * dx, oy + t_axis * dy, oz + t_axis * dz
        rho_a = math.hypot(px, py)
        rad = math.hypot(rho_a, pz)
        for p in range(npieces):
            if pieces[p, P_T0] <= t_axis <= pieces[p, P_T1]:
                if rho_a <= rad * math.sin(0.5 * math.pi / H):
                    flags |= F_THROUGH_AXIS
    st_a = np.empty(STACK_SIZE)
    st_b = np.empty(STACK_SIZE)
    st_lo = np.empty(STACK_SIZE)
    st_hi = np.empty(STACK_SIZE)
    st_ha = np.empty(STACK_SIZE)
    st_hb = np.empty(STACK_SIZE)
    st_d = np.empty(STACK_SIZE, np.int64)
    st_s = np.empty(STACK_SIZE, np.bool_)
    nodes = 0
    q_front = 0.0
    for p in range(npieces):
        nev = R.record(ev, nev, EV_PIECE, pieces[p, P_CODE], 0, p, pieces[p, P_T0], pieces[p, P_T1],
                       NO_PLACE, (t_lo_h, t_hi_h), (0.0, 0.0), (0.0, 0))
        # the root segment HD: bounds a priori [T_min, T_max], nothing to scan
        top = 0
        # a piece ending on the inner bound (outer bound) has the ray below (above) every
        # height just after it: a sign marker at its end, like a cut segment's
        if pieces[p, P_S1] != 0.0:
            st_a[top], st_d[top], st_lo[top] = pieces[p, P_T1], -1, pieces[p, P_S1]
            top += 1
        st_a[top], st_b[top], st_lo[top], st_hi[top] = pieces[p, P_T0], pieces[p, P_T1], t_lo_h, t_hi_h
        st_d[top], st_s[top] = 0, True
        st_ha[top], st_hb[top] = pieces[p, P_H0], pieces[p, P_H1]
        top += 1
        # CHOICE: (14) q_front: the sign of h - T just before the next segment in t order
        # (segments are visited in t order and tile the piece).  It decides crossings that rounding puts
        # exactly on a segment's start (flat textures at a bound's height).  Outside the
        # outer bound the ray is above the surface, inside the inner bound below it.
        if p == 0 or pieces[p, P_T0] != pieces[p - 1, P_T1] or pieces[p, P_S0] != 0.0:
            q_front = pieces[p, P_S0]
        while top > 0:
            top -= 1
            ta, tb, lo, hi, depth, scanned = st_a[top], st_b[top], st_lo[top], st_hi[top], st_d[top], st_s[top]
            ha, hb = st_ha[top], st_hb[top]
            if depth < 0:
                # marker: the part of a segment cut off at its end (beyond the rectangle's
                # bounds) has been passed; a sign change there is a crossing at the cut
                if _crossing(q_front, lo, sense) and t_min < ta < t_max:
                    u, v, _ = geo.to_uvh(kind, sp, ox + ta * dx, oy + ta * dy, oz + ta * dz)
                    nev = R.record(ev, nev, EV_HIT, 1, 0, p, ta, ta, (u, u, v, v), (lo, lo), (0.0, 0.0), (0.0, 0))
                    return ta, u, v, flags, steps, nev
                q_front = lo
                continue
            nodes += 1
            # CHOICE: (11) termination: a budget of nodes per ray, and at most MAX_DEPTH levels
            # (below); either sets BUDGET_EXHAUSTED
            if nodes > max_nodes:
                flags |= F_BUDGET
                nev = R.record(ev, nev, EV_BUDGET, 0, depth, p, ta, tb, NO_PLACE, (lo, hi), (0.0, 0.0), (0.0, 0))
                return INF, np.nan, np.nan, flags, steps, nev
            steps += 1
            if not scanned:
                bu0, bu1, bv0, bv1, bfl = _box(kind, sp, periodic, ray, nz, s_dir, axis_plane, ta, tb)
                flags |= bfl
                if kind == SPHERE and (bv0 <= 0.5 / H or bv1 >= 1.0 - 0.5 / H):
                    flags |= F_POLE
                lo, hi, cnt = _scan(tex, cells, bu0, bu1, bv0, bv1)
                steps += cnt
                nev = R.record(ev, nev, EV_SCAN, bfl, depth, p, ta, tb,
                               (bu0, bu1, bv0, bv1), (lo, hi), (ha, hb), (0.0, cnt))
            # §4: an intersection is possible on the segment only if (CHOICE: (3)) the ray's
            # heights on it overlap [min, max] of its rectangle (on a descending segment this is the paper's
            # "the height for M is not greater than the max").
            r_lo, r_hi = min(ha, hb), max(ha, hb)
            if r_lo > hi or r_hi < lo:
                q_new = 1.0 if r_lo > hi else -1.0
                if _crossing(q_front, q_new, sense) and t_min < ta < t_max:
                    u, v, _ = geo.to_uvh(kind, sp, ox + ta * dx, oy + ta * dy, oz + ta * dz)
                    nev = R.record(ev, nev, EV_HIT, 2, depth, p, ta, ta,
                                   (u, u, v, v), (lo, hi), (ha, hb), (0.0, 0))
                    return ta, u, v, flags, steps, nev
                q_front = q_new
                nev = R.record(ev, nev, EV_REJECT, 0, depth, p, ta, tb, NO_PLACE, (lo, hi), (ha, hb), (0.0, 0))
                continue
            # §4: "the values min, max are now used to establish new bounding volumes":
            # CHOICE: (4) the segment is cut to where the ray lies between them, never
            # extended beyond it.
            dec = ha >= hb
            na, nb = ta, tb
            if dec:
                if ha > hi:
                    na, ha = _level_t(kind, sp, ray, hi, ta, tb, True), hi
                if hb < lo:
                    nb, hb = _level_t(kind, sp, ray, lo, ta, tb, True), lo
            else:
                if ha < lo:
                    na, ha = _level_t(kind, sp, ray, lo, ta, tb, False), lo
                if hb > hi:
                    nb, hb = _level_t(kind, sp, ray, hi, ta, tb, False), hi
            if nb < na:
                nb = na
            if na > ta:
                q_new = 1.0 if dec else -1.0
                if _crossing(q_front, q_new, sense) and t_min < ta < t_max:
                    u, v, _ = geo.to_uvh(kind, sp, ox + ta * dx, oy + ta * dy, oz + ta * dz)
                    nev = R.record(ev, nev, EV_HIT, 3, depth, p, ta, ta,
                                   (u, u, v, v), (lo, hi), (ha, hb), (0.0, 0))
                    return ta, u, v, flags, steps, nev
                q_front = q_new
            ua, va, ub, vb = _segment_uv(kind, sp, periodic, ray, s_dir, axis_plane, na, nb)
            nev = R.record(ev, nev, EV_REFINE, 0, depth, p, na, nb, (ua, ub, va, vb), (lo, hi), (ha, hb), (0.0, 0))
            # CHOICE: (1) texture space: u in [0, 1) per turn (the jump at a pole is 1/2), and
            # the final texel is a cell of the reconstruction, bounded by four samples (cell j
            # spans x = u W - 1/2 in [j, j + 1])
            xa, ya = ua * W - 0.5, va * H - 0.5
            xb, yb = ub * W - 0.5, vb * H - 0.5
            # cells of the two end points; a point within CELL_TOL of a texel edge belongs
            # to both texels (rounding must not make one texel look like two)
            j_lo = np.floor(min(xa, xb) + CELL_TOL)
            j_hi = np.floor(max(xa, xb) - CELL_TOL)
            i_lo = min(max(np.floor(min(ya, yb) + CELL_TOL), -1.0), H - 1.0)
            i_hi = min(max(np.floor(max(ya, yb) - CELL_TOL), -1.0), H - 1.0)
            if not periodic:
                j_lo = min(max(j_lo, -1.0), W - 1.0)
                j_hi = min(max(j_hi, -1.0), W - 1.0)
            one_texel = j_hi <= j_lo and i_hi <= i_lo
            # a vertical trajectory through a pole jumps by half a turn inside the segment:
            # its end points are not in one texel whatever their (fixed) u says
            pole_inside = kind == SPHERE and axis_plane and t_axis == t_axis and na < t_axis < nb
            if pole_inside:
                one_texel = False
            ja, ia = j_lo, i_lo
            tm = 0.5 * (na + nb)
            stuck = not (na < tm < nb)
            if one_texel or depth >= MAX_DEPTH or stuck:
                # §4 final step: both end points in one texel (or no progress possible:
                # the result is flagged as unreliable; CHOICE: (11) at the depth limit the
                # chord is solved in the first end point's texel)
                if not one_texel:
                    flags |= F_BUDGET
                fa = min(max(xa - ja, 0.0), 1.0)
                ga = min(max(ya - ia, 0.0), 1.0)
                fb = min(max(xb - ja, 0.0), 1.0)
                gb = min(max(yb - ia, 0.0), 1.0)
                q_out = 0.0
                if nb < tb:
                    q_out = -1.0 if dec else 1.0
                found, s, q_end = _cell_solve(tex, int(ia), int(ja), Chord(fa, ga, ha, fb, gb, hb), sense,
                                              q_front, q_out)
                if q_end != 0.0:
                    q_front = 1.0 if q_end > 0.0 else -1.0
                if q_out != 0.0:
                    q_front = q_out
                steps += 4
                t_hit = na + s * (nb - na)
                nev = R.record(ev, nev, EV_FINAL, 0, depth, p, na, nb,
                               (ia, ja, s, 1.0 if found else 0.0), (lo, hi), (ha, hb), (t_hit, 4))
                if found and t_min < t_hit < t_max:
                    u = ua + s * (ub - ua)
                    v = va + s * (vb - va)
                    if periodic:
                        u = geo.wrap_u(u)
                    if kind == SPHERE:
                        v = min(max(v, 0.0), 1.0)
                    nev = R.record(ev, nev, EV_HIT, 0, depth, p, t_hit, t_hit,
                                   (u, u, v, v), (lo, hi), (ha, hb), (s, 0))
                    return t_hit, u, v, flags, steps, nev
                continue
            # §4: the mid point M on the middle offset surface; on the sphere the equator is
            # taken as the mid point when the end points straddle it (case iv), and a
            # vertical trajectory is split at the pole it passes (the u jump).
            reason = SPLIT_MIDDLE
            za, zb = oz + na * dz, oz + nb * dz
            hm = 0.5 * (ha + hb)      # CHOICE: (5) M half-way between the segment's end heights
            t_edge = np.nan
            if j_hi - j_lo <= 1.0 and i_hi - i_lo <= 1.0:
                # CHOICE: (13) end points in neighbouring texels.  Taken literally, the recursion
                # would halve the height range ~50 times onto the shared texel edge (a
                # segment straddling it never lies in one texel); its limit is the ray cut
                # at the edge with each part solved in its own texel.  So, as the paper
                # does with the equator, M is taken on the edge.
                if j_hi > j_lo:
                    t_edge = _u_edge_t(kind, sp, ray, j_hi, W)
                else:
                    t_edge = _v_edge_t(kind, sp, ray, na, nb, ya, i_hi, H)
            if kind == SPHERE and za * zb < 0.0 and (na < -oz / dz < nb):
                tm = -oz / dz
                reason = SPLIT_EQUATOR
                flags |= F_EQUATOR
            elif pole_inside:
                tm = t_axis
                reason = SPLIT_POLE
                flags |= F_POLE | F_THROUGH_AXIS
            elif t_edge == t_edge and na < t_edge < nb:
                tm = t_edge
                reason = SPLIT_TEXEL
            else:
                tmm = _level_t(kind, sp, ray, hm, na, nb, ha >= hb)
                if na < tmm < nb:
                    tm = tmm
                else:
                    reason = SPLIT_T   # CHOICE: (5) constant height: M half-way in t
            if reason != SPLIT_MIDDLE:
                hm = geo.height(kind, sp, ox + tm * dx, oy + tm * dy, oz + tm * dz)
                # keep the heights monotone along the segment despite rounding
                hm = min(max(hm, min(ha, hb)), max(ha, hb))
            nev = R.record(ev, nev, EV_SPLIT, reason, depth, p, na, nb, NO_PLACE, (lo, hi), (ha, hb), (tm, 0))
            if top + 3 > STACK_SIZE:
                flags |= F_BUDGET
                continue
            if nb < tb:
                st_a[top], st_d[top], st_lo[top] = nb, -1, (-1.0 if dec else 1.0)
                top += 1
            # push MD then HM: HM (the part nearer the ray's origin) is searched first
            # (CHOICE: (2) the half nearer the origin first: HM on every descending segment)
            st_a[top], st_b[top], st_lo[top], st_hi[top], st_d[top], st_s[top] = tm, nb, lo, hi, depth + 1, False
            st_ha[top], st_hb[top] = hm, hb
            top += 1
            st_a[top], st_b[top], st_lo[top], st_hi[top], st_d[top], st_s[top] = na, tm, lo, hi, depth + 1, False
            st_ha[top], st_hb[top] = ha, hm
            top += 1
    return INF, np.nan, np.nan, flags, steps, nev


# ----------------------------------------------------------------------------- drivers

@parallel_kernel
def trace_batch(kind, sp, tex, cells, shell, rays, max_nodes, workers, out):
    """Every ray of the ``Rays`` rays independently, results into the ``Results`` out;
    rays dealt round-robin to ``workers`` threads (``idm._numba_config.interleaved_workers``):
    results do not depend on the thread count."""
    O, D, t_min, t_max, sense = rays
    out_t, out_u, out_v, out_flags, out_steps = out
    n = O.shape[0]
    ev = np.empty((0, N_EV))
    nt = max(1, min(workers, n))
    for w in prange(nt):
        for k in range(w, n, nt):
            out_t[k], out_u[k], out_v[k], out_flags[k], out_steps[k], _ = _search_ray(
                kind, sp, tex, cells, shell, Ray(O[k, 0], O[k, 1], O[k, 2], D[k, 0], D[k, 1], D[k, 2]),
                t_min[k], t_max[k], sense[k], max_nodes, ev)


@kernel(nrt=True)
def trace_one(kind, sp, tex, cells, shell, o, d, t_min, t_max, sense, max_nodes, ev):
    """One ray (origin o, direction d: (3,) arrays) with its events recorded into ``ev``
    (rows beyond its length are dropped)."""
    return _search_ray(kind, sp, tex, cells, shell, Ray(o[0], o[1], o[2], d[0], d[1], d[2]), t_min, t_max,
                       sense, max_nodes, ev)
