"""Exact hits on the displaced surface, certified: the refinement step of the reference mesh.

The mesh says which sheet of which object a ray meets first (up to the
triangle's certified bound, ``tolerances.triangle_bounds``); this module finds
the ray's first root of the exact height function of that object,

    g(t) = h(X(t)) - T(u(X(t)), v(X(t))),     X(t) = o + t d (object frame),

through the surface's inverse map (``Surface.to_uvh``) and the texture's
reconstruction (``HeightTexture.evaluate``) only, never idm's search, and proves
the result.

The proof
---------
*Lipschitz bound.*  On all four surfaces the gradients of h, u and v are
mutually orthogonal (sphere: radial, azimuthal, polar; cylinder and cone:
radial-normal, azimuthal, along the generator; plane: the axes), ``|grad h| = 1``,
``|grad u| = 1 / (2 pi rho)`` (rho the distance to the axis; ``1 / s_x`` on the
plane) and ``|grad v|`` is ``1 / (pi r)`` (sphere, r the distance to the centre),
``1 / L`` (cylinder), ``cos a / L`` (cone), ``1 / s_y`` (plane).  Hence

    |g'(t)| <= |d| sqrt(1 + (max|T_u| |grad u|)^2 + (max|T_v| |grad v|)^2) = Lip

over any stretch of the ray where those maxima hold; sharper off the plane, since the
azimuthal component of d is at most ``|d_xy|`` (its part in the xy-plane), ``|g'| <= |d|
sqrt(1 + (max|T_v| |grad v|)^2) + max|T_u| |grad u| |d_xy|`` (the smaller of the two is
used).  Over the stretch ``[t, t + span]`` the ray moves at most ``|d| span`` (local
units), so r drops by at most that much, and rho by at most ``|d_xy| span`` (the span is
capped to keep both above half their value, so ``|grad u|``, ``|grad v|`` stay finite; a
ray parallel to the axis keeps rho and u constant and is not capped by it), and u, v move by
at most ``|grad u| |d_xy| span`` and ``|grad v| |d| span``: ``max|T_u|`` and ``max|T_v|`` are taken over the texel
cells within that many cells of the current one (per-cell bounds of
``tolerances.texture_derivative_bounds``, dilated by powers of two, in
``_DerivativeTables``).  T is continuous across creases and across the seam,
so one Lipschitz constant holds across them.

*Slope enclosure.*  Along the ray ``g' = h' - T_u u' - T_v v'`` with ``h' = grad h . d``
etc. in closed form at t (sphere: ``h' = X . d / r``, ``u' = (x d_y - y d_x) / (2 pi rho^2)``,
``v' = (rho d_z - z rho') / (pi r^2)``; cylinder and cone through ``rho' = (x d_x + y d_y) /
rho``; plane: constants).  Over ``[t, t + span]``: h is convex along any line off the
plane (``r'' = (|d|^2 - r'^2) / r >= 0``, likewise rho), so h' only grows, by at most span
times ``|d|^2 / r_min`` (``|d_xy|^2 / rho_min``); u' moves by at most span times
``|d_xy|^2 / (2 pi rho_min^2)`` (the Hessian of the azimuth), the sphere's v' by span times
``|d|^2 (1 / r_min^2 + 1 / (r_min rho_min)) / pi``, the cone's v' only grows (by
``cos a sin a |d_xy|^2 / (L rho_min)`` times span); all clipped to the Lipschitz magnitudes
above.  T_u, T_v lie in their value at t plus or minus the second-derivative bounds times the
(u, v) reach inside one smooth piece, else in plus or minus the dilated tables, and always in
their signed ranges over the cells the stretch can reach (per-cell ranges of
``tolerances.texture_derivative_bounds``, dilated like the tables: a sign kept across cells keeps
the product's sign).  Interval
products give ``[g'_lo, g'_hi]`` over the stretch, widened by ``SLOPE_ROUNDING x
G_ROUNDING_ULPS`` ulps of Lip and intersected with ``[-Lip, Lip]``
(``tests/test_reference_mesh_certified.py`` checks it against divided differences of g).

*March.*  If ``|g(t)| > eps_g`` (eps_g bounds the float64 error of evaluating g,
below), g has no root in ``[t, t + (|g(t)| - eps_g) / dec]``, dec the fastest decrease of
``|g|`` the enclosure allows (``-g'_lo`` where g > 0, ``g'_hi`` where g < 0; none: the whole
stretch; never less than ``(|g| - eps_g) / Lip``): the march steps by that much (never
beyond ``span``, itself never past the bracket's end or ``hi``: cells beyond them would only
widen the enclosure) and so proves, step by step, that g has no root between the start of the
object's bounding ball and the current point ``t_a``.  Near a simple root the step is
Newton's from below (quadratic convergence); past a near-tangency the signed enclosure lets
the ray move away in a few steps.  Outside the surface's (u, v) domain (beyond a cylinder's
or cone's open end, off a plane's edges) the step may also be the distance to the domain
(``|grad v|`` is constant there, so the slab distance is exact), outside the shell
``T_min <= h <= T_max`` the distance to the shell (``|grad h| = 1``), and on the sphere the
whole span where h's range over it (``h(t) +- |d| span``) clears the range of T over every
cell of the rows of cells v can reach (``|grad v| = 1 / (pi r)``; any u: the poles); and on
every surface the whole stretch where h over it (above its tangent line at t, h being convex
along the ray; growing at most at the enclosure's bound of h') stays above the largest T, or
below the smallest, over every cell the stretch can reach (per-cell ranges of
``HeightTexture.cell_bounds``, dilated like the tables), by ``eps_g``'s margin.  A
root is a sign change inside the domain: entering it, the march takes the sign there as its
reference.

*Search.*  Where no bracket is given (a mesh miss, a mesh hit without a bracket, another
object, a shadow segment) and the step falls short of its stretch while g heads for zero,
g is tried just past the root the slope enclosure allows, at ``t + (|g| + 4 eps_g) / s`` where
``s > 0`` is the slowest decrease of ``|g|`` the enclosure admits over the stretch (g is then of
the other sign there by ``3 eps_g``), or where the enclosure admits none within it, at Newton's
prediction overshot twice, ``t + 2 |g| / |g'(t)|``; a reliable sign there opposite to the march's, in the domain, is a bracket (below).  Where the march stalls
within the rounding floor of g (``|g| <= eps_g``, or a step below 4 ulps of t), g is
tried past it at ``2 eps_g / |g'(t)|`` (the float64 floor of a simple root), doubling,
``MAX_PROBES`` times.

*Bracket.*  The mesh hit at ``t_m`` on a triangle with bound ``e`` and facet normal ``n``
puts the exact surface within ``e`` of the triangle; the ray leaves the triangle's e-slab
at ``t_m + e / |n . d|``.  Points at ``BRACKET_STEPS`` times that reach past ``t_m`` are
tried for the sign opposite to g before the slab.  A bracket end (the mesh's, or one the
search found) whose g has the sign opposite to g at the last march point ``p`` with a
reliable sign is a sign change of g (continuous, and extended beyond the domain by the
reconstruction's clamping) on ``[p, t_b]``; the certified steps from ``p`` cross no root of
it, so its first root after ``p`` lies in ``[t_a, t_b]``, and if ``[t_a, t_b]`` stays in the
(u, v) domain (``ObjectField.segment_in_domain``) that root is a surface point and none lies
before ``t_a``: the first hit is in ``[t_a, t_b]``.  Trials shrink ``t_b`` (the enclosure's point
past the root from ``t_a``, as in the search; past a ``t_a`` within the rounding floor, the
probes above; else Newton's prediction overshot twice, or Illinois' regula falsi; no trial while Newton puts the root in the
bracket's far three quarters, where the march gets closer first) while the march raises ``t_a``, until
``t_b - t_a <= gap``; the hit is reported at the regula-falsi root and its bound is
``t_b - t_a`` (a world distance: directions are unit), which also bounds the hit point's
distance along the ray.  A skip to the domain forgets ``p`` (and a bracket held from before
it).  A mesh bracket the march cannot confirm is dropped and the stretch searched from its
start.

*Other objects, misses.*  For every other object whose ball the ray enters before
``t_b``, and for every ray the mesh misses, the march searches the whole stretch:
root-free, or a bracketed root wholly before the first hit's ``t_a`` (then that object is
hit first; brackets that overlap leave the ray unproven).  So the mesh only places the
first bracket: a mesh miss may be proven a hit, a facet hit a miss.

*Touch.*  Where the march stalls at ``t_a`` with ``|g| <= eps_g`` and a probe past it at ``b``
finds the same sure sign as the march's, g came within its rounding floor on ``[t_a, b]``:
whether the ray crossed the surface there (twice) is below float64's resolution.  The first
such touch is kept, and the march goes on from b (p = b): what it proves from there holds
after the touch.  A ray whose first event (over all objects) is a touch is *tangent*: the
class of ``refine``'s ``tangent``, reported as a hit at the touch's midpoint with half its
width as bound; a touch overlapping another object's event leaves the ray unproven.

Where any part fails (a march that stalls within ``eps_g`` of the surface with no reliable
sign past it, a tangency within float64, or runs out of its ``MAX_STEPS`` steps; or a
proven bound looser than ``USEFUL_BOUND_RELATIVE``), the pixel is *uncertain*: its hit
stays as the mesh gave it (facet hit, facet normal) and its bound is inf.  Shadows:
``shadow_proofs``.

Rounding: eps_g
---------------
X = o + t d is rounded to ``eps |X|`` per coordinate; ``to_uvh`` adds a few
ulps of |X| to h (hypot, a difference) and to u, v a few ulps, which move T by
``|T_u| du + |T_v| dv``; the reconstruction adds a few ulps of max|T|.  u depends on x
and y alone, whose rounding is a few ulps of ``|o_xy| + |t| |d_xy|`` (none where both are
exactly 0: a ray on the axis keeps u constant).  With ``G_ROUNDING_ULPS = 16`` ulps of
``sqrt(s^2 (1 + b^2) + (s_xy a)^2) + max|T|``, ``s = |o| + |t| |d| + scale``, ``s_xy = |o_xy|
+ |t| |d_xy|`` (plane: ``s_xy = s``), ``a = max|T_u| |grad u|``, ``b = max|T_v| |grad v|``,
all of that is covered with a margin of ~2.
"""

from __future__ import annotations

import numpy as np

from idm._numba_config import interleaved_workers
from idm.surfaces import Cone, Cylinder, Plane, Sphere
from idm.surfaces._kernels import pack_surface
from idm.texture._kernels import INTERP_CODES

from . import _kernels_refine as _k
from .tolerances import texture_derivative_bounds

MAX_STEPS = 4000
"""Evaluations of g by the march per (ray, object) before a ray is declared uncertain."""

GAP_RELATIVE = 1e-11
"""The refinement stops when ``t_b - t_a`` is below this fraction of the scene's length scale."""

USEFUL_BOUND_RELATIVE = 1e-8
"""A proven hit whose bound is looser than this fraction of the scene's length scale (the
reference's accuracy target) counts as uncertain: its root estimate may be on another sheet
inside the bracket (a march that ran out of steps on a steep spike)."""

G_ROUNDING_ULPS = 16.0
"""Float64 error budget of one evaluation of g, in ulps (see the module docstring)."""

SPAN_AXIS_FRACTION = 0.5
"""Largest march span as a fraction of the distance to the axis (keeps |grad u| finite)."""

BALL_MARGIN = 2.0 ** -20
"""Relative widening of each object's bounding ball, where marches start (it may touch the surface)."""

BRACKET_FLOOR_ULPS = 256.0
"""Least distance (ulps of the ray's length plus the object's scale) from the mesh hit to the
bracket end: the mesh hit's t is rounded too."""

EPS = float(np.finfo(np.float64).eps)


class _DerivativeTables:
    """Bounds of T_u, T_v and T over the texel cells within radius r of each cell, for r = 0,
    1, 2, 4, ... and all, and the second-derivative bounds of each cell.

    ``cells`` (n_levels + 1, rows, cols, 6): -min T_u, max T_u, -min T_v, max T_v, -min T, max T
    over the cells within ``radii[level]`` (the last level: all), every channel an upper bound,
    so a radius's table is the previous one's maximum over shifted copies; max|T_u| = max(-min
    T_u, max T_u).  Stored as float32, each float64 bound rounded up (a cell's six numbers share
    a cache line, half the memory), unless a bound lies beyond ``FLOAT32_LIMIT``: then float64.
    Cell layout of ``tolerances.texture_derivative_bounds``."""

    FLOAT32_LIMIT = 1e37
    """Bounds up to this magnitude are stored as float32 (its largest finite value is ~3.4e38)."""

    CHANNELS = 6

    def __init__(self, texture, bounds=None):
        tables = texture_derivative_bounds(texture) if bounds is None else bounds
        self.texture = texture
        self.t_abs = float(np.max(tables["T"]))
        rows, cols = tables["Tu"].shape
        # the radii whose window leaves out some cell (a larger one is the whole table: the last level)
        self.radii = [0]
        while True:
            r = self.radii[-1] + max(self.radii[-1], 1)
            if r >= rows - 1 and (2 * r + 1 >= cols if texture.periodic_u else r >= cols - 1):
                break
            self.radii.append(r)
        self.radii = np.asarray(self.radii, np.int64)
        lo, hi = texture.cell_bounds()
        base = np.stack([-tables["Tu_lo"], tables["Tu_hi"], -tables["Tv_lo"], tables["Tv_hi"], -lo, hi], axis=-1)
        # (n_levels + 1, rows, cols, 6), filled in place (no list of levels to stack: one copy)
        narrow = bool(np.all(np.abs(base) <= self.FLOAT32_LIMIT))
        self.cells = np.empty((len(self.radii) + 1,) + base.shape, np.float32 if narrow else np.float64)
        self.cells[0] = _round_up_float32(base) if narrow else base
        for i, r in enumerate(self.radii[:-1]):
            self.cells[i + 1] = self._dilate(self.cells[i], max(int(r), 1))
        self.cells[-1] = self.cells[0].reshape(-1, self.CHANNELS).max(axis=0)
        self.second = np.stack([tables["Tuu"], tables["Tuv"], tables["Tvv"]])
        # min and max of T over each row of cells, every u (the sphere's polar test)
        self.band = np.ascontiguousarray(np.stack([lo.min(axis=1), hi.max(axis=1)]), np.float64)

    def _dilate(self, D, s):
        """The maximum of D (rows, cols, channels) over the cells within s rows and s columns."""
        return _max_shift(_max_shift(D, s, 0, False), s, 1, self.texture.periodic_u)


def _max_shift(D, s, axis, periodic):
    """``max(D[i - s], D[i], D[i + s])`` along ``axis``, indices clamped to the ends or wrapped
    (``periodic``): one step of a dilation by doubling radii."""
    out = D.copy()
    if periodic:
        np.maximum(out, np.roll(D, -s, axis=axis), out=out)
        np.maximum(out, np.roll(D, s, axis=axis), out=out)
        return out
    Dv, ov = np.moveaxis(D, axis, 0), np.moveaxis(out, axis, 0)
    n = Dv.shape[0]
    k = min(s, n - 1)
    if k > 0:
        np.maximum(ov[:n - k], Dv[k:], out=ov[:n - k])
        np.maximum(ov[n - k:], Dv[n - 1], out=ov[n - k:])
        np.maximum(ov[k:], Dv[:n - k], out=ov[k:])
        np.maximum(ov[:k], Dv[0], out=ov[:k])
    return out


def _round_up_float32(x):
    """float64 ``x`` as float32, each value rounded up (never below x)."""
    y = x.astype(np.float32)
    low = y.astype(np.float64) < x
    y[low] = np.nextafter(y[low], np.float32(np.inf))
    return y


class ObjectField:
    """The exact height function g of one scene object, and what the march needs about it."""

    def __init__(self, obj, scale, derivative_bounds=None):
        self.obj = obj
        self.surface = obj.surface
        self.tables = _DerivativeTables(obj.texture, derivative_bounds)
        self.centre, radius = obj.surface.bounding_ball(*obj.height_bounds)
        # the ball may touch the surface (a sphere of constant height): widen it, so a march
        # never starts on a root
        self.radius = radius * (1.0 + BALL_MARGIN)
        self.length_scale = float(obj.surface.length_scale())
        self.t_min, self.t_max = (float(x) for x in obj.height_bounds)
        self.scale = float(scale)
        self._kernel_args = None
        s = self.surface
        if isinstance(s, Plane):
            self.grad_u, self.grad_v = 1.0 / s.size[0], 1.0 / s.size[1]
        elif isinstance(s, Cylinder):
            self.grad_v = 1.0 / s.length
        elif isinstance(s, Cone):
            self.grad_v = np.cos(s.alpha) / s.length

    def ball_interval(self, o, d):
        """t interval of each (local) ray inside the object's bounding ball (empty: lo > hi)."""
        oc = o - self.centre
        a, b, cc = _dot3(d, d), _dot3(oc, d), _dot3(oc, oc)
        c = cc - self.radius * self.radius
        disc = b * b - a * c
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        lo = np.where(ok, (-b - sq) / a, np.inf)
        hi = np.where(ok, (-b + sq) / a, -np.inf)
        # widen by the rounding of the quadratic (a few ulps of the ball's size)
        pad = 8 * EPS * (np.sqrt(cc) + self.radius) / np.sqrt(a)
        return lo - pad, hi + pad

    def segment_in_domain(self, o, d, t0, t1):
        """Whether o + t d stays in the (u, v) domain for t in [t0, t1].

        Sphere: always.  Cylinder (v affine in z) and plane (u, v affine in x, y): both ends
        in the domain.  Cone: ``v = (cos a (rho sin a + z cos a) - z_min) / L`` is convex along a
        line (rho is), so its largest value is at an end; its smallest is at least the smaller
        end value minus ``|grad v| |d| (t1 - t0) / 2`` (v is Lipschitz with ``|grad v| |d|``)."""
        if isinstance(self.surface, Sphere):
            return np.ones(len(o), bool)
        x0, x1 = o + t0[:, None] * d, o + t1[:, None] * d
        u0, v0, _ = self.surface.to_uvh(x0)
        u1, v1, _ = self.surface.to_uvh(x1)
        low = np.minimum(v0, v1)
        if isinstance(self.surface, Cone):
            low = low - 0.5 * self.grad_v * np.linalg.norm(d, axis=1) * np.abs(t1 - t0)
        ok = (np.maximum(v0, v1) <= 1.0) & (low >= 0.0)
        if isinstance(self.surface, Plane):
            ok &= (np.minimum(u0, u1) >= 0.0) & (np.maximum(u0, u1) <= 1.0)
        return ok

    def kernel_args(self):
        """The object's record for the kernels in ``_kernels_refine`` (one tuple, built once)."""
        if self._kernel_args is None:
            tex, tables = self.obj.texture, self.tables
            kind, sp = pack_surface(self.surface, self.t_min, self.t_max)
            grad = np.array([getattr(self, "grad_u", np.nan), getattr(self, "grad_v", np.nan)])
            consts = (tables.t_abs, self.t_min, self.t_max, self.length_scale,
                      G_ROUNDING_ULPS * EPS, SPAN_AXIS_FRACTION)
            self._kernel_args = (int(kind), sp, grad, np.ascontiguousarray(tex.heights, np.float64),
                                 int(INTERP_CODES[tex.interpolation]), bool(tex.periodic_u),
                                 tables.cells, np.ascontiguousarray(tables.radii),
                                 np.ascontiguousarray(tables.second), np.array(consts, np.float64),
                                 tables.band)
        return self._kernel_args


def _dot3(a, b):
    """Row-wise dot products of (n, 3) arrays, summed in ``np.sum(a * b, axis=1)``'s order (its
    numbers; a sum over rows of three is slow in numpy)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _checked_table(table, n):
    """A caller's ``_ray_table`` for n rays, checked (the kernels index it by row unchecked)."""
    if table.shape != (n, 10) or table.dtype != np.float64 or not table.flags.c_contiguous:
        raise ValueError(f"table: expected the ({n}, 10) C-contiguous float64 _ray_table of the rays, "
                         f"got {table.shape} {table.dtype}")
    return table


def _ray_table(o, d):
    """(n, 10) float64 rows o, d, |d|, |o|, |d_xy|, |o_xy| of local rays: the kernels' ray records."""
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    out = np.empty((len(o), 10))
    out[:, 0:3], out[:, 3:6] = o, d
    out[:, 6], out[:, 7] = np.sqrt(_dot3(d, d)), np.sqrt(_dot3(o, o))
    out[:, 8], out[:, 9] = np.hypot(d[:, 0], d[:, 1]), np.hypot(o[:, 0], o[:, 1])
    return out


def march(field, o, d, lo, hi, b=None, gb=None, gap=0.0, max_steps=MAX_STEPS, search=False, table=None):
    """Certified march (and, with a bracket end ``b``, root refinement) of g on [lo, hi].

    Parameters
    ----------
    field : ObjectField
    o, d : (n, 3) local rays (d not normalised: t keeps its world meaning)
    lo, hi : (n,) the stretch to prove root-free (with a bracket: up to the root)
    b, gb : (n,) optional bracket ends (``b <= hi``, in the domain, ``|g(b)| > eps_g``) and g
        there; rows with NaN ``b`` have none
    gap : a bracketed row stops when ``b - t_a <= gap``
    search : rows without a bracket look for a root ahead (a trial just past the root ahead,
        where the certified step falls short): one found is bracketed and refined like a
        given bracket
    table : the rays' ``_ray_table`` where the caller has it (else built here)

    Returns
    -------
    status : (n,) int8
        1: proven (no bracket: no surface root on [lo, hi]; a bracket, given or found: the
        first root on [lo, hi] lies in [t_a, t_b]); 0: no proof (the march stalled or ran out
        of steps, or the bracket's sign change could not be confirmed).
    t_a, t_b, root : (n,) float64
        Certified lower end, bracket end (NaN without one) and the regula-falsi root.
    steps : (n,) int64
        Evaluations of g.
    touch : (n, 2) float64
        The first touch's ends ``[a, b]`` (NaN: none): g within its rounding floor at a, of the
        same sure sign at b, so whether the ray crosses the surface (twice) on [a, b] is below
        float64's resolution.  What ``status`` says holds from b on.
    """
    n = len(o)
    o, d = np.ascontiguousarray(o, np.float64), np.ascontiguousarray(d, np.float64)
    ends = np.empty((n, 4))
    ends[:, 0], ends[:, 1] = lo, hi
    ends[:, 2] = np.nan if b is None else b
    ends[:, 3] = np.nan if gb is None else gb
    res, ints = np.empty((n, 9)), np.empty((n, 2), np.int64)
    # the loop of the module docstring, one ray at a time (``_kernels_refine.march_rows``)
    table = _ray_table(o, d) if table is None else _checked_table(table, n)
    _k.march_rows(field.kernel_args(), table, ends, (float(gap), int(max_steps), bool(search)),
                  interleaved_workers(n), res, ints)
    status = ints[:, 0].astype(np.int8)
    ta, tb, a, fa, fb, p_t, p_g = (np.ascontiguousarray(res[:, i]) for i in range(7))
    # bracketed rows: a root on [p, t_b] (sign change, [p, t_b] inside the domain) and none on
    # [lo, t_a) with p <= t_a put the first root in [t_a, t_b]
    out = finish_march(field, o, d, np.isfinite(tb), status, ta, tb, a, fa, fb, p_t, p_g, ints[:, 1].copy())
    return out + (np.ascontiguousarray(res[:, 7:9]),)


def finish_march(field, o, d, bracket, status, ta, tb, a, fa, fb, p_t, p_g, steps):
    """The march's last step: a bracketed row is certified (status 1) when g (extended beyond
    the domain as the reconstruction clamps it) changes sign on [p, t_b] and [t_a, t_b] lies
    inside the domain: the certified steps from p cross no root of it, so its first root after
    p is in [t_a, t_b], a surface point.  Else not (0).  The root estimate is the secant of
    the final bracket, clipped to [t_a, t_b]."""
    status[bracket] = 0
    rows = np.flatnonzero(bracket & np.isfinite(p_t))
    if rows.size:
        ok = (np.sign(p_g[rows]) != np.sign(fb[rows])) & field.segment_in_domain(
            o[rows], d[rows], ta[rows], tb[rows])
        status[rows[ok]] = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        est = tb - fb * (tb - a) / (fb - fa)
    est = np.where(np.isfinite(est), est, tb)
    root = np.where(bracket, np.clip(est, ta, tb), np.nan)
    return status, ta, tb, root, steps


def scene_fields(scene, derivative_bounds=None):
    """One ObjectField per scene object (the derivative tables are built here, once);
    ``derivative_bounds``: per object ``texture_derivative_bounds`` if already computed."""
    scale = scene.length_scale()
    bounds = derivative_bounds or [None] * len(scene.objects)
    return [ObjectField(obj, scale, b) for obj, b in zip(scene.objects, bounds)]


BRACKET_STEPS = (1.0 / 16, 0.25, 1.0, 2.0, 4.0)
"""Where the bracket end is looked for, in units of the triangle's slab reach past the mesh
hit: close first (a thin spike the ray leaves again within the slab), then beyond it."""


def _bracket_end(field, o, d, lo, t_mesh, reach, hi, table=None):
    """The first of ``t_mesh + reach * BRACKET_STEPS`` (capped at ``hi``) where g is in the
    domain, reliably non-zero and of the sign opposite to g before the slab (at
    ``max(lo, t_mesh - reach)``, or at ``lo`` where that sign is not reliable); NaN where none is.

    Any such point serves: ``march`` proves its own sign change from the last reliable point
    of its march, so this choice only has to be likely, not proven."""
    n = len(o)
    ends = np.empty((n, 4))
    ends[:, 0], ends[:, 1], ends[:, 2], ends[:, 3] = lo, t_mesh, reach, hi
    out = np.empty((n, 2))
    table = _ray_table(o, d) if table is None else _checked_table(table, n)
    _k.bracket_rows(field.kernel_args(), table, ends, np.array(BRACKET_STEPS), BRACKET_FLOOR_ULPS, out)
    return np.ascontiguousarray(out[:, 0]), np.ascontiguousarray(out[:, 1])


def refine(scene, fields, origins, directions, object_id, t_mesh, reach):
    """Certified first hits on the exact displaced surfaces, from the mesh's hits.

    Parameters
    ----------
    scene : idm.Scene
    fields : list of ObjectField (``scene_fields(scene)``)
    origins, directions : (n, 3) float64 world rays, unit directions
    object_id : (n,) int, the object the mesh hit (-1 for a mesh miss)
    t_mesh : (n,) float64, the mesh hit's t (ignored on misses)
    reach : (n,) float64, how far past ``t_mesh`` the ray leaves the hit triangle's
        bound slab (``bound / |n . d|``)

    Returns
    -------
    proven : (n,) bool
        Hits: the first root of the hit object's g lies in [t_a, t_b], no other object has
        a root before t_b, and ``t_b - t_a <= USEFUL_BOUND_RELATIVE`` x scene size; misses:
        no object has a root along the ray.  The mesh only says where to look first: a mesh
        miss may be proven a hit and a mesh hit a miss or a hit on another object.
    hit_object : (n,) int64, the object of the proven first hit (-1: a proven miss, or the
        mesh's object where not proven)
    t : (n,) float64, the refined t (the mesh's where not proven; inf on misses)
    bound : (n,) float64, t_b - t_a on proven hits, 0 on proven misses, inf elsewhere
        (on tangent rays half the touch's width)
    steps : (n,) int64, evaluations of the march
    tangent : (n,) bool, proven rays whose first event is a touch (``march``): the ray comes
        within the rounding floor of g there with the same sure sign past it, so whether it
        meets the surface is below float64's resolution.  Reported as a hit on the touched
        object at the touch's midpoint, ``bound`` half its width.
    """
    n = len(origins)
    gap = GAP_RELATIVE * scene.length_scale()
    proven = np.ones(n, bool)
    hit_object = np.full(n, -1, np.int64)
    t_out = np.full(n, np.inf)
    steps = np.zeros(n, np.int64)
    t_a_all, t_b_all = np.full(n, np.inf), np.full(n, np.inf)
    # the first touch (``march``) before the first hit: its ends and object (-1: none)
    touch_a, touch_b, touch_obj = np.full(n, np.inf), np.full(n, np.inf), np.full(n, -1, np.int64)
    local = []
    for obj, field in zip(scene.objects, fields):
        o = obj.transform.to_local(origins)
        d = obj.transform.vector_to_local(directions)
        lo, hi = field.ball_interval(o, d)
        local.append((o, d, np.maximum(lo, 0.0), hi, _ray_table(o, d)))
    # the object the mesh hit: bracket from the mesh hit and refine; where the mesh gives no
    # bracket, the march searches the whole stretch for the first root
    for k, field in enumerate(fields):
        rows = np.flatnonzero(object_id == k)
        if rows.size == 0:
            continue
        o, d, lo, hi, table = (x[rows] for x in local[k])
        b, gb = _bracket_end(field, o, d, lo, t_mesh[rows], reach[rows], hi, table)
        status, ta, tb, root, st, touch = march(field, o, d, lo, hi, b, gb, gap, search=True, table=table)
        # a mesh bracket whose sign change the march could not confirm (its end on the sheet
        # the ray entered the domain on, a root it had to cross first, a touch before it):
        # search from the start
        again = np.flatnonzero((status != 1) & np.isfinite(b))
        if again.size:
            redo = march(field, o[again], d[again], lo[again], hi[again], gap=gap, search=True, table=table[again])
            status[again], ta[again], tb[again], root[again] = redo[:4]
            st[again] += redo[4]
            touch[again] = redo[5]
        steps[rows] += st
        proven[rows[status != 1]] = False
        found = (status == 1) & np.isfinite(tb)
        r = rows[found]
        hit_object[r], t_out[r], t_a_all[r], t_b_all[r] = k, root[found], ta[found], tb[found]
        touched = (status == 1) & np.isfinite(touch[:, 0])
        r = rows[touched]
        touch_a[r], touch_b[r], touch_obj[r] = touch[touched, 0], touch[touched, 1], k
    # every other object: no root (nor touch) before the first event so far, or a bracketed
    # root (or a touch) wholly before it
    for k, field in enumerate(fields):
        o, d, lo, hi, table = local[k]
        end = np.minimum(hi, np.where(np.isfinite(touch_a), touch_b, t_b_all))
        rows = np.flatnonzero(proven & (object_id != k) & (lo <= end))
        if rows.size == 0:
            continue
        status, ta, tb, root, st, touch = march(field, o[rows], d[rows], lo[rows], end[rows], gap=gap, search=True,
                                                table=table[rows])
        steps[rows] += st
        proven[rows[status != 1]] = False
        first_so_far = np.minimum(t_a_all[rows], touch_a[rows])
        touched = (status == 1) & np.isfinite(touch[:, 0])
        found = (status == 1) & np.isfinite(tb)
        # this object's first event: its touch, else its root
        ev_a = np.where(touched, touch[:, 0], np.where(found, ta, np.inf))
        ev_b = np.where(touched, touch[:, 1], np.where(found, tb, np.inf))
        some = touched | found
        first = some & (ev_b <= first_so_far)
        proven[rows[some & ~first]] = False               # events overlap: which is first is open
        r = rows[first & found]
        hit_object[r], t_out[r], t_a_all[r], t_b_all[r] = k, root[first & found], ta[first & found], tb[first & found]
        r = rows[first & ~found]                          # a touch only: no hit on this object after it
        t_a_all[r], t_b_all[r], hit_object[r], t_out[r] = np.inf, np.inf, -1, np.inf
        r = rows[first]
        touch_a[r], touch_b[r] = np.where(touched[first], touch[first, 0], np.inf), \
            np.where(touched[first], touch[first, 1], np.inf)
        touch_obj[r] = np.where(touched[first], k, -1)
    # a touch before the first hit (or with none after it): the ray's class is tangent, its
    # answer the touch (the hit there is below float64's resolution, not proven either way)
    tangent = proven & (touch_obj >= 0) & (touch_b <= t_a_all)
    with np.errstate(invalid="ignore"):
        bound = np.where(hit_object >= 0, t_b_all - t_a_all, 0.0)
    proven &= tangent | (bound <= USEFUL_BOUND_RELATIVE * scene.length_scale())
    hit_object[tangent] = touch_obj[tangent]
    t_out[tangent] = 0.5 * (touch_a[tangent] + touch_b[tangent])
    bound[tangent] = 0.5 * (touch_b[tangent] - touch_a[tangent])
    tangent &= proven
    bound[~proven] = np.inf
    hit_object[~proven] = object_id[~proven]
    t_out[~proven] = np.where(object_id[~proven] >= 0, t_mesh[~proven], np.inf)
    return proven, hit_object, t_out, bound, steps, tangent


SHADOW_START_RELATIVE = 1e-9
"""Shadow segments are proven from this fraction of the scene's length scale off the hit
point (the segment is open at the hit; the march needs a reliable sign of g to start)."""


def shadow_proofs(scene, fields, origins, directions, tfar, hint_object, hint_t, hint_reach,
                  next_hint=None, retries=2):
    """Proven shadow states of segments ``origins + t directions``, ``t`` in (start, tfar).

    Parameters
    ----------
    origins, directions : (n, 3) world, unit directions (origins on the exact surface)
    tfar : (n,) end of each segment (inf for a directional light)
    hint_object, hint_t, hint_reach : (n,) the mesh's first hit along the segment (object -1
        where the mesh is free), its t and the reach of its triangle's bound slab
    next_hint : optional callable ``(rows, t_from) -> (object, t, reach)``, the mesh's first hit
        beyond ``t_from`` on rays ``rows``: asked (``retries`` times) where the hint gave no
        sign change (a mesh triangle next to the start point, above the exact surface)

    Returns
    -------
    proven, blocked : (n,) bool
        blocked: some object's g changes sign inside the segment (a bracketed root, proven
        by ``march``); free: every object's march crosses the whole segment root-free.
    """
    n = len(origins)
    start = np.full(n, SHADOW_START_RELATIVE * scene.length_scale())
    proven = np.zeros(n, bool)
    blocked = np.zeros(n, bool)
    local = []
    for obj, field in zip(scene.objects, fields):
        o = obj.transform.to_local(origins)
        d = obj.transform.vector_to_local(directions)
        lo, hi = field.ball_interval(o, d)
        local.append((o, d, np.maximum(lo, start), np.minimum(hi, tfar), _ray_table(o, d)))
    # blocked, as the mesh says: a sign change of the blocker's g inside the segment (the march
    # with an infinite gap only checks it: existence is enough)
    hint_object, hint_t, hint_reach = hint_object.copy(), hint_t.copy(), hint_reach.copy()
    for attempt in range(retries + 1):
        for k, field in enumerate(fields):
            rows = np.flatnonzero(~proven & (hint_object == k) & (hint_t < tfar))
            if rows.size == 0:
                continue
            o, d, lo, hi, table = (x[rows] for x in local[k])
            b, gb = _bracket_end(field, o, d, lo, hint_t[rows], hint_reach[rows], hi, table)
            ok = np.isfinite(b) & (lo <= b)
            r = rows[ok]
            if r.size:
                status, _, tb, _, _, _ = march(field, o[ok], d[ok], lo[ok], hi[ok], b[ok], gb[ok], np.inf,
                                               table=table[ok])
                root = (status == 1) & np.isfinite(tb)       # (a bracket the march dropped: no proof)
                proven[r[root]] = True
                blocked[r[root]] = True
        again = np.flatnonzero(~proven & (hint_object >= 0) & (hint_t < tfar))
        if next_hint is None or attempt == retries or again.size == 0:
            break
        beyond = hint_t[again] + np.where(np.isfinite(hint_reach[again]), hint_reach[again], 0.0)
        hint_object[again], hint_t[again], hint_reach[again] = next_hint(again, beyond)
    # free: no object has a root on the segment; a march that finds a bracketed root on its
    # way proves the segment blocked instead
    free = ~proven
    for k, field in enumerate(fields):
        o, d, lo, hi, table = local[k]
        rows = np.flatnonzero(free & (lo <= hi))
        if rows.size == 0:
            continue
        status, _, tb, _, _, touch = march(field, o[rows], d[rows], lo[rows], hi[rows], gap=np.inf, search=True,
                                           table=table[rows])
        root = (status == 1) & np.isfinite(tb)
        proven[rows[root]] = True
        blocked[rows[root]] = True
        # a touch on the way (and no root after it): whether the segment is blocked there is
        # below float64's resolution
        free[rows[(status != 1) | root | np.isfinite(touch[:, 0])]] = False
    proven |= free
    return proven, blocked
