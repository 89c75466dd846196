"""A slow, obviously correct brute-force tracer: the test oracle.

For each object the ray is taken to the object's local frame (t keeps its world
meaning), clipped to a ball that contains the whole displaced shell, and marched
in float64 with a fixed step ``dt`` while evaluating

    f(t) = h(X(t)) - T(u(X(t)), v(X(t)))

through the surface's inverse map (``Surface.to_uvh``) and the texture's
reconstruction (``HeightTexture.evaluate``).  The first sign change between two
samples inside the surface's domain is bisected to float64 precision.  Nothing
here shares code with the renderer's search.

What it cannot see (by construction, stated so tests can allow for it): a pair
of crossings closer together than ``dt`` along the ray (features thinner than
the step, grazing rays), and a crossing within one step of a domain boundary
(the open ends of a cylinder or cone, a plane's edge).  The default ``dt`` is a
quarter of the shortest texel length of any object at its base surface's
widest point, so these are rare on the test scenes; pass a smaller ``step`` for
harder cases.
"""

from __future__ import annotations

import numpy as np

from idm.engine import Engine, Occlusion, register_engine
from idm.hits import Hits
from idm.shading import fill_attributes

BISECTION_STEPS = 64   # halvings of dt: 2**-64 * dt is below float64 resolution for any t
MAX_MARCH_STEPS = 1 << 22
"""Most marching steps along one ray; a longer march (a shell far larger than its texels, e.g.
heights 1e37 on a unit sphere) is refused with a ValueError instead of running for days."""


def default_step(scene, oversample=4.0):
    """A quarter of the shortest (equator / widest) texel length over all objects (world units)."""
    lengths = []
    for obj in scene.objects:
        s = obj.surface
        H, W = obj.texture.shape
        # sample the base surface's texel lengths over the domain, ignoring degenerate rows
        uu, vv = np.meshgrid(np.linspace(0, 1, 9), np.linspace(0.05, 0.95, 19))
        lu, lv = s.texel_lengths(uu, vv, (H, W))
        lu = lu[lu > 0]
        scale = float(np.min(np.abs(obj.transform.scale)))
        lengths.append(min(float(np.max(lu)) if lu.size else np.inf, float(np.max(lv))) * scale)
    return min(lengths) / oversample


def ball_interval(o, d, centre, radius):
    """t interval where o + t d lies inside the ball (NaN-free; empty as lo > hi, also for d = 0)."""
    oc = o - centre
    a = np.sum(d * d, axis=1)
    b = np.sum(oc * d, axis=1)
    c = np.sum(oc * oc, axis=1) - radius * radius
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.where(ok, (-b - sq) / a, np.inf)
        hi = np.where(ok, (-b + sq) / a, -np.inf)
    return lo, hi


def _f(obj, o, d, t):
    """h - T at o + t d (local), NaN outside the surface's domain.  t: (m, k)."""
    X = o[:, None, :] + t[..., None] * d[:, None, :]
    u, v, h = obj.surface.to_uvh(X)
    T = obj.texture(u, v)
    f = h - T
    return np.where(obj.surface.in_domain(u, v), f, np.nan)


def _crossing(fa, fb):
    return np.isfinite(fa) & np.isfinite(fb) & (((fa > 0) & (fb <= 0)) | ((fa < 0) & (fb >= 0)))


def _march(obj, o, d, t_lo, t_hi, dt, block=64):
    """First crossing t per ray (inf if none) and the number of f evaluations."""
    n = len(o)
    t_hit = np.full(n, np.inf)
    evals = np.zeros(n, np.int64)
    active = np.flatnonzero(t_lo < t_hi)
    if active.size == 0:
        return t_hit, evals
    longest = float(np.max(t_hi[active] - t_lo[active]))
    if not longest / dt <= MAX_MARCH_STEPS:
        raise ValueError(f"brute_force: a ray's march through the shell would take {longest / dt:.3g} steps of "
                         f"{dt:.3g} (at most {MAX_MARCH_STEPS}); pass a larger step")
    t_start = t_lo.copy()
    f_prev = np.full(n, np.nan)
    f_prev[active] = _f(obj, o[active], d[active], t_lo[active, None])[:, 0]
    evals[active] += 1
    steps = dt * np.arange(1, block + 1)
    while active.size:
        ts = np.minimum(t_start[active, None] + steps[None, :], t_hi[active, None])
        F = _f(obj, o[active], d[active], ts)
        evals[active] += block
        Fp = np.concatenate([f_prev[active, None], F[:, :-1]], axis=1)
        Tp = np.concatenate([t_start[active, None], ts[:, :-1]], axis=1)
        change = _crossing(Fp, F)
        has = change.any(axis=1)
        if np.any(has):
            rows = np.flatnonzero(has)
            k = np.argmax(change[rows], axis=1)
            idx = active[rows]
            a, b = Tp[rows, k], ts[rows, k]
            fa = Fp[rows, k]
            for _ in range(BISECTION_STEPS):
                m = 0.5 * (a + b)
                fm = _f(obj, o[idx], d[idx], m[:, None])[:, 0]
                same = np.isfinite(fm) & (np.sign(fm) == np.sign(fa)) & (fm != 0)
                a = np.where(same, m, a)
                fa = np.where(same, fm, fa)
                b = np.where(same, b, m)
            evals[idx] += BISECTION_STEPS
            t_hit[idx] = 0.5 * (a + b)
        done = has | (ts[:, -1] >= t_hi[active])
        t_start[active] = ts[:, -1]
        f_prev[active] = F[:, -1]
        active = active[~done]
    return t_hit, evals


def intersect(scene, origins, directions, t_min=0.0, t_max=None, step=None, chunk=4096):
    """First hit of each ray with any object, by marching and bisection.

    Parameters
    ----------
    scene : idm.Scene
    origins, directions : (n, 3) float arrays, world space; directions need not be unit
        (t is measured in units of |direction|; pass unit directions for world distances).
    t_min : float or (n,) array, where the search starts along each ray (shadow rays: a
        small positive value, to step off the surface they start on).
    t_max : float or (n,) array, where it ends (default inf).
    step : marching step in t (default ``default_step(scene)``).

    Returns
    -------
    idm.Hits with ``steps`` = number of height evaluations.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64)
    directions = np.ascontiguousarray(directions, dtype=np.float64)
    if origins.ndim != 2 or origins.shape[1] != 3 or directions.shape != origins.shape:
        raise ValueError(f"origins and directions: expected two (n, 3) arrays, got {origins.shape} "
                         f"and {directions.shape}")
    n = len(origins)
    dt = default_step(scene) if step is None else float(step)
    t_min = np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,))
    t_max = np.broadcast_to(np.asarray(np.inf if t_max is None else t_max, dtype=np.float64), (n,))
    best_t = np.full(n, np.inf)
    best_obj = np.full(n, -1, np.int64)
    evals = np.zeros(n, np.int64)
    for k, obj in enumerate(scene.objects):
        centre, radius = obj.surface.bounding_ball(*obj.height_bounds)
        for s in range(0, n, chunk):
            sl = slice(s, min(n, s + chunk))
            o = obj.transform.to_local(origins[sl])
            d = obj.transform.vector_to_local(directions[sl])
            # one step beyond the ball that holds the shell: marching starts strictly outside it
            lo, hi = ball_interval(o, d, centre, radius + dt * float(np.max(np.linalg.norm(d, axis=1), initial=1.0)))
            lo = np.maximum(lo, t_min[sl])
            hi = np.minimum(hi, np.minimum(t_max[sl], best_t[sl]))
            t_hit, ev = _march(obj, o, d, lo, hi, dt)
            evals[sl] += ev
            closer = t_hit < best_t[sl]
            best_t[sl] = np.where(closer, t_hit, best_t[sl])
            best_obj[sl] = np.where(closer, k, best_obj[sl])
    hits = Hits.empty(n)
    hit = np.isfinite(best_t)
    hits.hit[:] = hit
    hits.t[:] = best_t
    hits.steps[:] = evals
    hits.position[hit] = origins[hit] + best_t[hit, None] * directions[hit]
    uv = np.full((n, 2), np.nan)
    for k, obj in enumerate(scene.objects):
        sel = hit & (best_obj == k)
        if np.any(sel):
            u, v, _ = obj.surface.to_uvh(obj.transform.to_local(hits.position[sel]))
            uv[sel] = np.stack([u, v], axis=1)
    fill_attributes(scene, hits, best_obj, uv, rows=hit)
    return hits


@register_engine
class OracleEngine(Engine):
    """The brute-force marcher as an engine (``idm.engine``), so tests and the harness
    can render it like any other (slow: keep resolutions tiny).

    Shadow rays start two marching steps off the surface along the geometric normal
    turned toward the light: the oracle has no robust self-intersection handling, and a
    crossing thinner than its step is invisible to it anyway.
    """

    name = "brute_force"
    role = "oracle"
    label = "brute-force"

    def __init__(self, scene, step=None):
        super().__init__(scene)
        self.step = default_step(scene) if step is None else float(step)
        if not self.step > 0:
            raise ValueError(f"step: expected a positive number, got {step!r}")

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        return intersect(self.scene, origins, directions, t_min=t_min, t_max=t_max, step=self.step)

    def occluded(self, hits, light):
        l_dir, dist = light.towards(hits.position)
        side = np.sign(np.sum(hits.normal * l_dir, axis=1))[:, None]
        start = hits.position + 2 * self.step * side * hits.normal
        # the segment from the moved start to the light (not the hit point's distance: marching that
        # far from the moved start overshoots a point light by up to two steps)
        l_dir, dist = light.towards(start)
        sh = intersect(self.scene, start, l_dir, t_min=0.0, t_max=dist, step=self.step)
        return Occlusion(sh.hit, len(hits), int(sh.steps.sum()))

    def stats(self):
        return {"step": self.step}
