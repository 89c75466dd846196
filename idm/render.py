"""Public rendering API: ``idm.intersect`` and ``idm.render``.

Contracts: `docs/design.md`, "Surfaces" and "Hits and Frame fields".

``intersect(scene, origins, directions)`` casts world rays against the displaced
surfaces of every object with a texture-space search method (``idm.search``;
``"minmax"`` by default) and returns ``Hits``.  ``render(scene)`` casts the
camera's rays, the shadow rays toward every light and shades per the contract;
``render(scene, shading="bump")`` is the Blinn bump-mapping baseline on the
undisplaced base surfaces (its shadows come from the base surfaces only).

Every object is searched in its local frame: origins go through the inverse
affine map, directions through its linear part *without* renormalising, so the
ray parameter t keeps its world meaning on every object.

Shadow rays start at the hit point itself, with no user epsilon: for the object
the point lies on, only a crossing back through the surface counts (the
``sense`` of the search: the sign of the geometric normal against the light
direction says on which side of the surface the ray leaves), so the originating
root -- whichever side of it the rounded hit point fell on -- is never taken for
an occluder.
"""

from __future__ import annotations

import math
import resource
import time
import tracemalloc

import numba
import numpy as np

from . import hits as _hits
from ._numba_config import set_threads
from .hits import Frame, Hits
from .scene import Scene, SceneError, load_scene
from .search import DEFAULT_METHOD, get_method
from .search import _geometry as geo
from .shading import shade

SHADINGS = ("idm", "bump")
# Default accuracy on t, relative to the scene's length scale (``Scene.length_scale``).
TOLERANCE_REL = 1e-9
# A hit is flagged grazing when the ray meets the surface at |cos| below this.
GRAZING_COS = 1e-3


def default_tolerance(scene):
    """The default tolerance on t: ``TOLERANCE_REL`` times the scene's length scale."""
    return TOLERANCE_REL * float(scene.length_scale())


def _scene(scene):
    return scene if isinstance(scene, Scene) else load_scene(scene)


def _tolerance(scene, tolerance):
    if tolerance is None:
        return default_tolerance(scene)
    tol = float(tolerance)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance: expected a positive finite number, got {tolerance!r}")
    return tol


def _rays(origins, directions):
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.ascontiguousarray(directions, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"origins: expected an (n, 3) array, got shape {o.shape}")
    if d.shape != o.shape:
        raise ValueError(f"directions: expected shape {o.shape} like origins, got {d.shape}")
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise ValueError("origins, directions: expected finite values (found NaN or inf)")
    return o, d


def _per_ray(value, n, name, default):
    v = np.asarray(default if value is None else value, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise ValueError(f"{name}: expected a number or an ({n},) array, got shape {v.shape}")
    if np.any(np.isnan(v)):
        raise ValueError(f"{name}: expected numbers, found NaN")
    return np.ascontiguousarray(v)


class _Engine:
    """A method bound to a scene: per-object prepared data, tracing in local frames."""

    def __init__(self, scene, method, tolerance, threads):
        self.scene = scene
        self.method_name = method
        self.module = get_method(method)
        self.tolerance = tolerance
        self.threads = threads
        t0 = time.perf_counter()
        self.prepared = [self.module.prepare(obj) for obj in scene.objects]
        self.prepare_seconds = time.perf_counter() - t0

    @property
    def nbytes(self):
        return int(sum(getattr(p, "nbytes", 0) for p in self.prepared))

    def first_hits(self, origins, directions, t_min, t_max, own_object=None, own_sense=None):
        """(t, object_id, uv, flags, steps): nearest root over all objects.

        own_object / own_sense : (n,) int arrays; rows whose ray starts on object k get
        that object searched with the given sense (shadow rays), others sense 0.
        """
        n = len(origins)
        best_t = np.full(n, np.inf)
        best_obj = np.full(n, -1, np.int64)
        uv = np.full((n, 2), np.nan)
        flags = np.zeros(n, np.uint32)
        steps = np.zeros(n, np.int64)
        for k, obj in enumerate(self.scene.objects):
            tf = obj.transform
            o_l = np.ascontiguousarray(tf.to_local(origins))
            d_l = np.ascontiguousarray(tf.vector_to_local(directions))
            sense = np.zeros(n, np.int8)
            if own_object is not None:
                mine = own_object == k
                sense[mine] = own_sense[mine]
            t, u, v, fl, st = self.module.trace(obj, self.prepared[k], o_l, d_l, t_min,
                                                np.minimum(t_max, best_t), self.tolerance,
                                                self.threads, sense)
            closer = t < best_t
            best_t[closer] = t[closer]
            best_obj[closer] = k
            uv[closer, 0] = u[closer]
            uv[closer, 1] = v[closer]
            flags |= fl.astype(np.uint32)
            steps += st
        return best_t, best_obj, uv, flags, steps

    def occluded(self, points, light, own_object, normals):
        """(n,) bool: is the open segment from each point toward the light blocked?"""
        l_dir, dist = light.towards(points)
        sense = np.where(np.sum(normals * l_dir, axis=1) >= 0, 1, -1).astype(np.int8)
        t, obj, _, _, steps = self.first_hits(points, l_dir, 0.0, dist, own_object, sense)
        return np.isfinite(t), int(steps.sum())


def _attributes(scene, hits, obj_id, uv, bump=False, threads=None):
    """Fill normal, shading_normal, height, uv and object_id of the rows that hit.

    The numba twin of ``shading.fill_attributes`` (same contract formulas; ``bump``:
    the geometric normal is the base surface's N)."""
    from ._kernels_render import hit_attributes
    from .search._reconstruction import INTERP_CODES

    for k, obj in enumerate(scene.objects):
        sel = np.flatnonzero(hits.hit & (obj_id == k))
        if len(sel) == 0:
            continue
        kind, sp = geo.pack_surface(obj.surface, 0.0, 0.0)
        u = np.ascontiguousarray(uv[sel, 0])
        v = np.ascontiguousarray(uv[sel, 1])
        T = np.empty(len(sel))
        n_geo = np.empty((len(sel), 3))
        n_sh = np.empty((len(sel), 3))
        prev = set_threads(threads)
        try:
            hit_attributes(kind, sp, obj.texture.heights, INTERP_CODES[obj.texture.interpolation],
                           bool(obj.texture.periodic_u), u, v, bool(bump), T, n_geo, n_sh)
        finally:
            set_threads(prev)
        tf = obj.transform
        hits.normal[sel] = tf.normal_to_world(n_geo)
        hits.shading_normal[sel] = tf.normal_to_world(n_sh)
        hits.height[sel] = T
        hits.uv[sel] = uv[sel]
        hits.object_id[sel] = k


def _make_hits(scene, origins, directions, t, obj_id, uv, flags, steps, threads=None):
    n = len(origins)
    hits = Hits.empty(n)
    hit = np.isfinite(t)
    hits.hit[:] = hit
    hits.t[:] = t
    hits.flags[:] = flags
    hits.steps[:] = steps
    hits.position[hit] = origins[hit] + t[hit, None] * directions[hit]
    _attributes(scene, hits, obj_id, uv, threads=threads)
    if np.any(hit):
        dn = directions[hit] / np.linalg.norm(directions[hit], axis=1, keepdims=True)
        cos = np.abs(np.sum(dn * hits.normal[hit], axis=1))
        graze = cos < GRAZING_COS
        rows = np.flatnonzero(hit)[graze]
        hits.flags[rows] |= np.uint32(_hits.GRAZING)
    return hits


def intersect(scene, origins, directions, t_min=0.0, t_max=None, method=DEFAULT_METHOD,
              tolerance=None, threads=None):
    """First hit of each world ray with the displaced surfaces (`docs/design.md`, "Hits and Frame fields").

    Parameters
    ----------
    scene : Scene, or anything ``load_scene`` accepts.
    origins, directions : (n, 3) float arrays, world space.  t is measured in units
        of |direction| (pass unit directions for world distances); a zero direction
        is a miss.
    t_min, t_max : number or (n,) array; the search is over t_min < t < t_max
        (default 0 and inf).
    method : a name in ``idm.search.METHODS`` ("minmax", the default, or "paper").
    tolerance : accuracy on t (default ``default_tolerance(scene)``, 1e-9 of the
        scene's length scale).
    threads : numba threads (default: numba's setting); results do not depend on it.

    Returns
    -------
    Hits (``steps``: the method's work counter; ``flags``: special cases met on any
    object, see ``idm.hits``).
    """
    scene = _scene(scene)
    o, d = _rays(origins, directions)
    n = len(o)
    t_lo = _per_ray(t_min, n, "t_min", 0.0)
    t_hi = _per_ray(t_max, n, "t_max", np.inf)
    engine = _Engine(scene, method, _tolerance(scene, tolerance), threads)
    t, obj, uv, flags, steps = engine.first_hits(o, d, t_lo, t_hi)
    return _make_hits(scene, o, d, t, obj, uv, flags, steps, threads)


# --------------------------------------------------------------------------- bump mapping

def _bump_first_hits(scene, origins, directions, t_lo, t_hi, threads, own_object=None, own_sense=None):
    from ._kernels_render import base_hits

    n = len(origins)
    best_t = np.full(n, np.inf)
    best_obj = np.full(n, -1, np.int64)
    uv = np.full((n, 2), np.nan)
    prev = set_threads(threads)
    try:
        for k, obj in enumerate(scene.objects):
            kind, sp = geo.pack_surface(obj.surface, 0.0, 0.0)
            o_l = np.ascontiguousarray(obj.transform.to_local(origins))
            d_l = np.ascontiguousarray(obj.transform.vector_to_local(directions))
            sense = np.zeros(n, np.int8)
            if own_object is not None:
                mine = own_object == k
                sense[mine] = own_sense[mine]
            t = np.empty(n)
            u = np.empty(n)
            v = np.empty(n)
            base_hits(kind, sp, o_l, d_l, t_lo, np.minimum(t_hi, best_t), sense, t, u, v)
            closer = t < best_t
            best_t[closer] = t[closer]
            best_obj[closer] = k
            uv[closer, 0] = u[closer]
            uv[closer, 1] = v[closer]
    finally:
        set_threads(prev)
    return best_t, best_obj, uv


# --------------------------------------------------------------------------- render

def render(scene, shading="idm", method=DEFAULT_METHOD, tolerance=None, threads=None):
    """Render the scene's camera view (`docs/design.md`, "Surfaces" and "Hits and Frame fields").

    Parameters
    ----------
    scene : Scene, or anything ``load_scene`` accepts.
    shading : "idm" (the displaced surfaces) or "bump" (Blinn bump mapping on the
        undisplaced base surfaces; shadows from the base surfaces).
    method, tolerance, threads : as for ``intersect`` (method is ignored for "bump").

    Returns
    -------
    Frame with ``stats`` (key names shared with ``reference_mesh.render``):
    ``engine`` ("idm"), ``shading``, ``method``, ``tolerance``, ``threads``,
    ``timings`` (seconds per phase: ``prepare``, ``trace`` (primary rays),
    ``attributes``, ``shadow``, ``shade``, ``total``), ``rays_cast`` (primary +
    shadow), ``primary_rays``, ``shadow_rays``, ``rays_per_s`` (rays cast over
    trace + shadow time), ``structure_bytes`` (the method's extra memory: the
    min-max pyramid), ``texture_bytes``, ``steps_mean``, ``shadow_steps_mean``,
    ``peak_rss_bytes`` (the process's high-water mark) and, when tracemalloc is
    tracing, ``peak_traced_bytes``.
    """
    if shading not in SHADINGS:
        raise ValueError(f"shading: expected one of {SHADINGS}, got {shading!r}")
    scene = _scene(scene)
    tol = _tolerance(scene, tolerance)
    start = time.perf_counter()
    timings = {}
    stats = {"engine": "idm", "shading": shading, "tolerance": tol,
             "threads": int(threads) if threads is not None else numba.get_num_threads()}
    o, d = scene.camera.rays()
    n = len(o)
    zeros, infs = np.zeros(n), np.full(n, np.inf)
    shadow = np.zeros((n, len(scene.lights)), bool)
    shadow_rays = 0
    if shading == "idm":
        engine = _Engine(scene, method, tol, threads)
        stats["method"] = method
        timings["prepare"] = engine.prepare_seconds
        stats["structure_bytes"] = engine.nbytes
        t0 = time.perf_counter()
        t, obj, uv, flags, steps = engine.first_hits(o, d, zeros, infs)
        timings["trace"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        hits = _make_hits(scene, o, d, t, obj, uv, flags, steps, threads)
        timings["attributes"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows = np.flatnonzero(hits.hit)
        shadow_steps = 0
        for k, light in enumerate(scene.lights):
            blocked, st = engine.occluded(hits.position[rows], light, hits.object_id[rows], hits.normal[rows])
            shadow[rows, k] = blocked
            shadow_rays += len(rows)
            shadow_steps += st
        timings["shadow"] = time.perf_counter() - t0
        stats["steps_mean"] = float(np.mean(steps)) if n else 0.0
        stats["shadow_steps_mean"] = shadow_steps / shadow_rays if shadow_rays else 0.0
    else:
        stats["method"] = "bump"
        stats["structure_bytes"] = 0
        t0 = time.perf_counter()
        t, obj, uv = _bump_first_hits(scene, o, d, zeros, infs, threads)
        timings["trace"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        hits = Hits.empty(n)
        hit = np.isfinite(t)
        hits.hit[:] = hit
        hits.t[:] = t
        hits.position[hit] = o[hit] + t[hit, None] * d[hit]
        _attributes(scene, hits, obj, uv, bump=True, threads=threads)
        timings["attributes"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows = np.flatnonzero(hit)
        for k, light in enumerate(scene.lights):
            p = hits.position[rows]
            l_dir, dist = light.towards(p)
            sense = np.where(np.sum(hits.normal[rows] * l_dir, axis=1) >= 0, 1, -1).astype(np.int8)
            ts, _, _ = _bump_first_hits(scene, p, l_dir, np.zeros(len(rows)), dist, threads,
                                        hits.object_id[rows], sense)
            shadow[rows, k] = np.isfinite(ts)
            shadow_rays += len(rows)
        timings["shadow"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    image = shade(scene, hits, d, shadow)
    timings["shade"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - start
    trace_time = timings["trace"] + timings["shadow"]
    stats.update({
        "timings": timings,
        "rays_cast": int(n + shadow_rays),
        "primary_rays": int(n),
        "shadow_rays": int(shadow_rays),
        "rays_per_s": (n + shadow_rays) / trace_time if trace_time > 0 else float("inf"),
        "texture_bytes": int(sum(ob.texture.nbytes for ob in scene.objects)),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    })
    if tracemalloc.is_tracing():
        stats["peak_traced_bytes"] = tracemalloc.get_traced_memory()[1]
    return Frame.from_hits(hits, scene.camera.resolution, shadow, image, stats)


__all__ = ["SHADINGS", "TOLERANCE_REL", "default_tolerance", "intersect", "render", "SceneError"]
