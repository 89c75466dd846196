"""numba kernels of ``idm.scene.Transform`` (private): affine maps of point rows.

``numpy``'s ``(n, 3) @ (3, 3)`` goes through the threaded BLAS, which on a loaded
machine spends far longer synchronising its threads than multiplying; these loops
do the 9 products and 6 sums per row in a fixed order (so results do not depend on
the thread count) in one pass without temporaries.
"""

from __future__ import annotations

import math

from numba import prange

from idm._numba_config import kernel, parallel_kernel


@parallel_kernel
def affine_rows(X, M, t, out):
    """out[i] = M @ (X[i] - t) for (n, 3) X and out, (3, 3) M, (3,) t."""
    t0, t1, t2 = t[0], t[1], t[2]
    for i in prange(X.shape[0]):
        x0, x1, x2 = X[i, 0] - t0, X[i, 1] - t1, X[i, 2] - t2
        for j in range(3):
            out[i, j] = x0 * M[j, 0] + x1 * M[j, 1] + x2 * M[j, 2]


@kernel(inline="always")
def unit_map(M, x0, x1, x2):
    """M @ x / |M @ x| (a zero vector gives NaN as numpy would)."""
    y0 = x0 * M[0, 0] + x1 * M[0, 1] + x2 * M[0, 2]
    y1 = x0 * M[1, 0] + x1 * M[1, 1] + x2 * M[1, 2]
    y2 = x0 * M[2, 0] + x1 * M[2, 1] + x2 * M[2, 2]
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    return y0 / n, y1 / n, y2 / n


@parallel_kernel
def linear_rows_unit(X, M, out):
    """out[i] = M @ X[i] / |M @ X[i]| (normals)."""
    for i in prange(X.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = unit_map(M, X[i, 0], X[i, 1], X[i, 2])
