"""Ground-truth hits and frames from the reference mesh (``docs/design.md``, Engines and methods; ``docs/reference-mesh.md``).

``intersect`` casts rays at the mesh with Embree and rebuilds every hit in
float64: the hit point from the triangle's float64 vertices and barycentrics
(Embree's, refined by a float64 solve on the triangle it found; not
``o + t d`` from Embree's float32 t), t as the distance of that point along the
unit ray direction, the facet's geometric normal oriented to the side of the
surface normal N, uv and T interpolated from the vertices, and the Blinn
shading normal of the contract at the interpolated uv.  ``render`` adds shadow
rays (Embree's occlusion query from an origin moved off the facet by the
float32 bound of ``tolerances``) and shading (``idm.shading.shade``).
"""

from __future__ import annotations

import time

import numpy as np

from idm.engine import Engine, Occlusion, register_engine
from idm.engine import render as render_engine
from idm.hits import TANGENT, Hits

from .embree import resolve_threads
from .rebuild import fill_object
from .meshset import DEFAULT_SUBDIVISIONS, MeshSet, build, check_subdivisions

TRACE_CHUNK = 1 << 15
"""Rays traced and rebuilt at once by ``intersect``, per thread (every ray is independent, so the
chunk only bounds the per-ray temporaries, ~200 bytes a ray, not the results)."""

REFINE_CHUNK = 1 << 16
"""Rays refined, and shadow segments proven, at once (bounds the march's per-ray temporaries,
~200 bytes a ray; few enough chunks that the parallel kernels' start-up stays negligible)."""


def ray_chunks(n, size):
    """Slices cutting ``range(n)`` into ``max(1, n // size)`` nearly equal chunks: each holds at
    least ``size`` rays (or all of them), so the per-chunk temporaries stay bounded."""
    c = max(1, n // size)
    edges = [i * n // c for i in range(c + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def check_rays(origins, directions):
    """Validated float64 copies ``(origins, unit directions)`` of two (n, 3) arrays.

    Raises
    ------
    ValueError
        Naming the shapes when they are not both (n, 3), or when a value is not finite or a
        direction is zero.
    """
    o, d, length = _checked_rays(origins, directions)
    return o, d / length[:, None]


def _checked_rays(origins, directions):
    """``check_rays`` without the normalisation: (origins, directions) float64, C-contiguous (no
    copy when they already are), validated, and the directions' lengths."""
    from ._kernels_embree import ray_lengths

    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"origins and directions: expected two (n, 3) arrays of the same shape, "
                         f"got {o.shape} and {d.shape}")
    o, d = np.ascontiguousarray(o), np.ascontiguousarray(d)
    length, finite = np.empty(len(o)), np.empty(len(o), bool)
    if len(o):
        ray_lengths(o, d, length, finite)        # one parallel pass (np.linalg.norm's numbers)
    if not finite.all():
        raise ValueError("origins and directions: expected finite values (found NaN or inf)")
    if np.any(length == 0):
        raise ValueError(f"directions: expected non-zero vectors, row {int(np.argmin(length))} is zero")
    return o, d, length


def mesh_for(scene, subdivisions=None, mesh=None, dicing_rate=None, tolerance=None):
    """The MeshSet to trace: ``mesh`` if given (checked against the scene), else a new one at k
    (or at the per-object k that ``dicing_rate`` pixels asks for).

    Returns
    -------
    mesh : MeshSet
    built_seconds : float
        Tessellation time spent here (0 when ``mesh`` was given).
    """
    if mesh is not None:
        if not isinstance(mesh, MeshSet):
            raise ValueError(f"mesh: expected a reference_mesh.MeshSet, got {type(mesh).__name__}")
        if subdivisions is not None and check_subdivisions(subdivisions) != mesh.subdivisions:
            raise ValueError(f"subdivisions: got {subdivisions} but the mesh given was built with "
                             f"subdivisions={mesh.subdivisions}")
        if mesh.scene_hash != scene.content_hash() or len(mesh.objects) != len(scene.objects):
            raise ValueError("mesh: it was built for another scene (content hash differs)")
        return mesh, 0.0
    start = time.perf_counter()
    if tolerance is not None:
        mesh = build(scene, subdivisions, dicing_rate=dicing_rate, tolerance=tolerance)
    elif dicing_rate is not None:
        mesh = build(scene, subdivisions, dicing_rate=dicing_rate)
    else:
        mesh = build(scene, DEFAULT_SUBDIVISIONS if subdivisions is None else subdivisions)
    return mesh, time.perf_counter() - start


def intersect(scene, origins, directions, subdivisions=None, mesh=None, threads=None, dicing_rate=None,
              *, refine=True, tolerance=None):
    """First hit of each ray with the reference mesh of the scene.

    Parameters
    ----------
    scene : idm.Scene
    origins, directions : (n, 3) float
        World space; directions are normalised here (t is a world distance).
    subdivisions : int, optional
        k steps per texel interval (default ``DEFAULT_SUBDIVISIONS``); ignored if ``mesh``
        is given, except that it must then agree with it.
    mesh : MeshSet, optional
        A mesh from ``build(scene, k)`` to reuse (its Embree scene is cached on it).
    threads : int, optional
        Threads tracing in parallel (default ``os.cpu_count()``); results do not depend on it.
    dicing_rate : float, optional
        Instead of ``subdivisions``: mesh density as the largest projected edge in pixels
        (see ``reference_mesh.dicing``).
    tolerance : float, optional
        Instead of ``subdivisions``: dice each patch until its certified bound is below this
        (world units) where rays can meet it (``reference_mesh.adaptive``).
    refine : bool
        On (the default): refine every hit on the exact displaced surface and certify it
        (``reference_mesh.refine``): t, position, uv, height and both normals then come
        from the exact surface, ``bound`` is proven and ``uncertain`` marks the rays where
        no proof was found (those keep the facet hit).  ``refine=False``: facet hits,
        ``bound`` NaN.

    Returns
    -------
    idm.Hits
        ``flags`` 0, except ``idm.hits.TANGENT`` on the rays the refinement finds tangent within
        float64 (a touch: reported as a hit at the touch's midpoint, ``bound`` half its width;
        ``reference_mesh.refine.refine``); ``steps`` 1 plus the refinement's evaluations.
    """
    if refine:
        origins, directions = check_rays(origins, directions)
        lengths = None
    else:                                  # the kernels divide by the lengths: no normalised copy
        origins, directions, lengths = _checked_rays(origins, directions)
    mesh, _ = mesh_for(scene, subdivisions, mesh, dicing_rate, tolerance)
    return _trace(scene, mesh, origins, directions, threads, refine=refine, lengths=lengths)


def _trace(scene, mesh, origins, directions, threads, refine=False, facets=None, lengths=None):
    """Hits of the rays on the mesh; ``refine`` as for ``intersect``.  ``facets``, a dict, gets
    the facet hit points and normals (``position``, ``normal``) before any refinement.
    ``lengths``: the directions are not unit yet, these are their lengths (the kernels divide
    by them: the numbers ``check_rays`` gives)."""
    tracer = mesh.tracer()
    n = len(origins)
    hits = _blank_hits(n, threads)
    reach = np.full(n, np.nan) if refine else None        # only the refinement reads it
    chunk = TRACE_CHUNK * resolve_threads(threads)
    for start in range(0, n, chunk):
        sl = slice(start, min(n, start + chunk))
        o, d, lg = origins[sl], directions[sl], None if lengths is None else lengths[sl]
        geom_id, prim_id, bu, bv = tracer.intersect(o, d, threads, lengths=lg)
        for g, obj_mesh in enumerate(mesh.objects):
            sel = np.flatnonzero(geom_id == g)
            if sel.size:
                fill_object(scene.objects[obj_mesh.object_id], obj_mesh, hits, start + sel, prim_id, bu, bv,
                            o, d, reach, threads, take=sel, lengths=lg)
        del geom_id, prim_id, bu, bv
    if facets is not None:
        facets["position"], facets["normal"] = hits.position.copy(), hits.normal.copy()
    if refine:
        _refine(scene, mesh, hits, origins, directions, reach)
    return hits


def _blank_hits(n, threads):
    """``Hits.empty(n)`` with steps 1, filled in parallel (``_kernels_rebuild.blank_hits``)."""
    from idm._numba_config import set_threads

    from ._kernels_rebuild import blank_hits

    e = np.empty
    hits = Hits(hit=e(n, bool), t=e(n), position=e((n, 3)), normal=e((n, 3)), shading_normal=e((n, 3)),
                uv=e((n, 2)), height=e(n), object_id=e(n, np.int64), flags=e(n, np.uint32), steps=e(n, np.int64),
                bound=e(n), uncertain=e(n, bool))
    prev = set_threads(resolve_threads(threads))          # (uniform rows: static shares)
    try:
        blank_hits(hits.hit, hits.t, hits.position, hits.normal, hits.shading_normal, hits.uv, hits.height,
                   hits.object_id, hits.flags, hits.steps, hits.bound, hits.uncertain)
    finally:
        set_threads(prev)
    return hits


def _refine(scene, mesh, hits, origins, directions, reach):
    """Replace the facet hits by certified exact ones where the proof succeeds (``refine``);
    a proven miss clears the facet hit, and a mesh miss proven a hit becomes one."""
    from idm._kernels_model import object_record

    from ._kernels_rebuild import exact_attributes
    from .refine import refine, scene_fields

    if mesh._fields is None:
        mesh._fields = scene_fields(scene, mesh._derivative_bounds)
        mesh._derivative_bounds = None
    n = len(hits)
    proven, obj, t, bound = np.empty(n, bool), np.empty(n, np.int64), np.empty(n), np.empty(n)
    steps, tangent = np.empty(n, np.int64), np.empty(n, bool)
    for sl in ray_chunks(n, REFINE_CHUNK):                # every ray is proven on its own
        proven[sl], obj[sl], t[sl], bound[sl], steps[sl], tangent[sl] = refine(
            scene, mesh._fields, origins[sl], directions[sl], hits.object_id[sl], hits.t[sl], reach[sl])
    hits.steps += steps
    hits.bound[:] = bound
    hits.uncertain[:] = ~proven
    hits.flags[tangent] |= np.uint32(TANGENT)
    gone = np.flatnonzero(proven & (obj < 0) & hits.hit)     # a facet hit the proof finds empty
    if gone.size:
        hits.hit[gone], hits.t[gone], hits.object_id[gone] = False, np.inf, -1
        for field in (hits.position, hits.normal, hits.shading_normal, hits.uv, hits.height):
            field[gone] = np.nan
    rows = np.flatnonzero(proven & (obj >= 0))
    if rows.size == 0:
        return
    hits.hit[rows] = True
    hits.object_id[rows] = obj[rows]
    hits.t[rows] = t[rows]
    hits.position[rows] = origins[rows] + t[rows, None] * directions[rows]
    for k, o in enumerate(scene.objects):
        sel = rows[obj[rows] == k]
        if sel.size:
            m = len(sel)
            uv, T, normal, shading = np.empty((m, 2)), np.empty(m), np.empty((m, 3)), np.empty((m, 3))
            exact_attributes(object_record(o), np.ascontiguousarray(o.transform.to_local(hits.position[sel])),
                             uv, T, normal, shading)
            hits.uv[sel], hits.height[sel], hits.normal[sel], hits.shading_normal[sel] = uv, T, normal, shading


def _certify_shadows(scene, mesh, hits, blocked, unsure, light, threads):
    """Shadow states toward light ``k`` from the certified exact hit points, proven by
    ``refine.shadow_proofs`` (the mesh's first hit along each segment is the hint); where no
    proof is found the facet's shadow stays in ``blocked`` and ``unsure`` is set (uncertain
    primary hits are unsure too).  ``hits`` are hit rows.  Returns the number of rays cast."""
    unsure[hits.uncertain] = True
    rows = np.flatnonzero(hits.hit & ~hits.uncertain)
    if rows.size == 0:
        return 0
    for part in ray_chunks(rows.size, REFINE_CHUNK):       # every segment is proven on its own
        _certify_shadow_rows(scene, mesh, hits, rows[part], blocked, unsure, light, threads)
    return int(rows.size)


def _certify_shadow_rows(scene, mesh, hits, rows, blocked, unsure, light, threads):
    """``_certify_shadows`` on the proven hit rows ``rows``."""
    from .refine import shadow_proofs

    points = hits.position[rows]
    d, dist = light.towards(points)
    tfar = dist if light.kind == "point" else np.full(len(rows), np.inf)
    # Embree, in float32, may hit a triangle through a query's origin again (``tolerances``):
    # a hinted triangle's slab is thickened by that offset, so a query from beyond it does not
    offset = mesh.tracer().offset

    def hint(sub, t_from):
        """The mesh's first hit on rays ``sub`` beyond ``t_from``: object, t, bound-slab reach."""
        o = points[sub] + t_from[:, None] * d[sub]
        geom_id, prim_id, bu, bv = mesh.tracer().intersect(o, d[sub], threads)
        obj = np.full(len(sub), -1, np.int64)
        t = np.full(len(sub), np.inf)
        reach = np.full(len(sub), np.inf)
        for g, obj_mesh in enumerate(mesh.objects):
            sel = np.flatnonzero(geom_id == g)
            if sel.size == 0:
                continue
            tri = obj_mesh.faces[prim_id[sel]]
            p0, p1, p2 = (obj_mesh.vertices[tri[:, c]] for c in range(3))
            w = barycentrics(p0, p1, p2, o[sel], d[sub][sel], bu[sel], bv[sel])
            position = w[:, :1] * p0 + w[:, 1:2] * p1 + w[:, 2:] * p2
            facet = np.cross(p1 - p0, p2 - p0)
            length = np.linalg.norm(facet, axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                cos = np.abs(np.sum(facet * d[sub][sel], axis=1)) / length
                reach[sel] = np.where(length > 0, (obj_mesh.bound[prim_id[sel]] + offset) / cos, np.inf)
            obj[sel] = obj_mesh.object_id
            t[sel] = t_from[sel] + np.sum((position - o[sel]) * d[sub][sel], axis=1)
        return obj, t, reach

    # the first query from where the mesh around the hit point is no longer hit: its object's
    # largest triangle bound plus ``offset`` off the tangent plane (the mesh lies within that
    # bound of the surface; a hint only places brackets, and the proof searches the whole segment)
    everything = np.arange(len(rows))
    slab = np.zeros(len(scene.objects))
    for obj_mesh in mesh.objects:
        slab[obj_mesh.object_id] = obj_mesh.max_bound
    with np.errstate(divide="ignore"):
        t0 = (slab[hits.object_id[rows]] + offset) / np.abs(np.sum(hits.normal[rows] * d, axis=1))
    hint_obj, hint_t, hint_reach = hint(everything, np.where(t0 < tfar, t0, 0.0))
    proven, proof_blocked = shadow_proofs(scene, mesh._fields, points, d, tfar, hint_obj, hint_t, hint_reach,
                                    next_hint=hint)
    blocked[rows[proven]] = proof_blocked[proven]
    unsure[rows[~proven]] = True


def barycentrics(p0, p1, p2, origins, directions, bu, bv):
    """Barycentric weights of each hit on its float64 triangle.

    The ray is intersected again, in float64, with the triangle Embree found
    (Moller-Trumbore), so the rebuilt point lies on the ray and on the triangle's
    plane to float64 precision instead of carrying Embree's float32 error (~1e-7 of
    the scene, along the triangle).  Where the float64 crossing falls just outside
    the triangle (Embree's float32 test picked it for a ray through a neighbour within
    its rounding), the weights are clipped to the triangle, so the point stays on the surface
    (off the ray by at most Embree's float32 error; the shadow offset of ``tolerances`` is
    derived for points on their triangle); where the ray is parallel
    to the float64 plane (zero determinant), Embree's own barycentrics are used.

    Parameters
    ----------
    p0, p1, p2 : (m, 3) float64
        Triangle vertices (world).
    origins, directions : (m, 3) float64
        The rays (unit directions).
    bu, bv : (m,) float64
        Embree's barycentrics (weights of p1 and p2).

    Returns
    -------
    (m, 3) float64
        Weights of p0, p1, p2, non-negative, summing to 1.
    """
    e1, e2 = p1 - p0, p2 - p0
    pvec = np.cross(directions, e2)
    det = np.sum(e1 * pvec, axis=1)
    tvec = origins - p0
    qvec = np.cross(tvec, e1)
    ok = (det != 0) & np.isfinite(det)
    safe = np.where(ok, det, 1.0)
    w1 = np.where(ok, np.sum(tvec * pvec, axis=1) / safe, bu)
    w2 = np.where(ok, np.sum(directions * qvec, axis=1) / safe, bv)
    w = np.maximum(np.stack([1.0 - w1 - w2, w1, w2], axis=1), 0.0)
    return w / np.sum(w, axis=1, keepdims=True)


def shadow_rays(light, points, normals, offset):
    """Shadow-ray origins, unit directions and segment ends for one light.

    The origin is moved ``offset`` off the facet along its normal, to the light's side;
    a point light's segment ends ``offset`` short of the light (see ``tolerances``).

    Parameters
    ----------
    light : idm.Light
    points, normals : (n, 3) float64
        Hit points and their unit facet normals.
    offset : float

    Returns
    -------
    origins, directions : (n, 3) float64
    tfar : (n,) float64
        inf for a directional light; segments that would be empty get 0.
    """
    l_dir, _ = light.towards(points)
    side = np.where(np.sum(normals * l_dir, axis=1) < 0, -1.0, 1.0)
    origins = points + (offset * side)[:, None] * normals
    if light.kind == "point":
        to_light = light.vector - origins
        dist = np.linalg.norm(to_light, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            directions = to_light / dist[:, None]
        tfar = dist - offset
        empty = ~(tfar > 0)
        directions[empty] = (0.0, 0.0, 1.0)
        tfar[empty] = 0.0
    else:
        directions = -light.vector / np.linalg.norm(light.vector) + np.zeros_like(points)
        tfar = np.full(len(points), np.inf)
    return origins, directions, tfar


@register_engine
class MeshEngine(Engine):
    """The reference mesh as an engine (``idm.engine``): tessellation and BVH are its
    preparation, Embree plus the float64 rebuild its first hits, Embree's occlusion
    query from an origin moved off the facet by the derived float32 offset of
    ``tolerances`` its shadow test."""

    name = "reference_mesh"
    role = "reference"
    label = "reference_mesh"

    def __init__(self, scene, subdivisions=None, mesh=None, threads=None, dicing_rate=None, refine=False,
                 tolerance=None):
        super().__init__(scene)
        self.threads = resolve_threads(threads)
        self.refine = bool(refine)
        self._last = None                  # (hit mask, facet positions, facet normals) of the last first_hits
        self.mesh, tessellate_s = mesh_for(scene, subdivisions, mesh, dicing_rate, tolerance)
        bvh_cached = self.mesh.has_tracer
        self.tracer = self.mesh.tracer()
        self.prepare_timings = {"tessellate": tessellate_s,
                                "bvh_build": 0.0 if bvh_cached else self.tracer.build_seconds}

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        if np.any(np.asarray(t_min) != 0.0) or np.any(np.isfinite(np.asarray(t_max))):
            raise ValueError("t_min, t_max: the reference mesh traces whole rays (0, inf) only")
        facets = {}
        hits = _trace(self.scene, self.mesh, origins, directions, self.threads, refine=self.refine,
                      facets=facets)
        self._last = (hits.hit.copy(), facets["position"], facets["normal"])
        return hits

    def occluded(self, hits, light):
        """Embree's occlusion query from the facet point (the driver passes the rows of the last
        ``first_hits`` that hit); with ``refine``, shadows are then proven from the exact hit
        points (``_certify_shadows``) and ``Occlusion.uncertain`` marks those that are not."""
        position, normal = hits.position, hits.normal
        if self._last is not None and int(np.count_nonzero(self._last[0])) == len(hits):
            rows = np.flatnonzero(self._last[0])
            position, normal = self._last[1][rows], self._last[2][rows]
            # a mesh miss the proof found a hit has no facet: its exact point and normal stand in
            new = np.isnan(position[:, 0])
            position[new], normal[new] = hits.position[new], hits.normal[new]
        blocked = np.zeros(len(hits), bool)
        o, d, tfar = shadow_rays(light, position, normal, self.tracer.offset)
        live = tfar > 0
        blocked[live] = self.tracer.occluded(o[live], d[live], tfar[live], self.threads)
        n = int(np.count_nonzero(live))
        del o, d, tfar, live
        if not self.refine:
            return Occlusion(blocked, n, n)
        unsure = np.zeros(len(hits), bool)
        n += _certify_shadows(self.scene, self.mesh, hits, blocked, unsure, light, self.threads)
        return Occlusion(blocked, n, n, uncertain=unsure)

    def stats(self):
        mesh, tracer = self.mesh, self.tracer
        return {
            "subdivisions": mesh.subdivisions,
            "subdivisions_per_object": mesh.stats.get("subdivisions_per_object"),
            "dicing_rate": mesh.stats.get("dicing_rate"),
            "threads": self.threads,
            "triangles": mesh.n_triangles,
            "bytes": mesh.nbytes,
            "embree_bytes": tracer.embree_bytes,
            "build_seconds": mesh.stats.get("build_seconds", 0.0) + tracer.build_seconds,
            "shadow_offset": tracer.offset,
            "refine": self.refine,
            "mesh_tolerance": mesh.stats.get("tolerance"),
            "max_triangle_bound": mesh.stats.get("max_bound"),
        }


def render(scene, subdivisions=None, mesh=None, threads=None, dicing_rate=None, *, refine=True, tolerance=None):
    """Render the scene's camera view from its reference mesh.

    Parameters
    ----------
    scene : idm.Scene
    subdivisions, mesh, threads
        As for ``intersect``.
    dicing_rate : float, optional
        Instead of ``subdivisions``: mesh density as the largest projected edge in pixels
        (see ``reference_mesh.dicing``; one k per object).
    tolerance : float, optional
        As for ``intersect``: dicing to a certified triangle bound where rays can meet the surface.
    refine : bool
        As for ``intersect`` (on by default): certified hits on the exact surface with per-pixel ``bound`` and
        ``uncertain``; shadows proven from the exact points (``shadow_uncertain`` marks those
        that are not, which keep the facet's Embree answer); ``refine=False``: the facet render.

    Returns
    -------
    idm.Frame
        ``stats``: the driver's (``idm.engine.render_frame``; ``timings`` has the phases
        ``tessellate``, ``bvh_build``, ``trace`` (Embree and the float64 rebuild),
        ``shadow``, ``shade``, ``total``) plus ``engine`` ("reference_mesh"),
        ``subdivisions``, ``subdivisions_per_object``, ``dicing_rate``, ``threads``,
        ``triangles``, ``bytes`` (mesh arrays), ``embree_bytes`` (resident memory
        Embree's build added), ``build_seconds`` (tessellation + BVH) and
        ``shadow_offset``, ``refine``, ``max_triangle_bound``.
    """
    return render_engine("reference_mesh", scene, subdivisions=subdivisions, mesh=mesh, threads=threads,
                         dicing_rate=dicing_rate, refine=refine, tolerance=tolerance)
