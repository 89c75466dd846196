"""The certified march of ``reference_mesh.refine`` in plain, vectorised numpy.

An independent slow version for the tests only: the library runs the march one ray at a
time in numba (``reference_mesh/_kernels_refine.py``); this is the description of the module
docstring of ``reference_mesh.refine`` written over arrays of rays, with the surfaces' and
textures' numpy evaluations (``Surface.to_uvh``, ``HeightTexture.evaluate``).  The tests
check that both take the same steps and give the same results up to rounding.
"""

from __future__ import annotations

import numpy as np

from idm.surfaces import Plane, Sphere
from reference_mesh.refine import (finish_march, EPS, G_ROUNDING_ULPS,
                                   MAX_STEPS, SPAN_AXIS_FRACTION)
from reference_mesh.tolerances import cell_index


def _local(tables, u, v, du, dv, Tu, Tv):
    tex = tables.texture
    H, W = tex.shape
    x, y = u * W - 0.5, v * H - 0.5
    f, g = x - np.floor(x), y - np.floor(y)
    df, dg = du * W, dv * H
    inside = (f - df >= 0) & (f + df < 1) & (g - dg >= 0) & (g + dg < 1)
    if tex.interpolation == "midpoint4":
        inside &= (np.abs(g - f) > df + dg) & (np.abs(g + f - 1) > df + dg)
    row, col = cell_index(tex, u, v)
    tuu, tuv, tvv = tables.second[:, row, col]
    tu = np.abs(Tu) + tuu * du + tuv * dv
    tv = np.abs(Tv) + tuv * du + tvv * dv
    return np.where(inside, tu, np.inf), np.where(inside, tv, np.inf)


def _lookup(tables, u, v, du, dv):
    H, W = tables.texture.shape
    need = np.maximum(np.ceil(du * W), np.ceil(dv * H))
    need = np.where(np.isfinite(need), need, np.inf)
    level = np.searchsorted(tables.radii, need)
    row, col = cell_index(tables.texture, u, v)
    out = tables.levels[level, :, row, col]
    return out[:, 0], out[:, 1]


def g_and_domain(field, o, d, t):
    X = o + t[:, None] * d
    u, v, h = field.surface.to_uvh(X)
    return h - field.obj.texture(u, v), field.surface.in_domain(u, v)


def step_terms(field, o, d, dlen, t, span):
    X = o + t[:, None] * d
    s = field.surface
    u, v, h = s.to_uvh(X)
    T, T_u, T_v = field.obj.texture.evaluate(u, v)
    g = h - T
    if isinstance(s, Plane):
        span_eff = span
        gu, gv = field.grad_u, field.grad_v
        du = np.maximum(0.0, np.maximum(-u, u - 1.0)) * s.size[0]
        dv = np.maximum(0.0, np.maximum(-v, v - 1.0)) * s.size[1]
        dom = np.maximum(du, dv) / dlen
    else:
        rho = np.hypot(X[:, 0], X[:, 1])
        span_eff = np.minimum(span, SPAN_AXIS_FRACTION * rho / dlen)
        move = dlen * span_eff
        with np.errstate(divide="ignore"):
            gu = 1.0 / (2 * np.pi * (rho - move))
            if isinstance(s, Sphere):
                gv = 1.0 / (np.pi * (np.linalg.norm(X, axis=1) - move))
                dom = np.zeros_like(g)
            else:
                gv = field.grad_v
                dom = np.maximum(0.0, np.maximum(-v, v - 1.0)) / gv / dlen
    move = dlen * span_eff
    with np.errstate(invalid="ignore"):
        du, dv = gu * move, gv * move
    tu, tv = _lookup(field.tables, u, v, du, dv)
    lu, lv = _local(field.tables, u, v, du, dv, T_u, T_v)
    tu, tv = np.minimum(tu, lu), np.minimum(tv, lv)
    lip_rel = np.sqrt(1.0 + (tu * gu) ** 2 + (tv * gv) ** 2)
    size = np.linalg.norm(o, axis=1) + np.abs(t) * dlen + field.length_scale
    eps_g = G_ROUNDING_ULPS * EPS * (size * lip_rel + field.tables.t_abs)
    shell = np.maximum(h - field.t_max, field.t_min - h) - G_ROUNDING_ULPS * EPS * size
    dom = np.maximum(dom, shell / dlen)
    return g, eps_g, dlen * lip_rel, span_eff, dom


def march(field, o, d, lo, hi, b=None, gb=None, gap=0.0, max_steps=MAX_STEPS):
    """``reference_mesh.refine.march`` over arrays: (status, t_a, t_b, root, steps)."""
    n = len(o)
    dlen = np.linalg.norm(d, axis=1)
    ta = lo.astype(np.float64).copy()
    tb = np.full(n, np.nan) if b is None else np.asarray(b, np.float64).copy()
    fb = np.full(n, np.nan) if gb is None else np.asarray(gb, np.float64).copy()
    bracket = np.isfinite(tb)
    status = np.zeros(n, np.int8)
    steps = np.zeros(n, np.int64)
    span = np.maximum(np.where(bracket, tb, hi) - lo, 0.0)
    a, fa = ta.copy(), np.full(n, np.nan)
    side = np.zeros(n, np.int8)
    trial = np.full(n, np.nan)
    unsure = np.zeros(n, np.int64)
    p_t, p_g = np.full(n, np.nan), np.full(n, np.nan)
    stop = np.where(bracket, tb, hi)
    status[stop < lo] = 1
    active = np.flatnonzero(lo <= stop)
    while active.size:
        idx = active
        g, eps_g, lip, span_eff, dom = step_terms(field, o[idx], d[idx], dlen[idx], ta[idx], span[idx])
        reliable = np.abs(g) > eps_g
        p_t[idx[reliable]], p_g[idx[reliable]] = ta[idx[reliable]], g[reliable]
        fresh = ~np.isfinite(fa[idx])
        fa[idx[fresh]] = g[fresh]
        br = bracket[idx] & np.isfinite(trial[idx])
        if np.any(br):
            j = idx[br]
            gm, _ = g_and_domain(field, o[j], d[j], trial[j])
            sure = np.abs(gm) > eps_g[br]
            inside = sure & (np.sign(gm) == np.sign(fb[j]))
            outside = sure & ~inside
            on_b, on_a = j[inside], j[outside]
            fa[on_b[side[on_b] == 1]] *= 0.5
            tb[on_b], fb[on_b], side[on_b] = trial[on_b], gm[inside], 1
            fb[on_a[side[on_a] == -1]] *= 0.5
            a[on_a], fa[on_a], side[on_a] = trial[on_a], gm[outside], -1
            unsure[j[~sure]] += 1
        steps[idx] += 1
        ahead = ta[idx] >= a[idx]
        a[idx[ahead]], fa[idx[ahead]] = ta[idx[ahead]], g[ahead]
        reach = np.maximum(np.abs(g) - eps_g, 0.0) / lip
        step = np.maximum(np.minimum(reach, span_eff), dom)
        span[idx] = np.where(reach >= span_eff, 2.0 * span_eff, 2.0 * reach)
        t_new = ta[idx] + step
        ta[idx] = np.where(bracket[idx], np.minimum(t_new, tb[idx]), t_new)
        stalled = step <= 4 * EPS * np.abs(ta[idx])
        done_free = ~bracket[idx] & (ta[idx] >= hi[idx])
        done_root = bracket[idx] & (tb[idx] - ta[idx] <= gap)
        status[idx[done_free]] = 1
        stuck = stalled & (~bracket[idx] | (unsure[idx] >= 3))
        out = done_free | done_root | stuck | (steps[idx] >= max_steps)
        keep = idx[~out & bracket[idx]]
        if keep.size:
            aa, bb, f1, f2 = np.maximum(a[keep], ta[keep]), tb[keep], fa[keep], fb[keep]
            with np.errstate(divide="ignore", invalid="ignore"):
                m = bb - f2 * (bb - aa) / (f2 - f1)
            bad = ~np.isfinite(m) | (m <= aa) | (m >= bb)
            m = np.where(bad, 0.5 * (aa + bb), m)
            noisy = unsure[keep] > 0
            last = trial[keep]
            m = np.where(noisy & np.isfinite(last), np.minimum(last + 0.5 * gap * unsure[keep], 0.5 * (last + bb)), m)
            trial[keep] = m
        active = idx[~out]
    return finish_march(field, o, d, bracket, status, ta, tb, a, fa, fb, p_t, p_g, steps)


class NumpyPoints:
    """``field`` with its point terms (g, eps_g, in the domain) computed here in numpy
    instead of by the kernel: what the production bracket search is run on below."""

    def __init__(self, field):
        self.field = field
        self.length_scale = field.length_scale

    def point_terms(self, o, d, t):
        g, eps_g, _, _, _ = step_terms(self.field, o, d, np.linalg.norm(d, axis=1), t, np.zeros(len(o)))
        _, inside = g_and_domain(self.field, o, d, t)
        return g, eps_g, inside


def bracket_end(field, o, d, lo, t_mesh, reach, hi):
    """``reference_mesh.refine._bracket_end`` on the numpy point terms: (b, g(b))."""
    from reference_mesh.refine import _bracket_end

    return _bracket_end(NumpyPoints(field), o, d, lo, t_mesh, reach, hi)
