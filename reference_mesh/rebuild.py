"""The float64 rebuild of Embree's hits on one object, in one numba pass.

``reference_mesh.trace._trace`` calls ``fill_object`` on each object's hits: the kernel
(``_kernels_rebuild.rebuild``) re-solves each ray against its float64 triangle,
interpolates the hit point, uv and T, orients the facet normal and evaluates the
Blinn shading normal, so no per-hit numpy temporaries are made (the numpy
twin of the same steps is ``trace.barycentrics`` + ``idm.shading.surface_attributes``).
"""

from __future__ import annotations

import numpy as np

from idm._kernels_model import hit_arrays, object_record
from idm._numba_config import parallel_region


def fill_object(obj, obj_mesh, hits, rows, prim, bu, bv, origins, directions, reach=None, threads=None,
                take=None, lengths=None):
    """Rows ``rows`` of ``hits`` from Embree's primitive ids and barycentrics on one object;
    ``reach[rows]`` (when given and the mesh has certified bounds) gets how far beyond the hit
    the ray leaves the triangle's bound slab.  The i-th row's ray and hit are element i of
    ``prim, bu, bv, origins, directions``, or element ``take[i]`` when ``take`` is given (a
    chunk's own arrays, read in place: no gathered copies).  ``lengths``: the directions are not
    unit, these are their lengths (divided by in the kernel, as ``trace.check_rays`` would).
    The kernel writes the ``Hits`` fields directly."""
    from ._kernels_rebuild import EmbreeHits, MeshArrays, RayArrays, rebuild

    rows = np.ascontiguousarray(rows, np.int64)
    take = np.arange(len(rows)) if take is None else np.ascontiguousarray(take, np.int64)
    with_reach = reach is not None and obj_mesh.bound is not None
    bound = np.ascontiguousarray(obj_mesh.bound, np.float64) if with_reach else np.empty(0)
    out_reach = reach if with_reach else np.empty(0)
    f64 = np.float64
    mesh = MeshArrays(np.ascontiguousarray(obj_mesh.vertices, f64), np.ascontiguousarray(obj_mesh.faces),
                      np.ascontiguousarray(obj_mesh.uv, f64), np.ascontiguousarray(obj_mesh.height, f64), bound)
    found = EmbreeHits(np.ascontiguousarray(prim, np.int64), np.ascontiguousarray(bu, f64),
                       np.ascontiguousarray(bv, f64))
    rays = RayArrays(np.ascontiguousarray(origins, f64), np.ascontiguousarray(directions, f64),
                     np.empty(0) if lengths is None else np.ascontiguousarray(lengths, f64))
    with parallel_region(threads):
        rebuild(mesh, take, rows, found, rays, object_record(obj), int(obj_mesh.object_id), hit_arrays(hits),
                out_reach)
