"""numba kernels of the certified refinement (``reference_mesh.refine``): the march per ray.

The proof is the one derived in ``reference_mesh.refine`` (module docstring); these kernels
evaluate its formulas one ray at a time (the slope enclosure is checked against divided
differences of g in ``tests/test_reference_mesh_certified.py``).  They use only the scene
model's point map and evaluation (``idm.surfaces._kernels.to_uvh``) and the reconstruction
(``idm.texture._kernels``), never idm's search.

Conventions: scalars in, tuples out; ``np.maximum``/``np.minimum`` semantics (NaN wins) are
kept by ``_nmax``/``_nmin`` where a NaN can arise (a point on the axis: infinite
``|grad u|`` times a zero reach).  Rays are independent: ``march_rows`` and
``bracket_rows`` loop over them with ``prange``, so results do not depend on the thread count.

Records: an object is one tuple ``ob`` (``refine.ObjectField.kernel_args``), a ray one
tuple (ox, oy, oz, dx, dy, dz, |d|, |o|, |d_xy|, |o_xy|) (rows of ``refine._ray_table``).  The object's
fields: ``kind, sp`` from ``idm.surfaces._kernels.pack_surface``; ``grad`` = (|grad u|,
|grad v|) where they are constant (plane: both; cylinder, cone: v), ``A, interp, periodic``
the texture;
``cells, radii, second`` the derivative tables (``refine._DerivativeTables``);
``consts`` = (max|T|, T_min, T_max, local length scale, G_ROUNDING_ULPS x eps,
SPAN_AXIS_FRACTION) as an array; ``band`` (2, rows) the min and max of T over each row of
cells (``refine._DerivativeTables.band``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from idm._numba_config import chunk_rows, dealt_chunks, kernel, parallel_kernel
from idm.surfaces._kernels import CYLINDER, PLANE, SPHERE, TWO_PI, to_uvh
from idm.texture._kernels import MIDPOINT4, reconstruct

NAN = np.nan
INF = np.inf
BACKOFF = 0.125
"""Where |g| grows and a stretch fell short, the next stretch is at least this share of it."""
EPS = float(np.finfo(np.float64).eps)
CHUNK = 64
"""Rays a thread marches in a row before the next chunk (``march_rows``)."""
MAX_PROBES = 12
"""Trials past a point within the rounding floor of g (doubling from that floor) before a
march gives up there."""
BAND_ROWS = 16
"""The sphere's band test looks at most this many rows of cells (beyond, the march's own
steps are the better bound; it is there for the poles)."""
SLOPE_ROUNDING = 4.0
"""The enclosure of g' is widened by this many times ``G_ROUNDING_ULPS`` ulps of the Lipschitz
constant (its terms are each a few ulps of at most the constant)."""


@kernel(inline="always")
def _nmax(a, b):
    """``np.maximum`` of two scalars (NaN wins)."""
    if a != a or b != b:
        return NAN
    return a if a >= b else b


@kernel(inline="always")
def _nmin(a, b):
    """``np.minimum`` of two scalars (NaN wins)."""
    if a != a or b != b:
        return NAN
    return a if a <= b else b


@kernel(inline="always")
def _sign(x):
    """``np.sign``: -1, 0, 1, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


@kernel(inline="always")
def _cell(H, W, periodic, u, v):
    """(row, column) of the derivative tables holding (u, v): ``tolerances.cell_index``."""
    y = np.floor(v * H - 0.5)
    y = min(max(y, -1.0), H - 1.0)
    i = int(y) + 1
    j = int(np.floor(u * W - 0.5))
    if periodic:
        j = j % W
    else:
        j = min(max(j, -1), W - 1) + 1
    return i, j


@kernel(inline="always")
def _ivmul(a0, a1, b0, b1):
    """The product of the intervals [a0, a1] and [b0, b1]: (low, high)."""
    p, q, r, s = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    return min(min(p, q), min(r, s)), max(max(p, q), max(r, s))


@kernel
def terms(ob, ray, t, span, slope=True):
    """At o + t d: g, eps_g, the Lipschitz constant over [t, t + span'], span', the t distance
    to the domain and shell, the enclosure (low, high) of g' over [t, t + span'], g'(t), and
    whether the point is in the (u, v) domain (``refine``, module docstring).  ``slope=False``:
    the same numbers without the enclosure and g'(t) (NaN), for a point's sign alone.

    ``ob`` is the object's tuple (``refine.ObjectField.kernel_args``), ``ray`` the tuple
    (ox, oy, oz, dx, dy, dz, |d|, |o|, |d_xy|, |o_xy|) in its frame."""
    kind, sp, grad, A, interp, periodic, cells, radii, second, consts, band = ob
    ox, oy, oz, dx, dy, dz, dlen, onorm, dxy, oxy = ray
    t_abs, t_min, t_max, lscale, ulp_eps, axis_fraction = (consts[0], consts[1], consts[2], consts[3],
                                                            consts[4], consts[5])
    x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
    u, v, h = to_uvh(kind, sp, x, y, z)
    T, T_u, T_v = reconstruct(A, interp, periodic, u, v)
    g = h - T
    rho, r3 = 0.0, 0.0
    if kind == PLANE:
        span_eff = span
        gu, gv = grad[0], grad[1]
        du = _nmax(0.0, _nmax(-u, u - 1.0)) * sp[0]
        dv = _nmax(0.0, _nmax(-v, v - 1.0)) * sp[1]
        dom = _nmax(du, dv) / dlen
        inside = du == 0.0 and dv == 0.0
        move = dlen * span_eff
        du, dv = gu * move, gv * move
    else:
        # rho moves by at most |d_xy| per unit of t (r by |d|): the stretch is capped so that
        # both stay above half their value (|grad u|, |grad v| finite); a ray parallel to the
        # axis keeps rho and u constant, and is not capped by it
        rho = math.hypot(x, y)
        cap = axis_fraction * rho / dxy if dxy > 0.0 else INF
        if kind == SPHERE:
            r3 = math.sqrt(x * x + y * y + z * z)
            cap = _nmin(cap, axis_fraction * r3 / dlen)
        span_eff = _nmin(span, cap)
        move = dlen * span_eff
        gu = 1.0 / (TWO_PI * (rho - dxy * span_eff))
        if kind == SPHERE:
            gv = 1.0 / (math.pi * (r3 - move))
            dom = 0.0
            inside = True
        else:
            gv = grad[1]
            dom = _nmax(0.0, _nmax(-v, v - 1.0)) / gv / dlen
            inside = 0.0 <= v <= 1.0
        du = gu * dxy * span_eff if dxy > 0.0 else 0.0     # |u'| <= |grad u| |d_xy|
        dv = gv * move
    H, W = A.shape
    row, col = _cell(H, W, periodic, u, v)
    # max|T_u|, max|T_v| over the reachable cells (the dilated tables)
    need = _nmax(np.ceil(du * W), np.ceil(dv * H))
    if not math.isfinite(need):
        need = INF
    level = 0
    while level < len(radii) and radii[level] < need:
        level += 1
    c = cells[level, row, col]
    tu_lo, tu_hi, tv_lo, tv_hi = -float(c[0]), float(c[1]), -float(c[2]), float(c[3])
    tu_all, tv_all = _nmax(-tu_lo, tu_hi), _nmax(-tv_lo, tv_hi)
    tu, tv = tu_all, tv_all
    # the Taylor bound inside one smooth piece
    xf, yf = u * W - 0.5, v * H - 0.5
    f, gg = xf - np.floor(xf), yf - np.floor(yf)
    df, dg = du * W, dv * H
    smooth = (f - df >= 0) and (f + df < 1) and (gg - dg >= 0) and (gg + dg < 1)
    if interp == MIDPOINT4:
        smooth = smooth and (abs(gg - f) > df + dg) and (abs(gg + f - 1) > df + dg)
    eu, ev = INF, INF
    if smooth:
        tuu, tuv, tvv = second[0, row, col], second[1, row, col], second[2, row, col]
        eu, ev = tuu * du + tuv * dv, tuv * du + tvv * dv
        tu = _nmin(tu, abs(T_u) + eu)
        tv = _nmin(tv, abs(T_v) + ev)
    a, b = tu * gu, tv * gv
    size = onorm + abs(t) * dlen + lscale
    b2 = 1.0 + b * b
    lip = dlen * math.sqrt(b2 + a * a)
    if kind == PLANE:
        eps_g = ulp_eps * (size * math.sqrt(b2 + a * a) + t_abs)
    else:
        # the u part: |T_u u'| <= a |d_xy|; u's rounding comes from that of x and y, a few
        # ulps of |o_xy| + |t| |d_xy| (none where both are exactly 0: u is then constant)
        if dxy > 0.0:
            lip = _nmin(lip, dlen * math.sqrt(b2) + a * dxy)
        else:                                            # u is constant along the ray
            lip = dlen * math.sqrt(b2)
        s_xy = oxy + abs(t) * dxy
        e_u = s_xy * a if s_xy > 0.0 else 0.0
        eps_g = ulp_eps * (math.sqrt(size * size * b2 + e_u * e_u) + t_abs)
    shell = _nmax(h - t_max, t_min - h) - ulp_eps * size
    dom = _nmax(dom, shell / dlen)
    if kind == SPHERE and span > 0.0:
        # a band test, for the poles (where the stretch is capped at half the distance to
        # the axis and |T_u| |grad u| is large): over the whole span, v moves by at most
        # |d| span / (pi (r - |d| span)) and h by |d| span; if h's range clears the range of
        # T over every cell of the rows reached (any u), no root
        reach_v = dlen * span
        if r3 - reach_v > 0.0:
            dv_s = reach_v / (math.pi * (r3 - reach_v))
            r0 = int(min(max(np.floor((v - dv_s) * H - 0.5), -1.0), H - 1.0)) + 1
            r1 = int(min(max(np.floor((v + dv_s) * H - 0.5), -1.0), H - 1.0)) + 1
            if r1 - r0 <= BAND_ROWS:
                t_lo, t_hi = band[0, r0], band[1, r0]
                for i in range(r0 + 1, r1 + 1):
                    t_lo, t_hi = min(t_lo, band[0, i]), max(t_hi, band[1, i])
                margin = ulp_eps * (size + t_abs)
                if h - reach_v - t_hi > margin or h + reach_v - t_lo < -margin:
                    dom = _nmax(dom, span)
    if not slope:
        return g, eps_g, lip, span_eff, dom, NAN, NAN, NAN, inside
    # g' = h' - T_u u' - T_v v' along the ray (d/dt of h, u, v: module docstring), at t and
    # over [t, t + span']: h' is non-decreasing (h is convex along a line off the plane),
    # u', v' move by at most span' times their second-derivative bounds
    if kind == PLANE:
        hp, up, vp = dz, dx / sp[0], dy / sp[1]
        hl, hh, ul, uh, vl, vh = hp, hp, up, up, vp, vp
    else:
        dxy2 = dxy * dxy
        rho_min = rho - dxy * span_eff
        if dxy > 0.0:
            rhop = (x * dx + y * dy) / rho
            up = (x * dy - y * dx) / (TWO_PI * rho * rho)
            uw = span_eff * dxy2 / (TWO_PI * rho_min * rho_min)
            curv = span_eff * dxy2 / rho_min             # the variation of rho' over the stretch
        else:                                            # parallel to the axis: rho, u constant
            rhop, up, uw, curv = 0.0, 0.0, 0.0, 0.0
        ul, uh = up - uw, up + uw
        if kind == SPHERE:
            r_min = r3 - move
            hp = (x * dx + y * dy + z * dz) / r3
            hl, hh = hp, hp + span_eff * dlen * dlen / r_min
            vp = (rho * dz - z * rhop) / (math.pi * r3 * r3)
            # |v''| <= (|d|^2 / r^2 + |z| |rho''| / r^2) / pi, |rho''| <= |d_xy|^2 / rho
            vw = dlen * dlen / (r_min * r_min)
            if dxy > 0.0:
                vw += dxy2 / (r_min * rho_min)
            vw *= span_eff / math.pi
            vl, vh = vp - vw, vp + vw
        elif kind == CYLINDER:
            hp = rhop
            hl, hh = hp, hp + curv
            vp = dz * gv
            vl, vh = vp, vp
        else:                                            # cone: v = gv (rho sin a + z cos a) - const
            ca, sa = sp[4], sp[5]
            hp = ca * rhop - sa * dz
            hl, hh = hp, hp + ca * curv
            vp = gv * (sa * rhop + ca * dz)
            vl, vh = vp, vp + gv * sa * curv
    if kind == PLANE:
        ul, uh = _nmax(ul, -gu * dlen), _nmin(uh, gu * dlen)
    elif dxy > 0.0:
        ul, uh = _nmax(ul, -gu * dxy), _nmin(uh, gu * dxy)
    vl, vh = _nmax(vl, -gv * dlen), _nmin(vh, gv * dlen)
    if smooth:
        tul, tuh = _nmax(T_u - eu, -tu_all), _nmin(T_u + eu, tu_all)
        tvl, tvh = _nmax(T_v - ev, -tv_all), _nmin(T_v + ev, tv_all)
    else:
        tul, tuh, tvl, tvh = -tu_all, tu_all, -tv_all, tv_all
    # and within the signed ranges over the reachable cells (a sign kept across cells)
    tul, tuh = _nmax(tul, tu_lo), _nmin(tuh, tu_hi)
    tvl, tvh = _nmax(tvl, tv_lo), _nmin(tvh, tv_hi)
    pul, puh = _ivmul(tul, tuh, ul, uh)
    pvl, pvh = _ivmul(tvl, tvh, vl, vh)
    widen = SLOPE_ROUNDING * ulp_eps * lip
    slo = hl - puh - pvh - widen
    shi = hh - pul - pvl + widen
    if not (slo >= -lip):
        slo = -lip
    if not (shi <= lip):
        shi = lip
    gd = hp - T_u * up - T_v * vp
    # the range test: over the stretch h stays above (or below) T's range over every cell it
    # can reach (h lies above its tangent line at t, convex along the ray; it grows at most at hh)
    if span_eff > 0.0:
        margin = ulp_eps * (size + t_abs)
        if (h + _nmin(0.0, hp) * span_eff - float(c[5]) > margin
                or h + _nmax(0.0, hh) * span_eff + float(c[4]) < -margin):
            dom = _nmax(dom, span_eff)
    return g, eps_g, lip, span_eff, dom, slo, shi, gd, inside


@kernel
def cell_span(ob, ray, t):
    """The t length over which the ray at o + t d moves by at most one texel cell in u and in
    v (``|grad u| |d_xy| span <= 1 / W``, ``|grad v| |d| span <= 1 / H``; gradients at the point,
    so a guess for the march's next stretch, not a bound)."""
    kind, sp, grad, A = ob[0], ob[1], ob[2], ob[3]
    ox, oy, oz, dx, dy, dz, dlen, dxy = ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6], ray[8]
    H, W = A.shape
    x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
    if kind == PLANE:
        su, sv = grad[0] * dlen * W, grad[1] * dlen * H
    else:
        su = dxy * W / (TWO_PI * math.hypot(x, y)) if dxy > 0.0 else 0.0
        gv = 1.0 / (math.pi * math.sqrt(x * x + y * y + z * z)) if kind == SPHERE else grad[1]
        sv = gv * dlen * H
    return 1.0 / max(su, sv)


@kernel(inline="always")
def _ray(rays, r):
    return (rays[r, 0], rays[r, 1], rays[r, 2], rays[r, 3], rays[r, 4], rays[r, 5], rays[r, 6], rays[r, 7],
            rays[r, 8], rays[r, 9])


@parallel_kernel
def bracket_rows(ob, rays, ends, factors, floor_ulps, out):
    """``refine._bracket_end`` on each ray: ``ends`` (n, 4) lo, the mesh's t, the slab reach
    past it, hi; ``factors`` the multiples of the reach tried in turn.  Writes ``out`` (n, 2):
    the first trial point in the domain whose g is reliably of the sign opposite to g before
    the slab, and g there (NaN, NaN: none)."""
    lscale = ob[9][3]
    for r in prange(rays.shape[0]):
        ray = _ray(rays, r)
        lo, t_mesh, reach, hi = ends[r, 0], ends[r, 1], ends[r, 2], ends[r, 3]
        # the mesh's own t carries float64 rounding: never closer than a few hundred ulps
        reach = _nmax(reach, floor_ulps * EPS * (abs(t_mesh) * ray[6] + lscale))
        before = _nmax(lo, t_mesh - (reach if math.isfinite(reach) else 0.0))
        g0, e0, _, _, _, _, _, _, in0 = terms(ob, ray, before, 0.0, False)
        if not (abs(g0) > e0 and in0):
            g0, e0, _, _, _, _, _, _, _ = terms(ob, ray, lo, 0.0, False)
        out[r, 0], out[r, 1] = NAN, NAN
        if abs(g0) > e0:
            for f in factors:
                t = _nmin(t_mesh + f * reach, hi)
                g, e, _, _, _, _, _, _, inside = terms(ob, ray, t, 0.0, False)
                if inside and abs(g) > e and _sign(g) != _sign(g0):
                    out[r, 0], out[r, 1] = t, g
                    break


@kernel(inline="always")
def _step(g, eps_g, lip, span_eff, dom, slo, shi):
    """The certified step from a point (module docstring of ``refine``): (step, reach)."""
    mag = abs(g) - eps_g
    if mag > 0.0:
        dec = -slo if g > 0.0 else shi                  # fastest decrease of |g| on the stretch
        reach = mag / lip
        if dec <= 0.0:
            reach = INF
        elif mag / dec > reach:
            reach = mag / dec
    elif mag == mag:
        reach = 0.0
    else:
        reach = NAN
    return _nmax(_nmin(reach, span_eff), dom), reach


@kernel(inline="always")
def _past_root(g, eps_g, span_eff, slo, shi):
    """How far past the point a trial for the opposite sign goes: where the enclosure's slowest
    decrease of |g| over the stretch (``shi`` where g > 0, ``-slo`` where g < 0) has taken g
    across zero by ``3 eps_g`` beyond the rounding of g here (a sign sure to be read there, g being
    evaluated within eps_g); NaN where that is not within the stretch.  Only a guess for the
    trial: any point of reliable opposite sign closes a bracket."""
    slow = -shi if g > 0.0 else slo
    if slow > 0.0:
        far = (abs(g) + 4.0 * eps_g) / slow
        if far <= span_eff:
            return far
    return NAN


@kernel
def _march_ray(ob, ray, lo_r, hi_r, tb, fb, gap, max_steps, search):
    """The march of one ray (``march_rows``): returns (status, steps, t_a, t_b, a, g(a), g(t_b),
    the last march point with a reliable sign, g there, and the first touch's ends: NaN if none)."""
    bracket = math.isfinite(tb)
    ta = lo_r
    stop = tb if bracket else hi_r
    span = _nmax(stop - lo_r, 0.0)
    a, fa = ta, NAN
    side, steps, stat, probes = 0, 0, 0, 0
    trial, p_t, p_g = NAN, NAN, NAN
    cell_ok, tried_cell = True, False
    touch_a, touch_b = NAN, NAN
    if stop < lo_r:
        stat = 1
    if lo_r <= stop:
        while True:
            g, eps_g, lip, span_eff, dom, slo, shi, gd, inside_a = terms(ob, ray, ta, span)
            # the last point with a reliable sign since the last skip over the outside of
            # the domain (certified steps cross no root of g extended beyond the domain)
            if abs(g) > eps_g:
                p_t, p_g = ta, g
            if not math.isfinite(fa):
                fa = g
            # Illinois on [a, b]: the trial proposed last round, evaluated now
            if bracket and math.isfinite(trial):
                gm, em, _, _, _, _, _, _, inside_m = terms(ob, ray, trial, 0.0, False)
                steps += 1
                if inside_m and abs(gm) > em:
                    if _sign(gm) == _sign(fb):
                        if side == 1:
                            fa *= 0.5
                        tb, fb, side = trial, gm, 1
                    else:
                        if side == -1:
                            fb *= 0.5
                        a, fa, side = trial, gm, -1
            steps += 1
            # the certified step
            if ta >= a:
                a, fa = ta, g
            step, reach = _step(g, eps_g, lip, span_eff, dom, slo, shi)
            if not inside_a and not (step <= reach):
                # a skip to the domain: the sign is open, and a bracket held from before it
                # may close on a root outside the domain (the march goes on without it)
                p_t, p_g = NAN, NAN
                if bracket:
                    bracket, tb, fb, trial = False, NAN, NAN, NAN
            # the next stretch: longer where this one was root-free as a whole (x4 where
            # no decrease of |g| was possible on it, x2 else), else twice the reach
            if reach >= span_eff:
                span = (4.0 if reach == INF else 2.0) * span_eff
                tried_cell = False
            else:
                span = 2.0 * reach
                if tried_cell:
                    cell_ok = False                    # the cell-long stretch fell short: not again
                tried_cell = False
                if cell_ok and abs(g) > eps_g and g * gd > 0.0:
                    # |g| grows here (a ray leaving the surface): try what one texel cell spans,
                    # where the enclosure is tight, instead of creeping up from a tiny reach
                    cell = cell_span(ob, ray, ta)
                    if cell > span:
                        span, tried_cell = cell, True
                if abs(g) > eps_g and g * gd > 0.0 and BACKOFF * span_eff > span:
                    # moving away from the surface, a stretch falls short where it reaches a
                    # steep cell (a cliff of the texture): the next one backs off to a share
                    # of it, not to the tiny reach next to the cliff
                    span = BACKOFF * span_eff
            if dom >= span_eff and dom > 0.0:
                span = 2.0 * dom                   # a skip (domain, shell, polar band)
            newton, far = NAN, NAN           # Newton's distance to the root ahead; the enclosure's past it
            if abs(g) > eps_g and g * gd < 0.0:
                newton = abs(g) / abs(gd)
                far = _past_root(g, eps_g, span_eff, slo, shi)
            t_prev = ta
            t_new = ta + step
            ta = _nmin(t_new, tb) if bracket else t_new
            # no stretch past the end of what is to be proven (the bracket's end, or hi): cells
            # beyond it would only widen the enclosure
            left = (tb if bracket else hi_r) - ta
            if left > 0.0 and span > left:
                span = left
            # the float64 floor of the root: how far past a point within eps_g of zero g
            # can be of reliable sign (2 eps_g over the slope there)
            floor = _nmax(2.0 * eps_g / abs(gd), 4.0 * EPS * abs(ta)) if abs(gd) > 0.0 else INF
            tt, probe = NAN, False
            stalled = step <= 4 * EPS * abs(ta)
            if search and not bracket and ta < hi_r:
                if newton == newton and reach < span_eff and not stalled:
                    tt = _nmin(t_prev + (far if far == far else 2.0 * newton), hi_r)
                elif (inside_a and (abs(g) <= eps_g or stalled) and p_g == p_g
                      and probes < MAX_PROBES and floor < INF):
                    tt = _nmin(ta + floor * 2.0 ** probes, hi_r)
                    probes += 1
                    probe = True
                if tt > ta:
                    gt, et, _, _, _, _, _, _, inside = terms(ob, ray, tt, 0.0, False)
                    steps += 1
                    if inside and p_g == p_g and abs(gt) > et and _sign(gt) != _sign(p_g):
                        bracket = True
                        tb, fb, a, fa = tt, gt, t_prev, g
                    elif probe and inside and abs(g) <= eps_g and abs(gt) > et and _sign(gt) == _sign(p_g):
                        # a touch: g came within its rounding floor at t_a and has the same sure
                        # sign past it, so whether the ray crossed the surface (twice) between is
                        # below float64's resolution.  The first touch is kept; the march goes on
                        # from past it (what it proves from there holds after the touch)
                        if not touch_a == touch_a:
                            touch_a, touch_b = ta, tt
                        ta, p_t, p_g, a, fa = tt, tt, gt, tt, gt
                        stalled = False
            done_free = (not bracket) and ta >= hi_r
            done_root = bracket and (tb - ta <= gap)
            if done_free:
                stat = 1
            stuck = stalled and probes >= MAX_PROBES
            if done_free or done_root or stuck or steps >= max_steps:
                break
            if bracket:
                if abs(g) <= eps_g or stalled:
                    # the lower end sits within the rounding floor of a root: try past it,
                    # doubling from the floor, for a sure sign (it closes the bracket)
                    first = floor if floor < INF else 0.5 * gap
                    m = _nmin(ta + first * 2.0 ** probes, 0.5 * (ta + tb))
                    probes += 1
                elif far == far and ta < t_prev + far < tb:
                    m = t_prev + far                   # just past the root, by the enclosure
                elif newton == newton and 4.0 * newton > tb - t_prev:
                    # the root Newton predicts lies in the bracket's far three quarters: the march
                    # comes closer first (a trial would hardly shrink t_b; it costs an evaluation)
                    m = NAN
                elif newton == newton and ta < t_prev + 2.0 * newton < tb:
                    m = t_prev + 2.0 * newton          # Newton's step from t_a, overshot
                else:
                    aa = _nmax(a, ta)
                    m = tb - fb * (tb - aa) / (fb - fa)
                    if not math.isfinite(m) or m <= aa or m >= tb:
                        m = 0.5 * (aa + tb)
                trial = m
    return stat, steps, ta, tb, a, fa, fb, p_t, p_g, touch_a, touch_b


@parallel_kernel
def march_rows(ob, rays, ends, cfg, workers, res, ints):
    """The march of ``refine.march`` on each ray (its loop, one ray at a time).

    ``ends`` (n, 4): lo, hi, bracket end b (NaN: none) and g there; ``cfg`` (gap, max_steps,
    search).  Writes ``res`` (n, 9): t_a, t_b (NaN: no bracket), Illinois' a and g there,
    g(t_b), the last march point with a reliable sign and g there, the first touch's ends (NaN:
    none: ``refine``, module docstring); ``ints`` (n, 2): status (1
    where the stretch was proven root-free, or was empty, or a bracket is held; the
    bracket's sign-change check is the caller's) and the evaluations.  With ``search``, a
    row without a bracket tries Newton's overshot prediction of the root ahead where its
    step falls short of its stretch, and holds a bracket from there on when the sign there
    is reliably the other one.

    The rays go in chunks of ``CHUNK`` rows dealt round-robin to ``workers`` threads
    (``idm._numba_config.interleaved_workers``): the costly rays of a frame sit together (at
    silhouettes), and numba's prange hands each thread one contiguous share.  Which thread
    marches a ray never changes its result."""
    gap, max_steps, search = cfg
    n = rays.shape[0]
    nchunks, nt = dealt_chunks(n, CHUNK, workers)
    for w in prange(nt):
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, CHUNK, n)
            for r in range(lo, hi):
                stat, steps, ta, tb, a, fa, fb, p_t, p_g, touch_a, touch_b = _march_ray(
                    ob, _ray(rays, r), ends[r, 0], ends[r, 1], ends[r, 2], ends[r, 3], gap, max_steps, search)
                ints[r, 0], ints[r, 1] = stat, steps
                res[r, 0], res[r, 1], res[r, 2], res[r, 3] = ta, tb, a, fa
                res[r, 4], res[r, 5], res[r, 6], res[r, 7], res[r, 8] = fb, p_t, p_g, touch_a, touch_b
