"""numba kernel of the reference mesh's float64 rebuild of Embree hits (private).

``rebuild`` does, per hit and in one parallel pass, what ``reference_mesh.trace``
documents (``rebuild.fill_object``): the float64 re-solve of the ray against the
triangle Embree found (``barycentrics``: Moller-Trumbore, weights clipped to the
triangle and renormalised, Embree's own where the determinant vanishes), the hit
point, uv and T interpolated from the vertices, t along the unit direction, the
facet normal oriented to the side of the surface normal N (N itself where the
facet is degenerate), and the Blinn shading normal at the interpolated uv (the shared
model's ``idm.surfaces._kernels.frame`` and ``idm._kernels_model.blinn``), both mapped to
world by the object's normal matrix.  ``exact_attributes``: uv, T and both normals at
points of the exact surface (the certified hits).  Rays are independent, so results do not
depend on the thread count.
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import prange

from idm._kernels_model import attributes_at, blinn
from idm._kernels_transform import unit_map
from idm._numba_config import parallel_kernel
from idm.surfaces._kernels import cross, frame, to_uvh
from idm.texture._kernels import reconstruct

from ._kernels_embree import direction

MeshArrays = namedtuple("MeshArrays", "vertices faces uv height bound")
MeshArrays.__doc__ = """One object's mesh for ``rebuild``: (nv, 3) world vertices, (nf, 3) faces, (nv, 2)
uv and (nv,) T per vertex, and (nf,) the faces' certified bounds (or empty)."""
EmbreeHits = namedtuple("EmbreeHits", "prim bu bv")
EmbreeHits.__doc__ = """Embree's answer per ray: the primitive id and the barycentrics (u, v)."""
RayArrays = namedtuple("RayArrays", "origins directions lengths")
RayArrays.__doc__ = """Rays (n, 3) origins and directions, world; lengths (n,) of the directions, or
empty where they are unit (``_kernels_embree.direction``)."""


@parallel_kernel
def rebuild(mesh, src, dst, found, rays, obj, object_id, out, out_reach):
    """For each i, fill row r = dst[i] of ``out`` (the ``HitArrays`` of a ``Hits``: hit,
    position, t, uv, height, normal, shading_normal, object_id) for the hit of ray
    (O[q], D[q] / L[q]) (``rays``, a ``RayArrays``; L empty: D is unit) on face
    F[prim[q]], q = src[i], of ``mesh`` (``MeshArrays``), with ``found`` Embree's answers
    (``EmbreeHits``) and ``obj`` the object's ``idm._kernels_model.ObjectRecord`` (surface,
    texture, normal matrix: local -> world); object_id goes to out.object_id and True to
    out.hit.  Where the mesh has certified bounds (not empty), out_reach[r] gets bound /
    |cos| of the ray against the facet (how far beyond the hit it leaves the bound slab;
    inf for a degenerate facet).  (The records are unpacked here, outside the parallel loop.)"""
    P, F, UV, HT, bound = mesh.vertices, mesh.faces, mesh.uv, mesh.height, mesh.bound
    prim, bu, bv = found.prim, found.bu, found.bv
    O, D, L = rays.origins, rays.directions, rays.lengths
    kind, sp, A, interp, periodic, Mn = obj.kind, obj.sp, obj.heights, obj.interp, obj.periodic, obj.normal_matrix
    out_hit, out_pos, out_t, out_uv, out_h = out.hit, out.position, out.t, out.uv, out.height
    out_n, out_s, out_id = out.normal, out.shading_normal, out.object_id
    for i in prange(src.shape[0]):
        q, r = src[i], dst[i]
        f = prim[q]
        i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
        p0x, p0y, p0z = P[i0, 0], P[i0, 1], P[i0, 2]
        e1x, e1y, e1z = P[i1, 0] - p0x, P[i1, 1] - p0y, P[i1, 2] - p0z
        e2x, e2y, e2z = P[i2, 0] - p0x, P[i2, 1] - p0y, P[i2, 2] - p0z
        ox, oy, oz = O[q, 0], O[q, 1], O[q, 2]
        dx, dy, dz = direction(D, L, q, 0), direction(D, L, q, 1), direction(D, L, q, 2)
        # float64 Moller-Trumbore on the triangle Embree found
        px, py, pz = cross(dx, dy, dz, e2x, e2y, e2z)
        det = e1x * px + e1y * py + e1z * pz
        tx, ty, tz = ox - p0x, oy - p0y, oz - p0z
        qx, qy, qz = cross(tx, ty, tz, e1x, e1y, e1z)
        if det != 0.0 and math.isfinite(det):
            w1 = (tx * px + ty * py + tz * pz) / det
            w2 = (dx * qx + dy * qy + dz * qz) / det
        else:
            w1, w2 = bu[q], bv[q]
        w0 = max(1.0 - w1 - w2, 0.0)
        w1 = max(w1, 0.0)
        w2 = max(w2, 0.0)
        s = w0 + w1 + w2
        w0, w1, w2 = w0 / s, w1 / s, w2 / s
        x = w0 * p0x + w1 * P[i1, 0] + w2 * P[i2, 0]
        y = w0 * p0y + w1 * P[i1, 1] + w2 * P[i2, 1]
        z = w0 * p0z + w1 * P[i1, 2] + w2 * P[i2, 2]
        out_pos[r, 0], out_pos[r, 1], out_pos[r, 2] = x, y, z
        out_t[r] = (x - ox) * dx + (y - oy) * dy + (z - oz) * dz
        u = w0 * UV[i0, 0] + w1 * UV[i1, 0] + w2 * UV[i2, 0]
        v = w0 * UV[i0, 1] + w1 * UV[i1, 1] + w2 * UV[i2, 1]
        out_uv[r, 0], out_uv[r, 1] = u, v
        # (the association numpy's einsum uses for the 3-term sum: results match it bit for bit)
        out_h[r] = (w0 * HT[i0] + w2 * HT[i2]) + w1 * HT[i1]
        # surface frame at (u, v): N for the facet's side, Blinn for shading
        _, T_u, T_v = reconstruct(A, interp, periodic, u, v)
        fr = frame(kind, sp, u, v)
        nx, ny, nz = unit_map(Mn, fr.nx, fr.ny, fr.nz)
        bx, by, bz = blinn(fr, T_u, T_v)
        out_s[r, 0], out_s[r, 1], out_s[r, 2] = unit_map(Mn, bx, by, bz)
        fx, fy, fz = cross(e1x, e1y, e1z, e2x, e2y, e2z)
        # scaled by its largest component before the norm (|facet|^2 of a huge triangle
        # would overflow to inf)
        big = max(abs(fx), abs(fy), abs(fz))
        ok = big > 0.0 and math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)
        if ok:
            fx, fy, fz = fx / big, fy / big, fz / big
            ln = math.sqrt(fx * fx + fy * fy + fz * fz)
            fx, fy, fz = fx / ln, fy / ln, fz / ln
        else:
            fx, fy, fz = nx, ny, nz
        if fx * nx + fy * ny + fz * nz < 0.0:
            fx, fy, fz = -fx, -fy, -fz
        out_n[r, 0], out_n[r, 1], out_n[r, 2] = fx, fy, fz
        out_hit[r] = True
        out_id[r] = object_id
        if bound.shape[0] > 0:
            out_reach[r] = bound[f] / abs(fx * dx + fy * dy + fz * dz) if ok else math.inf


@parallel_kernel
def blank_hits(hit, t, pos, normal, shading, uv, height, object_id, flags, steps, bound, uncertain):
    """Every row a miss, as ``idm.hits.Hits.empty`` makes it, with steps 1 (one Embree query)."""
    nan = math.nan
    for r in prange(hit.shape[0]):
        hit[r] = False
        t[r] = math.inf
        for j in range(3):
            pos[r, j] = nan
            normal[r, j] = nan
            shading[r, j] = nan
        uv[r, 0] = nan
        uv[r, 1] = nan
        height[r] = nan
        object_id[r] = -1
        flags[r] = 0
        steps[r] = 1
        bound[r] = nan
        uncertain[r] = False


@parallel_kernel
def exact_attributes(obj, P, out_uv, out_T, out_n, out_s):
    """At points P (n, 3, local frame) of the exact surface of ``obj`` (an
    ``idm._kernels_model.ObjectRecord``): (u, v) by the surface's inverse map
    (``idm.surfaces._kernels.to_uvh``), T and the geometric and Blinn normals there
    (``idm._kernels_model.attributes_at``), the normals mapped to world by the object's normal
    matrix: what ``idm.shading.surface_attributes`` gives at ``Surface.to_uvh`` of the points."""
    kind, sp, A, interp, periodic, Mn = obj.kind, obj.sp, obj.heights, obj.interp, obj.periodic, obj.normal_matrix
    for r in prange(P.shape[0]):
        u, v, _ = to_uvh(kind, sp, P[r, 0], P[r, 1], P[r, 2])
        T, gx, gy, gz, bx, by, bz = attributes_at(kind, sp, A, interp, periodic, u, v, False)
        out_uv[r, 0], out_uv[r, 1], out_T[r] = u, v, T
        out_n[r, 0], out_n[r, 1], out_n[r, 2] = unit_map(Mn, gx, gy, gz)
        out_s[r, 0], out_s[r, 1], out_s[r, 2] = unit_map(Mn, bx, by, bz)
