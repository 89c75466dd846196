"""numba kernels of the certified refinement (``reference_mesh.refine``): the march per ray.

The proof is the one derived in ``reference_mesh.refine`` (module docstring); these kernels
evaluate the same formulas, in the same order of operations, one ray at a time, so a ray's
march takes the same steps as the vectorised description there (results agree to the
rounding of ``atan2``/``hypot`` between numpy and numba; the tests compare them with an
independent numpy version).  They use only the scene model's point map and evaluation
(``idm.surfaces._kernels.to_uvh``) and the reconstruction (``idm.texture._kernels``),
never idm's search.

Conventions: scalars in, tuples out; ``np.maximum``/``np.minimum`` semantics (NaN wins) are
kept by ``_nmax``/``_nmin`` where a NaN can arise (a point on the axis: infinite
``|grad u|`` times a zero reach).  Rays are independent: ``march_rows`` and
``point_terms`` loop over them with ``prange``, so results do not depend on the thread count.

Object encoding (``refine.ObjectField.kernel_args``): ``kind, sp`` from
``idm.surfaces._kernels.pack_surface``; ``grad`` = (|grad u|, |grad v|) where they are
constant (plane: both; cylinder, cone: v), ``A, interp, periodic`` the texture;
``levels, radii, second`` the derivative tables (``refine._DerivativeTables``);
``consts`` = (max|T|, T_min, T_max, local length scale, G_ROUNDING_ULPS x eps,
SPAN_AXIS_FRACTION).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from idm._numba_config import kernel, parallel_kernel
from idm.surfaces._kernels import PLANE, SPHERE, TWO_PI, to_uvh
from idm.texture._kernels import MIDPOINT4, reconstruct, value

NAN = np.nan
INF = np.inf
EPS = float(np.finfo(np.float64).eps)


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


@kernel
def terms(kind, sp, grad, A, interp, periodic, levels, radii, second, consts,
          ox, oy, oz, dx, dy, dz, dlen, onorm, t, span):
    """At o + t d: (g, eps_g, Lipschitz constant over [t, t + span'], span', t distance to the
    domain and shell), as ``ObjectField.step_terms`` of the numpy description."""
    t_abs, t_min, t_max, lscale, ulp_eps, axis_fraction = consts
    x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
    u, v, h = to_uvh(kind, sp, x, y, z)
    T, T_u, T_v = reconstruct(A, interp, periodic, u, v)
    g = h - T
    if kind == PLANE:
        span_eff = span
        gu, gv = grad[0], grad[1]
        du = _nmax(0.0, _nmax(-u, u - 1.0)) * sp[0]
        dv = _nmax(0.0, _nmax(-v, v - 1.0)) * sp[1]
        dom = _nmax(du, dv) / dlen
    else:
        rho = math.hypot(x, y)
        span_eff = _nmin(span, axis_fraction * rho / dlen)
        move = dlen * span_eff
        gu = 1.0 / (TWO_PI * (rho - move))
        if kind == SPHERE:
            gv = 1.0 / (math.pi * (math.sqrt(x * x + y * y + z * z) - move))
            dom = 0.0
        else:
            gv = grad[1]
            dom = _nmax(0.0, _nmax(-v, v - 1.0)) / gv / dlen
    move = dlen * span_eff
    du, dv = gu * move, gv * move
    H, W = A.shape
    row, col = _cell(H, W, periodic, u, v)
    # max|T_u|, max|T_v| over the reachable cells (the dilated tables)
    need = _nmax(np.ceil(du * W), np.ceil(dv * H))
    if not math.isfinite(need):
        need = INF
    level = 0
    while level < len(radii) and radii[level] < need:
        level += 1
    tu, tv = levels[level, 0, row, col], levels[level, 1, row, col]
    # the Taylor bound inside one smooth piece
    xf, yf = u * W - 0.5, v * H - 0.5
    f, gg = xf - np.floor(xf), yf - np.floor(yf)
    df, dg = du * W, dv * H
    inside = (f - df >= 0) and (f + df < 1) and (gg - dg >= 0) and (gg + dg < 1)
    if interp == MIDPOINT4:
        inside = inside and (abs(gg - f) > df + dg) and (abs(gg + f - 1) > df + dg)
    if inside:
        tuu, tuv, tvv = second[0, row, col], second[1, row, col], second[2, row, col]
        tu = _nmin(tu, abs(T_u) + tuu * du + tuv * dv)
        tv = _nmin(tv, abs(T_v) + tuv * du + tvv * dv)
    a, b = tu * gu, tv * gv
    lip_rel = math.sqrt(1.0 + a * a + b * b)
    size = onorm + abs(t) * dlen + lscale
    eps_g = ulp_eps * (size * lip_rel + t_abs)
    shell = _nmax(h - t_max, t_min - h) - ulp_eps * size
    dom = _nmax(dom, shell / dlen)
    return g, eps_g, dlen * lip_rel, span_eff, dom


@kernel(inline="always")
def _g(kind, sp, A, interp, periodic, ox, oy, oz, dx, dy, dz, t):
    u, v, h = to_uvh(kind, sp, ox + t * dx, oy + t * dy, oz + t * dz)
    return h - value(A, interp, periodic, u, v)


@parallel_kernel
def point_terms(kind, sp, grad, A, interp, periodic, levels, radii, second, consts,
                o, d, dlen, onorm, t, g_out, eps_out, in_out):
    """g, eps_g and whether the point is in the (u, v) domain, at o + t d (span 0)."""
    for r in prange(len(t)):
        g, eps_g, _, _, _ = terms(kind, sp, grad, A, interp, periodic, levels, radii, second,
                                  consts, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2],
                                  dlen[r], onorm[r], t[r], 0.0)
        x, y, z = o[r, 0] + t[r] * d[r, 0], o[r, 1] + t[r] * d[r, 1], o[r, 2] + t[r] * d[r, 2]
        u, v, _ = to_uvh(kind, sp, x, y, z)
        g_out[r], eps_out[r] = g, eps_g
        if kind == SPHERE:
            in_out[r] = True
        elif kind == PLANE and not (0.0 <= u <= 1.0):
            in_out[r] = False
        else:
            in_out[r] = 0.0 <= v <= 1.0


@parallel_kernel
def march_rows(kind, sp, grad, A, interp, periodic, levels, radii, second, consts,
               o, d, dlen, onorm, lo, hi, b, gb, gap, max_steps, status, ta_out, tb_out, a_out,
               fa_out, fb_out, pt_out, pg_out, steps_out):
    """The march of ``refine.march`` on each ray (its loop, one ray at a time).

    Writes per ray: status (1 where the stretch was proven root-free, or was empty; the
    bracket's sign-change check is the caller's), t_a, t_b, Illinois' a and g there, g(t_b),
    the last march point with a reliable sign and g there, and the evaluations."""
    for r in prange(len(lo)):
        ox, oy, oz, dx, dy, dz = o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2]
        dl, on, lo_r, hi_r = dlen[r], onorm[r], lo[r], hi[r]
        tb, fb = b[r], gb[r]
        bracket = math.isfinite(tb)
        ta = lo_r
        stop = tb if bracket else hi_r
        span = _nmax(stop - lo_r, 0.0)
        a, fa = ta, NAN
        side, unsure, steps, stat = 0, 0, 0, 0
        trial, p_t, p_g = NAN, NAN, NAN
        if stop < lo_r:
            stat = 1
        if lo_r <= stop:
            while True:
                g, eps_g, lip, span_eff, dom = terms(kind, sp, grad, A, interp, periodic, levels,
                                                     radii, second, consts, ox, oy, oz, dx, dy,
                                                     dz, dl, on, ta, span)
                if abs(g) > eps_g:
                    p_t, p_g = ta, g
                if not math.isfinite(fa):
                    fa = g
                # Illinois on [a, b]: the trial proposed last round, evaluated now
                if bracket and math.isfinite(trial):
                    gm = _g(kind, sp, A, interp, periodic, ox, oy, oz, dx, dy, dz, trial)
                    if abs(gm) > eps_g:
                        if _sign(gm) == _sign(fb):
                            if side == 1:
                                fa *= 0.5
                            tb, fb, side = trial, gm, 1
                        else:
                            if side == -1:
                                fb *= 0.5
                            a, fa, side = trial, gm, -1
                    else:
                        unsure += 1
                steps += 1
                # the certified step
                if ta >= a:
                    a, fa = ta, g
                reach = _nmax(abs(g) - eps_g, 0.0) / lip
                step = _nmax(_nmin(reach, span_eff), dom)
                span = 2.0 * span_eff if reach >= span_eff else 2.0 * reach
                t_new = ta + step
                ta = _nmin(t_new, tb) if bracket else t_new
                stalled = step <= 4 * EPS * abs(ta)
                done_free = (not bracket) and ta >= hi_r
                done_root = bracket and (tb - ta <= gap)
                if done_free:
                    stat = 1
                stuck = stalled and ((not bracket) or unsure >= 3)
                if done_free or done_root or stuck or steps >= max_steps:
                    break
                if bracket:
                    aa = _nmax(a, ta)
                    m = tb - fb * (tb - aa) / (fb - fa)
                    if not math.isfinite(m) or m <= aa or m >= tb:
                        m = 0.5 * (aa + tb)
                    # after a trial on rounding noise, try just above it (a sure inside sign
                    # there closes the bracket to within the gap)
                    if unsure > 0 and math.isfinite(trial):
                        m = _nmin(trial + 0.5 * gap * unsure, 0.5 * (trial + tb))
                    trial = m
        status[r] = stat
        ta_out[r], tb_out[r], a_out[r], fa_out[r], fb_out[r] = ta, tb, a, fa, fb
        pt_out[r], pg_out[r], steps_out[r] = p_t, p_g, steps
