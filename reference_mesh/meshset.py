"""The reference mesh of a whole scene: ``build`` and its ``MeshSet``.

``build(scene, subdivisions=k)`` tessellates every object on the uniform grid of
``grid.object_grid_lines`` (``tessellate.tessellate``); ``dicing_rate=px`` picks each object's k
from its projected texel size (``dicing``); ``tolerance=eps`` dices patch by patch to a certified
bound (``adaptive``).  The memory budget is checked before anything is allocated.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .adaptive import build_objects
from .grid import grid_triangles, object_grid_lines
from .tessellate import tessellate
from .tolerances import texture_derivative_bounds

DEFAULT_SUBDIVISIONS = 2
"""k used when neither ``subdivisions`` nor a mesh is given (error O(k^-2) per texel)."""


@dataclass(eq=False)
class MeshSet:
    """Meshes of every object of a scene, plus their build statistics.

    Attributes
    ----------
    objects : list of ObjectMesh
        One per scene object, in scene order.
    subdivisions : int or None
        k of the uniform grid (None for a mesh on other grid lines).
    scene_hash : str
        ``scene.content_hash()`` of the scene it was built for.
    stats : dict
        ``triangles``, ``vertices``, ``bytes`` (mesh arrays), ``build_seconds``
        (tessellation; Embree's BVH is built on the first trace and timed in
        ``tracer().build_seconds``), ``subdivisions`` and ``per_object`` (a list of dicts
        with the same counts).
    """

    objects: list
    subdivisions: int | None
    scene_hash: str
    stats: dict = field(default_factory=dict)
    _tracer: object = field(default=None, repr=False, compare=False)
    _fields: object = field(default=None, repr=False, compare=False)
    _derivative_bounds: object = field(default=None, repr=False, compare=False)
    """Per object ``tolerances.texture_derivative_bounds`` of the uniform build, kept for the
    refinement's tables (``refine.scene_fields``), which drops them once it has read them."""

    @property
    def n_triangles(self):
        return sum(m.n_triangles for m in self.objects)

    @property
    def nbytes(self):
        return sum(m.nbytes for m in self.objects)

    @property
    def has_tracer(self):
        """Whether the Embree scene is already built and cached."""
        return self._tracer is not None

    def tracer(self):
        """The Embree scene of this mesh (built on first use, then cached on the MeshSet)."""
        if self._tracer is None:
            from .embree import EmbreeTracer

            self._tracer = EmbreeTracer([(m.vertices, m.faces) for m in self.objects])
        return self._tracer

    def release_tracer(self):
        """Drop the cached Embree scene (frees its memory; the next trace rebuilds it)."""
        self._tracer = None


def check_subdivisions(subdivisions):
    """The subdivision count as an int >= 1, or a ValueError saying what was expected."""
    if isinstance(subdivisions, bool) or not isinstance(subdivisions, (int, np.integer)):
        raise ValueError(f"subdivisions: expected an integer >= 1 (steps per texel interval), "
                         f"got {subdivisions!r}")
    if subdivisions < 1:
        raise ValueError(f"subdivisions: expected an integer >= 1 (steps per texel interval), "
                         f"got {int(subdivisions)}")
    return int(subdivisions)


def check_mesh_memory(scene, ks, knob="a smaller --subdivisions"):
    """Raise ``idm.limits.MemoryLimitError`` before building when the meshes of ``scene`` at the
    per-object ``ks`` would not fit the memory budget (and ValueError past Embree's int32 indices)."""
    from idm import limits

    counts = [grid_triangles(obj, k) for obj, k in zip(scene.objects, ks)]
    ks_text = ", ".join(str(k) for k in ks) if len(set(ks)) > 1 else str(ks[0])
    limits.check(sum(counts) * limits.MESH_TRIANGLE_BYTES,
                 f"{scene.name}: the reference mesh ({sum(counts):.3g} triangles at k = {ks_text})", knob)
    for obj, n in zip(scene.objects, counts):
        if n / 2 >= np.iinfo(np.int32).max:
            raise limits.MemoryLimitError(f"{scene.name}: {obj.name}: the reference mesh would have {n / 2:.3g} vertices, "
                             f"more than Embree's int32 indices hold; use {knob}")


def build(scene, subdivisions=None, *, dicing_rate=None, tolerance=None):
    """Tessellate every object of a scene: uniform, by screen-space rate, or to a tolerance.

    Parameters
    ----------
    scene : idm.Scene
    subdivisions : int
        k >= 1 steps per texel interval, the same for every object.
    dicing_rate : float, optional
        Instead of ``subdivisions``: the largest projected edge length in pixels; each
        object gets the smallest k that meets it where the camera sees it
        (``dicing.subdivisions_for_rate``).
    tolerance : float, optional
        Instead of both: the largest certified triangle bound (world units) wanted where a
        camera or shadow ray can meet the surface; each patch is diced until its bound is below
        it, patches no such ray can meet stay at the coarsest level, and neighbouring levels are
        stitched crack-free (``reference_mesh.adaptive``).

    Returns
    -------
    MeshSet
        ``subdivisions`` is k when every object has the same k, else None;
        ``stats["subdivisions_per_object"]`` lists them.
    """
    from .dicing import subdivisions_for_rate

    extra = {}
    if tolerance is not None:
        if subdivisions is not None or dicing_rate is not None:
            raise ValueError("tolerance: expected it instead of subdivisions and dicing_rate, got both")
        return _build_to_tolerance(scene, tolerance)
    if dicing_rate is not None:
        if subdivisions is not None:
            raise ValueError("subdivisions and dicing_rate: expected one of them, got both")
        ks, texel_px, clamped = subdivisions_for_rate(scene, dicing_rate)
        extra = {"dicing_rate": float(dicing_rate), "texel_pixels_per_object": texel_px,
                 "dicing_clamped": clamped}
    else:
        ks = [check_subdivisions(subdivisions)] * len(scene.objects)
    check_mesh_memory(scene, ks, "a coarser --dicing-rate" if dicing_rate is not None else "a smaller --subdivisions")
    start = time.perf_counter()
    meshes, per_object, tables = [], [], []
    for index, (obj, k) in enumerate(zip(scene.objects, ks)):
        t0 = time.perf_counter()
        u_lines, v_lines = object_grid_lines(obj, k)
        tables.append(texture_derivative_bounds(obj.texture))
        mesh = tessellate(obj, u_lines, v_lines, object_id=index, tables=tables[-1])
        meshes.append(mesh)
        per_object.append({"name": obj.name, "subdivisions": k, "triangles": mesh.n_triangles,
                           "max_bound": mesh.max_bound,
                           "vertices": len(mesh.vertices), "bytes": mesh.nbytes,
                           "build_seconds": time.perf_counter() - t0})
    k_all = ks[0] if len(set(ks)) == 1 else None
    stats = {"subdivisions": k_all,
             "subdivisions_per_object": list(ks),
             "triangles": sum(p["triangles"] for p in per_object),
             "vertices": sum(p["vertices"] for p in per_object),
             "bytes": sum(p["bytes"] for p in per_object),
             "max_bound": max(p["max_bound"] for p in per_object),
             "build_seconds": time.perf_counter() - start,
             "per_object": per_object, **extra}
    return MeshSet(meshes, k_all, scene.content_hash(), stats, _derivative_bounds=tables)


def _build_to_tolerance(scene, tolerance):
    start = time.perf_counter()
    meshes, per_object = [], []
    for obj, (mesh, info) in zip(scene.objects, build_objects(scene, tolerance)):
        meshes.append(mesh)
        per_object.append({"name": obj.name, "subdivisions": None, "triangles": mesh.n_triangles,
                           "max_bound": mesh.max_bound, "vertices": len(mesh.vertices), "bytes": mesh.nbytes,
                           **info})
    stats = {"subdivisions": None, "subdivisions_per_object": [None] * len(meshes), "tolerance": float(tolerance),
             "triangles": sum(p["triangles"] for p in per_object),
             "vertices": sum(p["vertices"] for p in per_object),
             "bytes": sum(p["bytes"] for p in per_object),
             "max_bound": max(p["max_bound"] for p in per_object),
             "build_seconds": time.perf_counter() - start, "per_object": per_object}
    return MeshSet(meshes, None, scene.content_hash(), stats)
