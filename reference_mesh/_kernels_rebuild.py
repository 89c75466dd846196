"""numba kernel of the reference mesh's float64 rebuild of Embree hits (private).

``rebuild`` does, per hit and in one parallel pass, what ``reference_mesh.trace``
documents (``rebuild.fill_object``): the float64 re-solve of the ray against the
triangle Embree found (``barycentrics``: Moller-Trumbore, weights clipped to the
triangle and renormalised, Embree's own where the determinant vanishes), the hit
point, uv and T interpolated from the vertices, t along the unit direction, the
facet normal oriented to the side of the surface normal N (N itself where the
facet is degenerate), and the Blinn shading normal at the interpolated uv (the
formulas of ``idm.search._kernels_render``), both mapped to world by the object's normal
matrix.  Rays are independent, so results do not depend on the thread count.
"""

from __future__ import annotations

import math

from numba import prange

from idm.search._kernels_render import _cross, _frame, blinn
from idm._kernels_transform import unit_map
from idm._numba_config import parallel_kernel
from idm.texture._kernels import reconstruct

from ._kernels_embree import direction


@parallel_kernel
def rebuild(P, F, UV, HT, src, dst, prim, bu, bv, O, D, L, kind, sp, A, interp, periodic, Mn, bound, object_id,
            out_hit, out_pos, out_t, out_uv, out_h, out_n, out_s, out_id, out_reach):
    """For each i, fill row r = dst[i] of the out_* arrays (the ``Hits`` fields themselves)
    for the hit of ray (O[q], D[q] / L[q]) (L empty: D is unit) on face F[prim[q]], q = src[i].

    P (nv, 3) world vertices, F (nf, 3) faces, UV (nv, 2), HT (nv,) per-vertex uv and
    T; bu, bv Embree's barycentrics; kind, sp the packed surface; A, interp,
    periodic the texture; Mn (3, 3) the normal matrix (local -> world); object_id goes to
    out_id and True to out_hit.  bound (nf,): the faces' certified bounds, or empty; then
    out_reach[r] gets bound / |cos| of the ray against the facet (how far beyond the hit it
    leaves the bound slab; inf for a degenerate facet)."""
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
        px, py, pz = _cross(dx, dy, dz, e2x, e2y, e2z)
        det = e1x * px + e1y * py + e1z * pz
        tx, ty, tz = ox - p0x, oy - p0y, oz - p0z
        qx, qy, qz = _cross(tx, ty, tz, e1x, e1y, e1z)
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
        Nx, Ny, Nz, sux, suy, suz, svx, svy, svz, _, _, _, _, _, _ = _frame(kind, sp, u, v)
        nx, ny, nz = unit_map(Mn, Nx, Ny, Nz)
        bx, by, bz = blinn(Nx, Ny, Nz, sux, suy, suz, svx, svy, svz, T_u, T_v)
        out_s[r, 0], out_s[r, 1], out_s[r, 2] = unit_map(Mn, bx, by, bz)
        fx, fy, fz = _cross(e1x, e1y, e1z, e2x, e2y, e2z)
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
