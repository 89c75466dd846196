"""numba kernels of ``idm.render`` (private): the hits' fields in one pass, and the bump-mapping
baseline's first hit of rays with the *undisplaced* base quadrics.

``fill_hits`` writes the ``Hits`` fields of the rows that hit, the attributes by the shared
model's ``idm._kernels_model.attributes_at`` (the object comes as an
``idm._kernels_model.ObjectRecord``).

``nearer``: one object's answers merged into the nearest so far (``idm.search.render._nearer``).

``base_hits``:
The base surface is the offset surface at height 0, so the ray's hits are the two
ends of ``idm.surfaces._kernels.sublevel(..., 0)``: the first one enters (h goes from + to -,
sense +1), the second one leaves (sense -1); a hit counts where (u, v) is in the
domain (open cylinder and cone, the plane's edges).  ``sense`` excludes the
originating root of a shadow ray exactly as for the displaced surfaces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from idm._kernels_model import attributes_at
from idm._kernels_transform import unit_map
from idm._numba_config import chunk_rows, dealt_chunks, kernel, parallel_kernel
from idm.surfaces import _kernels as geo


@parallel_kernel
def base_hits(kind, sp, O, D, t_lo, t_hi, sense, out_t, out_u, out_v):
    n = O.shape[0]
    for r in prange(n):
        ox0, oy0, oz0 = O[r, 0], O[r, 1], O[r, 2]
        dx, dy, dz = D[r, 0], D[r, 1], D[r, 2]
        out_t[r] = np.inf
        out_u[r] = np.nan
        out_v[r] = np.nan
        dd = dx * dx + dy * dy + dz * dz
        if not (dd > 0.0):
            continue
        tc, ox, oy, oz = geo.recentre(sp, ox0, oy0, oz0, dx, dy, dz)
        lo, hi = geo.sublevel(kind, sp, ox, oy, oz, dx, dy, dz, 0.0)
        if not (lo <= hi):
            continue
        for k in range(2):
            s = lo if k == 0 else hi
            want = 1 if k == 0 else -1
            if math.isinf(s):
                continue
            if sense[r] != 0 and sense[r] != want:
                continue
            t = tc + s
            if not (t_lo[r] < t < t_hi[r]):
                continue
            u, v, _ = geo.to_uvh(kind, sp, ox + s * dx, oy + s * dy, oz + s * dz)
            if not geo.in_domain(kind, u, v):
                continue
            out_t[r] = t
            out_u[r] = u
            out_v[r] = v
            break


@parallel_kernel
def fill_hits(obj, k, bump, O, D, t, obj_id, uv, graze_cos, graze_bit, workers, out):
    """The ``Hits`` fields of the rows of O, D that hit object ``k`` (``obj_id == k``,
    finite ``t``; ``obj`` its ``ObjectRecord``), in one pass, into ``out`` (the
    ``HitArrays`` of the ``Hits``): position O + t D, the world normals (by the object's
    normal matrix), height T, uv, the object id and (``graze_bit`` != 0) the grazing flag:
    |D / |D| . normal| below ``graze_cos``, summed as numpy's ``norm`` and ``sum`` along a
    row do (``bump``: the geometric normal is the base normal N).  Chunks of ``FILL_CHUNK``
    rows are dealt round-robin to ``workers`` threads
    (``idm._numba_config.interleaved_workers``): the hit rows sit together.  The pass of
    object 0 also gives every row it does not fill the miss values of ``Hits.empty`` (NaN
    geometry, object id -1), so the outputs need no filling beforehand; the later objects'
    passes overwrite their own rows.  (The records are unpacked here, outside the parallel
    loop: the loop reads plain arrays.)"""
    kind, sp, A, interp, periodic, M = obj.kind, obj.sp, obj.heights, obj.interp, obj.periodic, obj.normal_matrix
    out_pos, out_n, out_s, out_T = out.position, out.normal, out.shading_normal, out.height
    out_uv, out_obj, out_flags = out.uv, out.object_id, out.flags
    n = O.shape[0]
    nchunks, nt = dealt_chunks(n, FILL_CHUNK, workers)
    for w in prange(nt):
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, FILL_CHUNK, n)
            for r in range(lo, hi):
                if obj_id[r] != k or not math.isfinite(t[r]):
                    if k == 0:                # the first pass writes every other row's miss values
                        out_pos[r, 0], out_pos[r, 1], out_pos[r, 2] = np.nan, np.nan, np.nan
                        out_n[r, 0], out_n[r, 1], out_n[r, 2] = np.nan, np.nan, np.nan
                        out_s[r, 0], out_s[r, 1], out_s[r, 2] = np.nan, np.nan, np.nan
                        out_T[r] = np.nan
                        out_uv[r, 0], out_uv[r, 1] = np.nan, np.nan
                        out_obj[r] = -1
                    continue
                tr = t[r]
                dx, dy, dz = D[r, 0], D[r, 1], D[r, 2]
                out_pos[r, 0], out_pos[r, 1], out_pos[r, 2] = O[r, 0] + tr * dx, O[r, 1] + tr * dy, O[r, 2] + tr * dz
                u, v = uv[r, 0], uv[r, 1]
                T, gx, gy, gz, bx, by, bz = attributes_at(kind, sp, A, interp, periodic, u, v, bump)
                nx, ny, nz = unit_map(M, gx, gy, gz)
                out_n[r, 0], out_n[r, 1], out_n[r, 2] = nx, ny, nz
                out_s[r, 0], out_s[r, 1], out_s[r, 2] = unit_map(M, bx, by, bz)
                out_T[r] = T
                out_uv[r, 0], out_uv[r, 1] = u, v
                out_obj[r] = k
                if graze_bit != 0:
                    dl = math.sqrt(dx * dx + dy * dy + dz * dz)
                    cg = abs(dx / dl * nx + dy / dl * ny + dz / dl * nz)
                    if cg < graze_cos:
                        out_flags[r] |= graze_bit


FILL_CHUNK = 64


@kernel
def nearer(k, t, u, v, first, best_t, best_obj, uv):
    """Object k's answers (t, u, v per ray; t = inf and u, v NaN on a miss) merged into
    the nearest so far, in place: with ``first`` (nothing yet: best_t, best_obj, uv
    are fresh) every row takes them (-1 and NaN where t is not below inf), else the
    rows where t is nearer than best_t.  One pass, rows on their own."""
    for r in range(t.shape[0]):
        if first:
            found = t[r] < np.inf
            best_t[r] = t[r] if found else np.inf
            best_obj[r] = k if found else -1
            uv[r, 0] = u[r] if found else np.nan
            uv[r, 1] = v[r] if found else np.nan
        elif t[r] < best_t[r]:
            best_t[r] = t[r]
            best_obj[r] = k
            uv[r, 0] = u[r]
            uv[r, 1] = v[r]
