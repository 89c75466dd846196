"""Public rendering API: ``idm.intersect`` and ``idm.render`` (``docs/design.md``, Engines and methods).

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
import time

import numba
import numpy as np

from idm import hits as _hits
from idm._numba_config import interleaved_workers, parallel_region, set_threads
from idm.engine import Engine, Occlusion, get_engine, register_engine
from idm.engine import render as render_engine
from idm.hits import Hits
from idm.scene import Scene, SceneError, load_scene
from . import DEFAULT_METHOD, METHODS, get_method
from idm.surfaces import _kernels as geo
from idm.tolerances import GRAZING_COS, TOLERANCE_REL   # grazing hits; default accuracy on t

SHADINGS = ("idm", "bump")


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


class IDMEngine(Engine):
    """Inverse displacement mapping with one search method of ``idm.search.METHODS``.

    Per-object preparation is the method's ``prepare`` (e.g. the min-max pyramid);
    every object is searched in its local frame.  Subclasses, one per method, are
    registered under the method's name (``minmax``, ``paper``).
    """

    role = "idm"
    label = "idm"
    method = ""

    def __init__(self, scene, tolerance=None, threads=None):
        super().__init__(_scene(scene))
        self.module = get_method(self.method)
        self.tolerance = _tolerance(self.scene, tolerance)
        self.threads = threads
        t0 = time.perf_counter()
        with parallel_region(threads):       # (the pyramid's level 0 is built in parallel)
            self.prepared = [self.module.prepare(obj) for obj in self.scene.objects]
        self.prepare_timings = {"prepare": time.perf_counter() - t0}

    @property
    def nbytes(self):
        return int(sum(getattr(p, "nbytes", 0) for p in self.prepared))

    def stats(self):
        return {"shading": "idm", "method": self.method, "tolerance": self.tolerance,
                "threads": _threads(self.threads), "structure_bytes": self.nbytes}

    def nearest(self, origins, directions, t_min, t_max, own_object=None, own_sense=None, any_hit=False):
        """(t, object_id, uv, flags, steps): nearest root over all objects.

        own_object / own_sense : (n,) int arrays; rows whose ray starts on object k get
        that object searched with the given sense (shadow rays), others sense 0.
        any_hit : only whether a root exists matters (shadow rays): see ``idm.search``;
            a ray blocked by one object is not searched on the next ones.
        """
        n = len(origins)
        best = flags = steps = None
        for k, obj in enumerate(self.scene.objects):
            tf = obj.transform
            o_l = np.ascontiguousarray(tf.to_local(origins))
            d_l = np.ascontiguousarray(tf.vector_to_local(directions))
            if own_object is None:
                sense = np.zeros(n, np.int8)
            else:
                sense = np.where(own_object == k, own_sense, 0).astype(np.int8)
            if best is None:
                t_hi = t_max          # nothing found yet
            else:
                t_hi = np.where(np.isfinite(best[0]), -np.inf, t_max) if any_hit else np.minimum(t_max, best[0])
            t, u, v, fl, st = self.module.trace(obj, self.prepared[k], o_l, d_l, t_min, t_hi, self.tolerance,
                                                self.threads, sense, any_hit=any_hit)
            best = _nearer(k, t, u, v, best)
            if flags is None:
                flags = fl.astype(np.uint32, copy=False)     # fresh arrays of the search: no copy
                steps = st.astype(np.int64, copy=False)
            else:
                flags |= fl.astype(np.uint32)
                steps += st
        if best is None:
            return (*_no_hits(n), np.zeros(n, np.uint32), np.zeros(n, np.int64))
        return (*best, flags, steps)

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        n = len(origins)
        t_lo = _per_ray(t_min, n, "t_min", 0.0)
        t_hi = _per_ray(t_max, n, "t_max", np.inf)
        t, obj, uv, flags, steps = self.nearest(origins, directions, t_lo, t_hi)
        t0 = time.perf_counter()
        hits = _make_hits(self.scene, origins, directions, t, obj, uv, flags, steps, self.threads)
        self.last_phases["attributes"] = time.perf_counter() - t0
        return hits

    def leaving_hits(self, origins, directions, object_id, sense):
        """First hits of rays that start on the surface of object ``object_id`` (n,) and leave
        it: only a crossing of the given ``sense`` (n,) counts on that object (see
        ``idm.search``), so the originating root is never returned, with no epsilon."""
        n = len(origins)
        t, obj, uv, flags, steps = self.nearest(origins, directions, np.zeros(n), np.full(n, np.inf),
                                                np.asarray(object_id, np.int64), np.asarray(sense, np.int8))
        return _make_hits(self.scene, origins, directions, t, obj, uv, flags, steps, self.threads)

    def occluded(self, hits, light):
        l_dir, dist = light.towards(hits.position)
        sense = _leaving_sense(hits.normal, l_dir)
        t, _, _, _, steps = self.nearest(hits.position, l_dir, np.zeros(len(hits)), dist, hits.object_id, sense,
                                         any_hit=True)
        return Occlusion(np.isfinite(t), len(hits), int(steps.sum()))


def _nearer(k, t, u, v, best):
    """Object k's answers (t, u, v per ray) merged into the nearest so far, ``best`` = (t,
    object id, uv), or None before the first object; returns the merged triple (one
    pass of ``_kernels_render.nearer``: the first object's answers with -1 / NaN where
    it has no root, a later object's in the rows where its t is nearer)."""
    from ._kernels_render import nearer

    n = len(t)
    first = best is None
    if first:
        best = np.empty(n), np.empty(n, np.int64), np.empty((n, 2))
    nearer(int(k), np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(u, dtype=np.float64),
           np.ascontiguousarray(v, dtype=np.float64), first, *best)
    return best


def _no_hits(n):
    """(t, object id, uv) of rays that meet no object."""
    return np.full(n, np.inf), np.full(n, -1, np.int64), np.full((n, 2), np.nan)


def _leaving_sense(normals, l_dir):
    """The sense of the crossing a shadow ray leaving its own surface may accept (see
    ``idm.search``): +1 (only entering the solid) when it leaves along the normal,
    normal . l_dir >= 0 (one kernel pass, ``idm._kernels_frame.leaving_sense``)."""
    from idm._kernels_frame import leaving_sense

    N = np.ascontiguousarray(normals, dtype=np.float64)
    out = np.empty(len(N), np.int8)
    leaving_sense(N, np.ascontiguousarray(l_dir, dtype=np.float64), interleaved_workers(len(N)), out)
    return out


def _threads(threads):
    return int(threads) if threads is not None else numba.get_num_threads()


for _name in METHODS:
    register_engine(type(f"IDMEngine_{_name}", (IDMEngine,), {"name": _name, "method": _name}))


def _fill_hits(scene, hits, origins, directions, t, obj_id, uv, bump=False, threads=None):
    """Fill position, normal, shading_normal, height, uv and object_id of the rows that
    hit, and (not ``bump``) the GRAZING flag, per object in one kernel pass
    (``_kernels_render.fill_hits``; the numba twin of ``shading.fill_attributes``, same
    contract formulas; ``bump``: the geometric normal is the base surface's N)."""
    from idm._kernels_model import hit_arrays, object_record

    from ._kernels_render import fill_hits

    O = np.ascontiguousarray(origins, dtype=np.float64)
    D = np.ascontiguousarray(directions, dtype=np.float64)
    t = np.ascontiguousarray(t, dtype=np.float64)
    obj_id = np.ascontiguousarray(obj_id, dtype=np.int64)
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    graze = 0 if bump else int(_hits.GRAZING)
    out = hit_arrays(hits)
    with parallel_region(threads):
        for k, obj in enumerate(scene.objects):
            with np.errstate(invalid="ignore", divide="ignore"):
                fill_hits(object_record(obj), k, bool(bump), O, D, t, obj_id, uv, GRAZING_COS, graze,
                          interleaved_workers(len(O)), out)


def _make_hits(scene, origins, directions, t, obj_id, uv, flags, steps, threads=None, bump=False):
    """``Hits`` of the rays from the search's answers (its fresh arrays t, flags and steps
    are taken over, not copied)."""
    n = len(origins)
    t = np.ascontiguousarray(t, dtype=np.float64)
    flags = np.ascontiguousarray(flags, dtype=np.uint32)
    steps = np.ascontiguousarray(steps, dtype=np.int64)
    if not scene.objects:
        hits = Hits.empty(n)
        hits.flags[:], hits.steps[:] = flags, steps
        return hits
    # fill_hits' first pass writes every row of these (the miss values where nothing was hit)
    hits = Hits(hit=np.isfinite(t), t=t, position=np.empty((n, 3)), normal=np.empty((n, 3)),
                shading_normal=np.empty((n, 3)), uv=np.empty((n, 2)), height=np.empty(n),
                object_id=np.empty(n, np.int64), flags=flags, steps=steps)
    _fill_hits(scene, hits, origins, directions, t, obj_id, uv, bump=bump, threads=threads)
    return hits


def intersect(scene, origins, directions, t_min=0.0, t_max=None, method=DEFAULT_METHOD,
              tolerance=None, threads=None):
    """First hit of each world ray with the displaced surfaces (``docs/design.md``, Engines).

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
    get_method(method)
    engine = get_engine(method)(scene, tolerance=tolerance, threads=threads)
    return engine.first_hits(o, d, t_min, t_max)


# --------------------------------------------------------------------------- bump mapping

@register_engine
class BumpEngine(Engine):
    """Blinn bump mapping: the undisplaced base quadrics, shaded with the Blinn normal of
    the height map; shadows come from the base surfaces (the baseline of the paper)."""

    name = "bump"
    role = "baseline"
    label = "idm"

    def __init__(self, scene, tolerance=None, threads=None):
        super().__init__(_scene(scene))
        self.tolerance = _tolerance(self.scene, tolerance)
        self.threads = threads
        self.prepare_timings = {"prepare": 0.0}

    def stats(self):
        return {"shading": "bump", "method": "bump", "tolerance": self.tolerance,
                "threads": _threads(self.threads), "structure_bytes": 0}

    def nearest(self, origins, directions, t_lo, t_hi, own_object=None, own_sense=None):
        from ._kernels_render import base_hits

        scene = self.scene
        n = len(origins)
        best = None
        prev = set_threads(self.threads)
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
                base_hits(kind, sp, o_l, d_l, t_lo, t_hi if best is None else np.minimum(t_hi, best[0]), sense,
                          t, u, v)
                best = _nearer(k, t, u, v, best)
        finally:
            set_threads(prev)
        return _no_hits(n) if best is None else best

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        n = len(origins)
        t, obj, uv = self.nearest(origins, directions, _per_ray(t_min, n, "t_min", 0.0),
                                  _per_ray(t_max, n, "t_max", np.inf))
        t0 = time.perf_counter()
        hits = _make_hits(self.scene, origins, directions, t, obj, uv, np.zeros(n, np.uint32), np.zeros(n, np.int64),
                          self.threads, bump=True)
        self.last_phases["attributes"] = time.perf_counter() - t0
        return hits

    def occluded(self, hits, light):
        l_dir, dist = light.towards(hits.position)
        sense = _leaving_sense(hits.normal, l_dir)
        t, _, _ = self.nearest(hits.position, l_dir, np.zeros(len(hits)), dist, hits.object_id, sense)
        return Occlusion(np.isfinite(t), len(hits), 0)


# --------------------------------------------------------------------------- render

def render(scene, shading="idm", method=DEFAULT_METHOD, tolerance=None, threads=None):
    """Render the scene's camera view (``docs/design.md``, Engines).

    Parameters
    ----------
    scene : Scene, or anything ``load_scene`` accepts.
    shading : "idm" (the displaced surfaces) or "bump" (Blinn bump mapping on the
        undisplaced base surfaces; shadows from the base surfaces).
    method, tolerance, threads : as for ``intersect`` (method is ignored for "bump").

    Returns
    -------
    Frame with the driver's ``stats`` (``idm.engine.render_frame``) and ``engine``
    ("idm"), ``shading``, ``method`` ("bump" for bump mapping), ``tolerance``,
    ``threads``, ``structure_bytes`` (the method's extra memory: the min-max pyramid).
    """
    if shading not in SHADINGS:
        raise ValueError(f"shading: expected one of {SHADINGS}, got {shading!r}")
    scene = _scene(scene)
    if shading == "idm":
        get_method(method)
    return render_engine("bump" if shading == "bump" else method, scene, tolerance=tolerance, threads=threads)


__all__ = ["BumpEngine", "IDMEngine", "SHADINGS", "TOLERANCE_REL", "default_tolerance", "intersect", "render",
           "SceneError"]
