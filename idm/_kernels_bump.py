"""numba kernel of the bump-mapping baseline: first hit of rays with the *undisplaced*
base quadrics (private; see ``idm.render``).

The base surface is the offset surface at height 0, so the ray's hits are the two
ends of ``_geometry.sublevel(..., 0)``: the first one enters (h goes from + to -,
sense +1), the second one leaves (sense -1); a hit counts where (u, v) is in the
domain (open cylinder and cone, the plane's edges).  ``sense`` excludes the
originating root of a shadow ray exactly as for the displaced surfaces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from idm._numba_config import parallel_kernel
from idm.search import _geometry as geo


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
