"""numba kernels of the ``minmax`` method (private; see ``idm.search.minmax``).

Per ray, in the object's local frame:

1. recentre the ray at its closest approach to the shell's ball centre (well
   conditioned quadratics) and clip it to the shell and the domain
   (``idm.surfaces._kernels.shell_intervals``: at most 3 t intervals);
2. front-to-back subdivision with an explicit stack (each entry caches the point
   records and g of its two ends, so a split costs one new point): a popped
   segment ``[a, b]`` gets its exact height interval and conservative (u, v)
   extent (``idm.surfaces._kernels.segment_extent_line``; what depends on the line
   alone is computed once per ray); the texel cells it may touch give the min/max of T from the min-max pyramid (``_pyramid_range``) or, when they
   are at most 2 x 2, first those cells' level-0 bounds (``_level_range``) and
   then the bounds of the reconstruction over the segment's sub-rectangle of
   each cell (``_subrect_values``: exact for bilinear and midpoint4, the
   Bernstein net of the reparametrised sub-patch for bicubic, from cell
   coefficients cached per batch, ``_cached_coeffs``), which shrink with the
   segment.  Segments whose height interval misses the T
   interval are discarded, the rest split at the middle.  The middle's record is
   ``point_record_fast``'s (no libm; bounds only, padded for) unless the segment
   spans at most ``NEAR_CELLS + 1`` cells a side, where its halves will want g at
   their ends: then the exact record and g from it.  A camera ray's pieces start and
   end with fast records too (shadow rays: exact ones and g, wanted at once).  g at
   an end with a fast record is evaluated by ``_g`` (``to_uvh``'s numbers) when
   wanted.  A ray that starts on
   the surface it leaves (``sense`` != 0: shadow rays) pushes the spine of halves
   towards its origin in one go (the same segments, without popping their parents);
   Shadow rays (``any_hit``) stop as soon as g changes sign in the sense sought
   between a segment's start and its end or its piece's end (g known at both) where
   g is provably continuous (``_continuous_g``): a root lies there by intermediate
   values, so the ray is blocked, with no need to find where;
3. in at most 2 x 2 cells, an interval bound of g'(t) = h' - T_u u' - T_v v'
   (``_subrect_slopes``, ``idm.surfaces._kernels.segment_rates``) that excludes 0 proves g
   monotone on the segment: its only possible root is then bracketed by a sign
   change of g at the ends and solved (``_solve``: Illinois regula falsi with a
   bisection safeguard) to the tolerance on t, or to a trial point that the bound's
   least |g'| places within half the tolerance of the root.  Where the bound contains 0, the
   lines through g(a), g(b) with the extreme slopes bound g (mean-value form,
   ``_slope_envelope_excludes``); a segment neither excluded nor monotone is split,
   down to the tolerance, where it counts only if g changes sign across it (a
   double root or a feature thinner than the tolerance is not a crossing, as for
   the brute-force oracle).

g(t) = h(X(t)) - T(u(X(t)), v(X(t))) with the exact reconstruction throughout;
no linearisation.  A root counts only where (u, v) lies in the domain.
``trace_batch`` runs rays in parallel (chunks of ``CHUNK``); ``trace_one`` runs one
ray and logs every decision (the event format of ``_kernels_records``, named in
``minmax.trace_ray``).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import prange
from numba.cpython.unsafe.numbers import leading_zeros

from idm._numba_config import chunk_rows, dealt_chunks, kernel, parallel_kernel
from idm.hits import BUDGET_EXHAUSTED

from idm.surfaces import _kernels as geo
from idm.tolerances import CLIP_PAD_REL, EPS, T_FLOOR_ULPS
from idm.texture._kernels import BICUBIC, BILINEAR, bicubic_columns, corners, row_index, value

from . import _kernels_records as R
from ._kernels_records import Ray

STACK = 256
CHUNK = 64
NEAR_CELLS = 3      # a split of a segment over at most 4 x 4 cells records its middle exactly
INF = np.inf

Pyramid = namedtuple("Pyramid", "lo hi offsets rows cols")
Pyramid.__doc__ = """The min-max pyramid (``idm.search.minmax.MinMaxPrepared``): flat float32 lo, hi;
level L at ``offsets[L]``, shaped ``(rows[L], cols[L])``."""
Search = namedtuple("Search", "tol max_steps any_hit")
Search.__doc__ = """What every ray of a batch shares: the tolerance on t, the step budget and
whether only the existence of a root is wanted (``_trace_ray``)."""
Work = namedtuple("Work", "S ivl Cc ck Wk E")
Work.__doc__ = """A thread's scratch arrays (``new_work``): the segment stack, the pieces, the
bicubic coefficient cache and two 4 x 4 work arrays."""
End = namedtuple("End", "t u v h rho g")
End.__doc__ = """A segment end: t, its point record (u, v, h, rho) and g there (NaN until
evaluated)."""

# columns of the segment stack S (STACK, S_COLS): the two ends' records and g at both
(S_A, S_UA, S_VA, S_HA, S_RA, S_B, S_UB, S_VB, S_HB, S_RB, S_GA, S_GB) = range(12)
S_COLS = 12
# columns of the pieces ivl (8, IV_COLS): the piece (``shell_intervals``) and its ends' records
(IV_A, IV_B, IV_UA, IV_VA, IV_HA, IV_RA, IV_UB, IV_VB, IV_HB, IV_RB) = range(10)
IV_COLS = 10

# Catmull-Rom weights in the power basis: weight of sample k (-1..2) = sum_p CR[k, p] t^p
_CR = np.array([[0.0, -0.5, 1.0, -0.5],
                [1.0, 0.0, -2.5, 1.5],
                [0.0, 0.5, 2.0, -1.5],
                [0.0, 0.0, -0.5, 0.5]])
_BINOM = np.array([[1.0, 0.0, 0.0, 0.0],
                   [1.0, 1.0, 0.0, 0.0],
                   [1.0, 2.0, 1.0, 0.0],
                   [1.0, 3.0, 3.0, 1.0]])


# --------------------------------------------------------------------------- cell bounds

@kernel(inline="always")
def _ceil_log2(n):
    """The least L with 2^L >= n (n >= 1): the bit length of n - 1, by one count of
    leading zeros (not a loop of L steps, whose exit depends on the data)."""
    return 64 - np.int64(leading_zeros(np.uint64(n - 1)))


@kernel(inline="always")
def _pyramid_range(pyr, r0, r1, c0, nc, periodic):
    """(min, max) of the level-0 cell bounds over rows r0..r1 and nc columns from c0
    (wrapping on periodic textures) of the ``Pyramid`` pyr, from the coarsest level
    that keeps the query to a few nodes (short side <= 2 nodes, long side <= 5)."""
    plo, phi, loff, lrows, lcols = pyr
    C0 = lcols[0]
    nr = r1 - r0 + 1
    if periodic and nc >= C0:
        c0, nc = 0, C0
    big, small = max(nr, nc), min(nr, nc)
    L = max(_ceil_log2(small), _ceil_log2(big) - 2)
    L = min(L, loff.shape[0] - 1)
    return _level_range(plo, phi, loff[L], lcols[L], L, C0, r0, r1, c0, nc)


@kernel(inline="always")
def _level_range(plo, phi, off, cols, L, C0, r0, r1, c0, nc):
    """(min, max) of pyramid level L's nodes over the level-0 cells rows r0..r1 and nc
    columns from c0 (those past the last column wrap to the first)."""
    lo, hi = INF, -INF
    rr0, rr1 = r0 >> L, r1 >> L
    if c0 + nc <= C0:
        p0a, p1a, p0b, p1b = c0, c0 + nc - 1, 0, -1
    else:
        p0a, p1a, p0b, p1b = c0, C0 - 1, 0, c0 + nc - 1 - C0
    for r in range(rr0, rr1 + 1):
        base = off + r * cols
        for c in range(p0a >> L, (p1a >> L) + 1):
            lo = min(lo, plo[base + c])
            hi = max(hi, phi[base + c])
        if p1b >= p0b:
            for c in range(p0b >> L, (p1b >> L) + 1):
                lo = min(lo, plo[base + c])
                hi = max(hi, phi[base + c])
    return lo, hi


@kernel
def _bicubic_coeffs(A, periodic, i, j, C):
    """C[p, q]: T(f, g) = sum C[p, q] g^p f^q on cell (i, j) (Catmull-Rom)."""
    H, W = A.shape
    c0, c1, c2, c3 = bicubic_columns(j, W, periodic)
    for a in range(4):
        r = row_index(i + a - 1, H)
        s0 = A[r, c0]
        s1 = A[r, c1]
        s2 = A[r, c2]
        s3 = A[r, c3]
        for q in range(4):
            C[a, q] = _CR[0, q] * s0 + _CR[1, q] * s1 + _CR[2, q] * s2 + _CR[3, q] * s3
    # along g: rows of C are sample rows a; mix into powers p (in place via columns)
    for q in range(4):
        r0, r1, r2, r3 = C[0, q], C[1, q], C[2, q], C[3, q]
        for p in range(4):
            C[p, q] = 0.0 + _CR[0, p] * r0 + _CR[1, p] * r1 + _CR[2, p] * r2 + _CR[3, p] * r3


@kernel(inline="always")
def _cached_coeffs(A, periodic, i, j, Cc, ck):
    """Slot k of the cell (i, j)'s ``_bicubic_coeffs`` in the cache ``Cc[k]`` (4 slots,
    keys ``ck[k] = (i, j)``; filled on a miss).  The slot is fixed by the parities of i
    and j, so the (at most) 2 x 2 cells of one segment never evict each other; the
    coefficients depend on the texture and (i, j) only, so the cache lives as long as
    its caller's batch of rays of one object, whatever the thread count."""
    k = (i & 1) * 2 + (j & 1)
    if ck[k, 0] != i or ck[k, 1] != j:
        _bicubic_coeffs(A, periodic, i, j, Cc[k])
        ck[k, 0] = i
        ck[k, 1] = j
    return k


@kernel
def _poly_range(C, ng, nf, g0, dg, f0, df, Wk):
    """Range of sum_{p<=ng, q<=nf} C[p, q] g^p f^q over [g0, g0+dg] x [f0, f0+df],
    bounded by the tensor Bernstein coefficients of the reparametrised patch."""
    # reparametrise and convert along f (rows p)
    for p in range(ng + 1):
        for k in range(nf + 1):
            s = 0.0
            for q in range(k, nf + 1):
                s += C[p, q] * _BINOM[q, k] * f0 ** (q - k)
            Wk[p, k] = s * df ** k
        # power -> Bernstein, degree nf: b_i = sum_{k<=i} binom(i,k)/binom(nf,k) c_k
        b0 = Wk[p, 0]
        if nf == 3:
            c1, c2, c3 = Wk[p, 1], Wk[p, 2], Wk[p, 3]
            Wk[p, 1] = b0 + c1 / 3.0
            Wk[p, 2] = b0 + 2.0 * c1 / 3.0 + c2 / 3.0
            Wk[p, 3] = b0 + c1 + c2 + c3
        elif nf == 2:
            c1, c2 = Wk[p, 1], Wk[p, 2]
            Wk[p, 1] = b0 + c1 / 2.0
            Wk[p, 2] = b0 + c1 + c2
    lo, hi = INF, -INF
    for k in range(nf + 1):
        # along g (column k)
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        e3 = 0.0
        for m in range(ng + 1):
            s = 0.0
            for p in range(m, ng + 1):
                s += Wk[p, k] * _BINOM[p, m] * g0 ** (p - m)
            s *= dg ** m
            if m == 0:
                e0 = s
            elif m == 1:
                e1 = s
            elif m == 2:
                e2 = s
            else:
                e3 = s
        if ng == 3:
            bs = (e0, e0 + e1 / 3.0, e0 + 2.0 * e1 / 3.0 + e2 / 3.0, e0 + e1 + e2 + e3)
        else:
            bs = (e0, e0 + e1 / 2.0, e0 + e1 + e2, e0 + e1 + e2)
        for x in bs:
            lo = min(lo, x)
            hi = max(hi, x)
    return lo, hi


@kernel(inline="always")
def _bilinear_at(a00, a10, a01, a11, f, g):
    return (1 - f) * (1 - g) * a00 + f * (1 - g) * a10 + (1 - f) * g * a01 + f * g * a11


@kernel
def _subrect_values(tex, i, j, f0, f1, g0, g1, C, Wk):
    """(lo, hi) of the ``Texture`` tex's reconstruction over the sub-rectangle
    [f0,f1] x [g0,g1] of cell (i, j) (bicubic: C must hold the cell's power
    coefficients, ``_bicubic_coeffs``)."""
    A, interp, periodic = tex
    if interp == BICUBIC:
        return _poly_range(C, 3, 3, g0, g1 - g0, f0, f1 - f0, Wk)
    a00, a10, a01, a11 = corners(A, i, j, periodic)
    if interp == BILINEAR:
        v00 = _bilinear_at(a00, a10, a01, a11, f0, g0)
        v10 = _bilinear_at(a00, a10, a01, a11, f1, g0)
        v01 = _bilinear_at(a00, a10, a01, a11, f0, g1)
        v11 = _bilinear_at(a00, a10, a01, a11, f1, g1)
        return min(min(v00, v10), min(v01, v11)), max(max(v00, v10), max(v01, v11))
    # midpoint4: each triangle meeting the rectangle contributes its linear function's
    # range over the rectangle's corners
    m = 0.25 * (a00 + a10 + a01 + a11)
    lo, hi = INF, -INF
    fc = min(max(0.5, f0), f1)
    gc = min(max(0.5, g0), g1)
    for tri in range(4):
        if tri == 0:       # bottom: g <= f, g <= 1 - f
            ok = g0 <= min(fc, 1.0 - fc)
            base, cf, cg, fo, go = a00, a10 - a00, 2 * m - a00 - a10, 0.0, 0.0
        elif tri == 1:     # top
            ok = g1 >= max(fc, 1.0 - fc)
            base, cf, cg, fo, go = a01, a11 - a01, a01 + a11 - 2 * m, 0.0, 1.0
        elif tri == 2:     # left
            ok = f0 <= min(gc, 1.0 - gc)
            base, cf, cg, fo, go = a00, 2 * m - a00 - a01, a01 - a00, 0.0, 0.0
        else:              # right
            ok = f1 >= max(gc, 1.0 - gc)
            base, cf, cg, fo, go = a10, a10 + a11 - 2 * m, a11 - a10, 1.0, 0.0
        if ok:
            for f in (f0, f1):
                for g in (g0, g1):
                    val = base + cf * (f - fo) + cg * (g - go)
                    lo = min(lo, val)
                    hi = max(hi, val)
    return lo, hi


@kernel
def _subrect_slopes(tex, i, j, f0, f1, g0, g1, C, Wk, E):
    """Ranges of dT/df and dT/dg over the sub-rectangle (one-sided where T is only C0)."""
    A, interp, periodic = tex
    if interp == BICUBIC:
        # C must hold the cell's power coefficients (``_bicubic_coeffs``)
        for p in range(4):
            for q in range(3):
                E[p, q] = (q + 1) * C[p, q + 1]
            E[p, 3] = 0.0
        tf_lo, tf_hi = _poly_range(E, 3, 2, g0, g1 - g0, f0, f1 - f0, Wk)
        for p in range(3):
            for q in range(4):
                E[p, q] = (p + 1) * C[p + 1, q]
        for q in range(4):
            E[3, q] = 0.0
        tg_lo, tg_hi = _poly_range(E, 2, 3, g0, g1 - g0, f0, f1 - f0, Wk)
        return tf_lo, tf_hi, tg_lo, tg_hi
    a00, a10, a01, a11 = corners(A, i, j, periodic)
    if interp == BILINEAR:
        x0 = (1 - g0) * (a10 - a00) + g0 * (a11 - a01)
        x1 = (1 - g1) * (a10 - a00) + g1 * (a11 - a01)
        y0 = (1 - f0) * (a01 - a00) + f0 * (a11 - a10)
        y1 = (1 - f1) * (a01 - a00) + f1 * (a11 - a10)
        return min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
    m = 0.25 * (a00 + a10 + a01 + a11)
    fc = min(max(0.5, f0), f1)
    gc = min(max(0.5, g0), g1)
    flo, fhi, glo, ghi = INF, -INF, INF, -INF
    if g0 <= min(fc, 1.0 - fc):
        cf, cg = a10 - a00, 2 * m - a00 - a10
        flo, fhi, glo, ghi = min(flo, cf), max(fhi, cf), min(glo, cg), max(ghi, cg)
    if g1 >= max(fc, 1.0 - fc):
        cf, cg = a11 - a01, a01 + a11 - 2 * m
        flo, fhi, glo, ghi = min(flo, cf), max(fhi, cf), min(glo, cg), max(ghi, cg)
    if f0 <= min(gc, 1.0 - gc):
        cf, cg = 2 * m - a00 - a01, a01 - a00
        flo, fhi, glo, ghi = min(flo, cf), max(fhi, cf), min(glo, cg), max(ghi, cg)
    if f1 >= max(gc, 1.0 - gc):
        cf, cg = a10 + a11 - 2 * m, a11 - a10
        flo, fhi, glo, ghi = min(flo, cf), max(fhi, cf), min(glo, cg), max(ghi, cg)
    return flo, fhi, glo, ghi


# --------------------------------------------------------------------------- the search

@kernel(inline="always")
def _g(kind, sp, tex, ray, t):
    """g(t) = h - T at X(t) of the ``Ray`` ray over the ``Texture`` tex, with the point's
    record (u, v, h, rho): ``point_record``, ``to_uvh``'s numbers."""
    u, v, h, rho = geo.point_record(kind, sp, ray.ox, ray.oy, ray.oz, ray.dx, ray.dy, ray.dz, t)
    return h - value(tex.A, tex.interp, tex.periodic, u, v), u, v, h, rho


@kernel(inline="always")
def _continuous_g(kind, periodic, u_lo, u_len, v_lo, v_hi):
    """Is g continuous on a segment of extent (u_lo, u_len, v_lo, v_hi), and the segment
    inside the domain?  The reconstructions are continuous in (u, v), so g is unless
    the segment passes the axis (its longitudes then sweep a whole turn: u jumps by a
    half, and T with it in the clamped rows of a sphere's poles), crosses the seam of a
    texture that does not wrap, or leaves the domain.  (The search itself counts a sign
    change across such a jump, at the tolerance, as a crossing, so refusing jumps only
    keeps the shortcut's claim -- a root lies in between -- literal; leaving the domain
    is what must be refused: a root there does not count.)"""
    return u_len < 1.0 and (periodic or u_lo + u_len <= 1.0) and _inside_domain(kind, u_lo, u_len, v_lo, v_hi)


@kernel(inline="always")
def _inside_domain(kind, u_lo, u_len, v_lo, v_hi):
    """Is every point of a segment of extent (u_lo, u_len, v_lo, v_hi) in the domain?"""
    if kind == geo.SPHERE:
        return True
    return v_lo >= 0.0 and v_hi <= 1.0 and (kind != geo.PLANE or (u_lo >= 0.0 and u_lo + u_len <= 1.0))


@kernel(inline="always")
def _crossing(ga, gb, sense):
    """Does g change sign from ga to gb in the requested sense (as the brute-force oracle)?"""
    if sense >= 0 and ga > 0.0 and gb <= 0.0:
        return True
    if sense <= 0 and ga < 0.0 and gb >= 0.0:
        return True
    return False


@kernel
def _solve(kind, sp, tex, ray, a, b, ga, gb, tol, pad_g, slope):
    """First root of g bracketed by [a, b] (g(a) = ga != 0, g(b) = gb of the other sign
    or 0), to |t - root| <= tol / 2: Illinois regula falsi, bisection when it stalls.

    A zero of g counts as the far side, so where g reaches 0 and stays there (a
    weakly monotone g, e.g. a ray lying in a flat part of the surface) the first
    point of that stretch is found.

    An exact zero at the far end (a secant step landed on the root of a g that is
    linear there, such as a flat texel under a plane ray) would make every later
    secant step land on it again, and the solve bisect down to the tolerance (~20
    evaluations, ending tol / 4 .. tol / 2 from the zero).  So the point tol / 4
    before it is tried once first: if g there has the sign of g(a) by more than
    ``pad_g`` (the rounding bound of g: the T bounds' padding ``pad_T``), the zero is
    isolated and the bracket closes to [b - tol / 4, b], whose middle is within tol / 8
    of it; otherwise (g is 0 or rounding noise there: a zero stretch) the trial is
    dropped and the solve goes on exactly as without it.  (tol is at least
    ``T_FLOOR_ULPS`` = 8 ulps of t, so b - tol / 4 is a float below b.)
    slope : a proven lower bound of |g'| on [a, b] (0: none).  Where it is positive, a
    trial point m whose |g(m)| (with its rounding ``pad_g``) is at most slope tol / 2
    lies within tol / 2 of the root (mean value theorem), and is returned at once:
    regula falsi nears the root from one side, and the bracket's far end would
    otherwise take more evaluations to come within the tolerance.  An exact zero
    still goes to the trial before it (above), which leaves the answer on the side
    the ray comes from: a shadow ray starting there is cheaper to search than one
    starting exactly on the root (fig3-spike-tile's flat texels: 3.87 -> 3.59 steps
    a shadow ray, 26 -> 22 ms).
    Returns (t, evaluations, u, v, h, rho): the ``point_record`` of t where t is a trial
    point (the slope's exit), NaN where t is the middle of the closed bracket."""
    evals = 0
    side = 0
    width = 2.0 * (b - a)      # the first step is a secant step
    close = 0.5 * tol * slope  # |g| below it: within tol / 2 of the root
    positive = ga > 0.0
    tried = False
    for _ in range(200):
        if b - a <= tol:
            break
        if gb == 0.0 and not tried:
            # the far end is an exact zero: is it isolated? (see above)
            tried = True
            m = b - 0.25 * tol
            gm = _g(kind, sp, tex, ray, m)[0]
            evals += 1
            if (gm > pad_g) if positive else (gm < -pad_g):
                a, ga = m, gm
            continue
        m = a + (b - a) * (ga / (ga - gb))
        if not (a < m < b) or (b - a) > 0.5 * width:
            # bisect when the secant leaves the bracket or the last steps shrank it too little
            if (b - a) > 0.5 * width:
                width = b - a
            m = 0.5 * (a + b)
            side = 0
        gm, um, vm, hm, rm = _g(kind, sp, tex, ray, m)
        evals += 1
        if abs(gm) + pad_g <= close and gm != 0.0:
            return m, evals, um, vm, hm, rm
        if (gm > 0.0) if positive else (gm < 0.0):
            a, ga = m, gm
            if side == -1:
                gb *= 0.5
            side = -1
        else:
            b, gb = m, gm
            if side == 1:
                ga *= 0.5
            side = 1
    return 0.5 * (a + b), evals, np.nan, np.nan, np.nan, np.nan


@kernel(inline="always")
def _slope_envelope_excludes(a, b, ga, gb, gp_lo, gp_hi):
    """True if g cannot vanish on [a, b] given g(a), g(b) and gp_lo <= g' <= gp_hi.

    g >= max(ga + gp_lo (t - a), gb - gp_hi (b - t)) and
    g <= min(ga + gp_hi (t - a), gb - gp_lo (b - t)); the envelopes' extreme
    values are where the two lines meet."""
    if not (gp_lo < 0.0 < gp_hi) or math.isinf(gp_lo) or math.isinf(gp_hi):
        return False
    w = b - a
    if ga > 0.0 and gb > 0.0:
        # lower envelope: the lines meet at a + s
        s = (ga - gb + gp_hi * w) / (gp_hi - gp_lo)
        s = min(max(s, 0.0), w)
        low = max(ga + gp_lo * s, gb - gp_hi * (w - s))
        return low > 0.0
    if ga < 0.0 and gb < 0.0:
        s = (gb - ga - gp_lo * w) / (gp_hi - gp_lo)
        s = min(max(s, 0.0), w)
        high = min(ga + gp_hi * s, gb - gp_lo * (w - s))
        return high < 0.0
    return False


@kernel(inline="always")
def _split_record(kind, sp, tex, ray, m, exact):
    """The record (u, v, h, rho) and g of a split point m: with ``exact``, ``point_record``
    (to_uvh's numbers) and g from it, for ends where g will be wanted; otherwise
    ``point_record_fast`` (bounds only) and g NaN (``_g`` evaluates it if ever wanted)."""
    ox, oy, oz, dx, dy, dz = ray
    if exact:
        um, vm, hm, rm = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, m)
        return um, vm, hm, rm, hm - value(tex.A, tex.interp, tex.periodic, um, vm)
    um, vm, hm, rm = geo.point_record_fast(kind, sp, ox, oy, oz, dx, dy, dz, m)
    return um, vm, hm, rm, np.nan


@kernel(inline="always")
def _push(S, top, ea, eb):
    """Push the segment from the ``End`` ea to the ``End`` eb; returns the new top."""
    S[top, S_GA] = ea.g
    S[top, S_GB] = eb.g
    S[top, S_A] = ea.t
    S[top, S_UA] = ea.u
    S[top, S_VA] = ea.v
    S[top, S_HA] = ea.h
    S[top, S_RA] = ea.rho
    S[top, S_B] = eb.t
    S[top, S_UB] = eb.u
    S[top, S_VB] = eb.v
    S[top, S_HB] = eb.h
    S[top, S_RB] = eb.rho
    return top + 1


# event log of ``trace_one``: ``_kernels_records``' format (``record``), with the event
# types below, the decision as the code, the texel cells rows i0..i1 x columns j0..j1 as
# the place, T's and h's bounds and two extras (g' bounds, g at the ends, or the hit's
# (u, v)); names in ``idm.search.minmax``.
N_EV = R.N_EV
EV_PIECE, EV_SEGMENT, EV_CELLS, EV_SOLVE, EV_HIT, EV_BUDGET = 0, 1, 2, 3, 4, 5
(DEC_NONE, DEC_DOMAIN, DEC_BOUNDS, DEC_SPLIT, DEC_ENVELOPE, DEC_MONOTONE_NONE, DEC_TOL_NONE, DEC_CROSSING,
 DEC_OUTSIDE) = range(9)
NO_CELLS = (0, 0, 0, 0)


@kernel
def _trace_ray(kind, sp, tex, pyr, pad_T, ray0, t_lo, t_hi, sense, prm, work, ev):
    """(t, u, v, flags, steps, events) of the first root of g on (t_lo, t_hi) of the
    ``Ray`` ray0 over the ``Texture`` tex with its ``Pyramid`` pyr; t = inf on a miss.

    pad_T : the padding of T bounds (``MinMaxPrepared.pad_T``).
    prm : the batch's ``Search`` (tol, max_steps, any_hit).  (The arguments in this order
        flatten to the order the search kernel has always been compiled with: its speed
        moves with code layout alone, docs/renderer.md.)

    any_hit : only whether a root exists is wanted (shadow rays): the search stops at
        the first sign change of g (in the sense sought) that is proven to lie in the
        domain (the segment's conservative (u, v) extent inside it), without solving
        for the root -- at any level, between a segment's start and its end or its
        piece's end where ``_continuous_g`` holds, since a root lies in between then
        (and the search would find one at or before it: the same rays are blocked);
        t is then the middle of that bracket (finite, inside (t_lo, t_hi)), u and v
        are NaN and flags hold only the shell's (no per-segment or per-range flags,
        hit or miss).

    ev : (m, N_EV) float64 event log (m = 0: none); ``events`` counts the events
        that happened (rows beyond m are not written).

    work : the thread's ``Work`` (``new_work``):

    S : (STACK, S_COLS) scratch stack of segments: the point records of both ends
        (columns S_A .. S_RA, S_B .. S_RB) and g at both ends (S_GA, S_GB; NaN until
        evaluated).
    ivl : (8, IV_COLS) scratch: the shell's pieces (``shell_intervals``, columns IV_A,
        IV_B) and the point records of their ends (IV_UA .. IV_RA, IV_UB .. IV_RB).
    Cc, ck : (4, 4, 4) / (4, 2) cache of bicubic cell coefficients (``_cached_coeffs``;
        ``new_coeff_cache``), shared by the rays of one batch.
    Wk, E : (4, 4) work arrays of ``_poly_range`` and ``_subrect_slopes``.
    """
    A, interp, periodic = tex
    plo, phi, loff, lrows, lcols = pyr
    tol, max_steps, any_hit = prm
    ox0, oy0, oz0, dx, dy, dz = ray0
    S, ivl, Cc, ck, Wk, E = work
    C = Cc[0]
    H, W = A.shape
    flags = 0
    dd = dx * dx + dy * dy + dz * dz
    if not (dd > 0.0) or not (t_lo < t_hi):
        return INF, np.nan, np.nan, flags, 0, 0
    tc, ox, oy, oz = geo.recentre(sp, ox0, oy0, oz0, dx, dy, dz)
    dl = math.sqrt(dd)
    ell = sp[geo.SP_SCALE]
    pad = CLIP_PAD_REL * (ell + math.sqrt(ox * ox + oy * oy + oz * oz)) / dl
    n, flags = geo.shell_intervals(kind, sp, ox, oy, oz, dx, dy, dz, t_lo - tc, t_hi - tc, pad, ivl)
    nev = 0
    for k in range(n):
        nev = R.record(ev, nev, EV_PIECE, 0, 0, k, tc + ivl[k, IV_A], tc + ivl[k, IV_B],
                       NO_CELLS, (0.0, 0.0), (0.0, 0.0), (float(k), float(n)))
    if n == 0:
        return INF, np.nan, np.nan, flags, 0, 0
    # the tolerance can be no finer than the float spacing of s
    span = max(abs(ivl[0, IV_A]), abs(ivl[n - 1, IV_B]))
    tol = max(tol, T_FLOOR_ULPS * EPS * span)
    lc = geo.line_constants(kind, sp, ox, oy, oz, dx, dy, dz)     # once per ray
    ray = Ray(ox, oy, oz, dx, dy, dz)       # recentred
    a_origin = t_lo - tc      # the ray's origin (recentred): where a ray leaving its surface starts
    top = 0
    pushed = 0          # pieces pushed so far: piece k + 1 only once piece k is done
    steps = 0
    t_hit = INF
    u_hit = np.nan
    v_hit = np.nan
    h_hit = np.nan
    r_hit = np.nan
    xW = float(W)
    yH = float(H)
    plane = kind == geo.PLANE
    wrap = periodic and not plane
    held = False        # the segment to search next is in (a, ..., gb) rather than on the stack
    g_end = np.nan
    a = ua = va = ha = ra = ga = b = ub = vb = hb = rb = gb = 0.0
    while True:
        if held:
            held = False        # the near half of the last split, kept in registers
        elif top == 0:
            if pushed == n:
                break
            a, b = ivl[pushed, IV_A], ivl[pushed, IV_B]
            if sense != 0 or any_hit:
                ua, va, ha, ra = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, a)
                ub, vb, hb, rb = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, b)
                # g at the piece's ends from their exact records (a ray leaving its surface
                # needs g at its origin first; any_hit wants g at the piece's end)
                ga = ha - value(A, interp, periodic, ua, va)
                gb = hb - value(A, interp, periodic, ub, vb)
                steps += 2          # (evaluations of g count as steps)
            else:
                ua, va, ha, ra = geo.point_record_fast(kind, sp, ox, oy, oz, dx, dy, dz, a)
                ub, vb, hb, rb = geo.point_record_fast(kind, sp, ox, oy, oz, dx, dy, dz, b)
                ga = gb = np.nan    # evaluated (``_g``) if ever wanted
            ivl[pushed, IV_UA], ivl[pushed, IV_VA], ivl[pushed, IV_HA], ivl[pushed, IV_RA] = ua, va, ha, ra
            ivl[pushed, IV_UB], ivl[pushed, IV_VB], ivl[pushed, IV_HB], ivl[pushed, IV_RB] = ub, vb, hb, rb
            g_end = gb          # (any_hit: g at the end of the piece being searched)
            pushed += 1
        else:
            top -= 1
            a, ua, va, ha, ra = S[top, S_A], S[top, S_UA], S[top, S_VA], S[top, S_HA], S[top, S_RA]
            b, ub, vb, hb, rb = S[top, S_B], S[top, S_UB], S[top, S_VB], S[top, S_HB], S[top, S_RB]
            ga, gb = S[top, S_GA], S[top, S_GB]      # g at the ends, NaN until evaluated
        steps += 1
        if steps > max_steps:
            flags |= BUDGET_EXHAUSTED
            nev = R.record(ev, nev, EV_BUDGET, 0, top, pushed - 1, tc + a, tc + b,
                           NO_CELLS, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
            break
        h_lo, h_hi, u_lo, u_len, v_lo, v_hi = geo.segment_extent_line(
            kind, sp, ox, oy, oz, dx, dy, dz, lc, geo.SegmentEnd(a, ua, va, ha, ra), geo.SegmentEnd(b, ub, vb, hb, rb))
        if kind != geo.SPHERE:
            if v_hi < 0.0 or v_lo > 1.0 or (plane and (u_lo + u_len < 0.0 or u_lo > 1.0)):
                nev = R.record(ev, nev, EV_SEGMENT, DEC_DOMAIN, top, pushed - 1, tc + a, tc + b,
                               NO_CELLS, (0.0, 0.0), (h_lo, h_hi), (v_lo, v_hi))
                continue
        if any_hit:
            # g changes sign in the sense sought from a to b, or from a to the piece's end:
            # where g is continuous there a root lies in it (intermediate values), which is
            # all any_hit wants (the search would find one at or before it)
            to_b = _crossing(ga, gb, sense)
            if to_b or _crossing(ga, g_end, sense):
                if to_b:
                    e_lo, e_len, f_lo, f_hi, e_b = u_lo, u_len, v_lo, v_hi, b
                else:
                    k = pushed - 1
                    e_b = ivl[k, IV_B]
                    _, _, e_lo, e_len, f_lo, f_hi = geo.segment_extent_line(
                        kind, sp, ox, oy, oz, dx, dy, dz, lc, geo.SegmentEnd(a, ua, va, ha, ra),
                        geo.SegmentEnd(e_b, ivl[k, IV_UB], ivl[k, IV_VB], ivl[k, IV_HB], ivl[k, IV_RB]))
                if _continuous_g(kind, periodic, e_lo, e_len, f_lo, f_hi):
                    return tc + 0.5 * (a + e_b), np.nan, np.nan, flags, steps, nev
        x_lo = u_lo * xW - 0.5
        x_hi = (u_lo + u_len) * xW - 0.5
        y_lo = max(v_lo * yH - 0.5, -0.5)
        y_hi = min(v_hi * yH - 0.5, yH - 0.5)
        if plane:
            x_lo = max(x_lo, -0.5)
            x_hi = min(x_hi, xW - 0.5)
            if x_lo > x_hi:
                x_lo = x_hi
        if y_lo > y_hi:
            y_lo = y_hi
        i0 = int(math.floor(y_lo))
        i1 = int(math.floor(y_hi))
        j0 = int(math.floor(x_lo))
        j1 = int(math.floor(x_hi))
        small = b - a <= tol or top >= STACK - 2
        split = False
        ev_kind = EV_CELLS
        if i1 - i0 <= 1 and j1 - j0 <= 1:
            # at most 2 x 2 cells: first their cell bounds (pyramid level 0, a few reads;
            # conservative like every level), then the bounds of the reconstruction
            # over the segment's sub-rectangle of each cell (these shrink with the
            # segment)
            c0 = j0 + 1
            if wrap:
                c0 = j0 % W
                if c0 < 0:
                    c0 += W
            T_lo, T_hi = _level_range(plo, phi, 0, lcols[0], 0, lcols[0], i0 + 1, i1 + 1, c0, j1 - j0 + 1)
            if h_lo > T_hi + pad_T or h_hi < T_lo - pad_T:
                nev = R.record(ev, nev, EV_CELLS, DEC_BOUNDS, top, pushed - 1, tc + a, tc + b,
                               (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (0.0, 0.0))
                continue
            T_lo, T_hi = INF, -INF
            for i in range(i0, i1 + 1):
                g0 = min(max(y_lo - i, 0.0), 1.0)
                g1 = min(max(y_hi - i, 0.0), 1.0)
                for j in range(j0, j1 + 1):
                    f0 = min(max(x_lo - j, 0.0), 1.0)
                    f1 = min(max(x_hi - j, 0.0), 1.0)
                    if interp == BICUBIC:
                        C = Cc[_cached_coeffs(A, periodic, i, j, Cc, ck)]
                    lo_c, hi_c = _subrect_values(tex, i, j, f0, f1, g0, g1, C, Wk)
                    T_lo = min(T_lo, lo_c)
                    T_hi = max(T_hi, hi_c)
            if h_lo > T_hi + pad_T or h_hi < T_lo - pad_T:
                nev = R.record(ev, nev, EV_CELLS, DEC_BOUNDS, top, pushed - 1, tc + a, tc + b,
                               (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (0.0, 0.0))
                continue
            gp_lo, gp_hi = -INF, INF
            if not small:
                tf_lo, tf_hi, tg_lo, tg_hi = INF, -INF, INF, -INF
                for i in range(i0, i1 + 1):
                    g0 = min(max(y_lo - i, 0.0), 1.0)
                    g1 = min(max(y_hi - i, 0.0), 1.0)
                    for j in range(j0, j1 + 1):
                        f0 = min(max(x_lo - j, 0.0), 1.0)
                        f1 = min(max(x_hi - j, 0.0), 1.0)
                        if interp == BICUBIC:
                            C = Cc[_cached_coeffs(A, periodic, i, j, Cc, ck)]
                        a1, a2, a3, a4 = _subrect_slopes(tex, i, j, f0, f1, g0, g1, C, Wk, E)
                        tf_lo = min(tf_lo, a1)
                        tf_hi = max(tf_hi, a2)
                        tg_lo = min(tg_lo, a3)
                        tg_hi = max(tg_hi, a4)
                dh_lo, dh_hi, du_lo, du_hi, dv_lo, dv_hi = geo.segment_rates(kind, sp, ox, oy, oz,
                                                                             dx, dy, dz, a, b)
                p_lo, p_hi = geo._mul(tf_lo * xW, tf_hi * xW, du_lo, du_hi)
                q_lo, q_hi = geo._mul(tg_lo * yH, tg_hi * yH, dv_lo, dv_hi)
                gp_lo = dh_lo - p_hi - q_hi
                gp_hi = dh_hi - p_lo - q_lo
                # g' >= 0 or g' <= 0 on the segment: g is monotone (weakly suffices)
                if not (gp_lo >= 0.0 or gp_hi <= 0.0):
                    # not provably monotone: bound g by the lines through its end values
                    # with the extreme slopes (mean-value form; tight where g' is nearly
                    # constant, e.g. rays grazing the surface)
                    if math.isnan(ga):
                        ga = _g(kind, sp, tex, ray, a)[0]
                        steps += 1
                    if math.isnan(gb):
                        gb = _g(kind, sp, tex, ray, b)[0]
                        steps += 1
                    if _slope_envelope_excludes(a, b, ga, gb, gp_lo, gp_hi):
                        nev = R.record(ev, nev, EV_CELLS, DEC_ENVELOPE, top, pushed - 1, tc + a, tc + b,
                                       (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (gp_lo, gp_hi))
                        continue
                    split = True
            if split:
                nev = R.record(ev, nev, EV_CELLS, DEC_SPLIT, top, pushed - 1, tc + a, tc + b,
                               (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (gp_lo, gp_hi))
            ev_kind = EV_CELLS
        else:
            if wrap:
                c0 = j0 % W
                if c0 < 0:
                    c0 += W
            else:
                c0 = j0 + 1
            T_lo, T_hi = _pyramid_range(pyr, i0 + 1, i1 + 1, c0, j1 - j0 + 1, wrap)
            gp_lo, gp_hi = -INF, INF
            ev_kind = EV_SEGMENT
            if h_lo > T_hi + pad_T or h_hi < T_lo - pad_T:
                nev = R.record(ev, nev, EV_SEGMENT, DEC_BOUNDS, top, pushed - 1, tc + a, tc + b,
                               (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (0.0, 0.0))
                continue
            split = not small
            if split:
                nev = R.record(ev, nev, EV_SEGMENT, DEC_SPLIT, top, pushed - 1, tc + a, tc + b,
                               (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (0.0, 0.0))
        if split and sense != 0 and a == a_origin and ev_kind == EV_SEGMENT:
            # a ray leaving its own surface: the root at its origin keeps every [a, m]
            # from being discarded until it is at the cell level, so push the whole
            # spine of halves at once -- [m1, b], [m2, m1], ..., [a, mk] with
            # m_j = 0.5 (a + m_(j-1)): the very segments the bisection would pop, without
            # popping their parents -- down to about 2 cells (k from the footprint)
            nc = max(i1 - i0, j1 - j0) + 1
            k = 1
            while (nc >> (k + 1)) >= 2 and top + k + 2 < STACK - 2:
                k += 1
            mb, umb, vmb, hmb, rmb, gmb = b, ub, vb, hb, rb, gb
            for lev in range(k):
                m = 0.5 * (a + mb)
                # the cell-level end (the last) gets the exact record and g
                um, vm, hm, rm, gm = _split_record(kind, sp, tex, ray, m, lev == k - 1)
                steps += lev == k - 1
                top = _push(S, top, End(m, um, vm, hm, rm, gm), End(mb, umb, vmb, hmb, rmb, gmb))
                mb, umb, vmb, hmb, rmb, gmb = m, um, vm, hm, rm, gm
            top = _push(S, top, End(a, ua, va, ha, ra, ga), End(mb, umb, vmb, hmb, rmb, gmb))
            continue
        if split:
            m = 0.5 * (a + b)
            # halves (nearly) at the cell level will want g at their ends
            near = i1 - i0 <= NEAR_CELLS and j1 - j0 <= NEAR_CELLS
            um, vm, hm, rm, gm = _split_record(kind, sp, tex, ray, m, near)
            steps += near
            top = _push(S, top, End(m, um, vm, hm, rm, gm), End(b, ub, vb, hb, rb, gb))
            b, ub, vb, hb, rb, gb = m, um, vm, hm, rm, gm      # the near half is next: held
            held = True
            continue
        # a monotone segment or one at the tolerance: a root iff g changes sign
        if math.isnan(ga):
            ga = _g(kind, sp, tex, ray, a)[0]
            steps += 1
        if math.isnan(gb):
            gb = _g(kind, sp, tex, ray, b)[0]
            steps += 1
        if not _crossing(ga, gb, sense):
            dec = DEC_TOL_NONE if small else DEC_MONOTONE_NONE
            nev = R.record(ev, nev, ev_kind, dec, top, pushed - 1, tc + a, tc + b,
                           (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (ga, gb))
            continue
        nev = R.record(ev, nev, ev_kind, DEC_CROSSING, top, pushed - 1, tc + a, tc + b,
                       (i0, i1, j0, j1), (T_lo, T_hi), (h_lo, h_hi), (ga, gb))
        if any_hit and _inside_domain(kind, u_lo, u_len, v_lo, v_hi):
            # a root of g lies in [a, b] and every point of [a, b] is in the domain
            return tc + 0.5 * (a + b), np.nan, np.nan, flags, steps, nev
        # a proven bound of |g'| (monotone segments) lets the solve stop at a close trial
        slope = gp_lo if gp_lo > 0.0 else (-gp_hi if gp_hi < 0.0 else 0.0)
        tr, n_eval, u, v, h_hit, r_hit = _solve(kind, sp, tex, ray, a, b, ga, gb, tol, pad_T, slope)
        steps += n_eval
        if math.isnan(h_hit):
            # to_uvh's (u, v) of the root, with rho for the flags below (a trial point's
            # record comes from the solve)
            u, v, h_hit, r_hit = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, tr)
        if not geo.in_domain(kind, u, v):
            nev = R.record(ev, nev, EV_SOLVE, DEC_OUTSIDE, top, pushed - 1, tc + tr, tc + tr,
                           NO_CELLS, (0.0, 0.0), (0.0, 0.0), (u, v))
            continue
        nev = R.record(ev, nev, EV_HIT, 0, top, pushed - 1, tc + tr, tc + tr,
                       NO_CELLS, (0.0, 0.0), (0.0, 0.0), (u, v))
        t_hit, u_hit, v_hit = tr, u, v
        break
    # flags of the part of the ray that was searched (from the pieces' end records;
    # not for any_hit, whose callers want no flags)
    for k in range(0 if any_hit else n):
        a = ivl[k, IV_A]
        b = min(ivl[k, IV_B], t_hit)
        if a > b:
            break
        if k >= pushed:      # not reached (the step budget ran out)
            ua, va, ha, ra = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, a)
            ub, vb, hb, rb = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, b)
        else:
            ua, va, ha, ra = ivl[k, IV_UA], ivl[k, IV_VA], ivl[k, IV_HA], ivl[k, IV_RA]
            if b == ivl[k, IV_B]:
                ub, vb, hb, rb = ivl[k, IV_UB], ivl[k, IV_VB], ivl[k, IV_HB], ivl[k, IV_RB]
            elif b == t_hit:
                ub, vb, hb, rb = u_hit, v_hit, h_hit, r_hit
            else:
                ub, vb, hb, rb = geo.point_record(kind, sp, ox, oy, oz, dx, dy, dz, b)
        flags |= geo.range_flags_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, geo.SegmentEnd(a, ua, va, ha, ra),
                                      geo.SegmentEnd(b, ub, vb, hb, rb), H)
    if t_hit < INF:
        return tc + t_hit, u_hit, v_hit, flags, steps, nev
    return INF, np.nan, np.nan, flags, steps, nev


@kernel(nrt=True)
def new_coeff_cache():
    """An empty ``_cached_coeffs`` cache: (Cc, ck), no key valid (cells have |i| < 2^62)."""
    ck = np.empty((4, 2), np.int64)
    ck[:] = -(1 << 62)
    return np.empty((4, 4, 4)), ck


@kernel(nrt=True)
def new_work():
    """A thread's scratch arrays for ``_trace_ray``: a ``Work``."""
    Cc, ck = new_coeff_cache()
    return Work(np.empty((STACK, S_COLS)), np.empty((8, IV_COLS)), Cc, ck, np.empty((4, 4)), np.empty((4, 4)))


@parallel_kernel
def trace_batch(kind, sp, tex, pyr, pad_T, prm, rays, workers, out):
    """Trace every ray of the ``Rays`` rays in parallel over the ``Texture`` tex with its
    ``Pyramid`` pyr (T bounds padded by pad_T) and the ``Search`` prm; results into the
    ``Results`` out.

    The rays go in chunks of ``CHUNK`` rows, dealt round-robin to the threads (thread w
    takes chunks w, w + nt, w + 2 nt, ..., nt = ``workers``:
    ``idm._numba_config.interleaved_workers``): the costly rays of
    a frame sit together (an object in one half of the image), and numba's prange
    hands each thread one contiguous share, so dealing the chunks keeps the threads'
    shares alike.  Which thread traces a ray never changes its result."""
    O, D, t_lo, t_hi, sense = rays
    out_t, out_u, out_v, out_flags, out_steps = out
    n = O.shape[0]
    nchunks, nt = dealt_chunks(n, CHUNK, workers)
    for w in prange(nt):
        work = new_work()
        ev = np.empty((0, N_EV))
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, CHUNK, n)
            for r in range(lo, hi):
                out_t[r], out_u[r], out_v[r], out_flags[r], out_steps[r], _ = _trace_ray(
                    kind, sp, tex, pyr, pad_T, Ray(O[r, 0], O[r, 1], O[r, 2], D[r, 0], D[r, 1], D[r, 2]),
                    t_lo[r], t_hi[r], sense[r], prm, work, ev)


@kernel(nrt=True)
def trace_one(kind, sp, tex, pyr, pad_T, prm, o, d, t_lo, t_hi, sense, ev):
    """One ray (origin o, direction d: (3,) arrays) with its event log (``ev``: (m, N_EV));
    returns (t, u, v, flags, steps, events).  ``prm.any_hit`` must be False."""
    return _trace_ray(kind, sp, tex, pyr, pad_T, Ray(o[0], o[1], o[2], d[0], d[1], d[2]), t_lo, t_hi, sense,
                      prm, new_work(), ev)
