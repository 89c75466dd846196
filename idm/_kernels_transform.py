"""numba kernels of ``idm.scene.Transform`` (private): affine maps of point rows.

``numpy``'s ``(n, 3) @ (3, 3)`` goes through the threaded BLAS, which on a loaded
machine spends far longer synchronising its threads than multiplying; these loops
do the same arithmetic per row in one pass without temporaries.  Each dot product is
the fused multiply-add chain ``fma(a2, b2, fma(a1, b1, a0 b0))`` -- the sequence the
BLAS dgemm kernel performs on FMA hardware, so the results equal numpy's matmul bit
for bit there (and every ray's local frame stays what it was) -- in a fixed order,
so they do not depend on the thread count.  An explicit fused operation is one
correctly rounded IEEE operation, not fast-math.
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import prange, types
from numba.extending import intrinsic

from idm._numba_config import kernel, parallel_kernel


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@kernel(inline="always")
def dot3(a0, a1, a2, b0, b1, b2):
    """a . b as the BLAS kernel forms it: fma(a2, b2, fma(a1, b1, a0 * b0))."""
    return _fma(a2, b2, _fma(a1, b1, a0 * b0))


@parallel_kernel
def affine_rows(X, M, t, out):
    """out[i] = M @ (X[i] - t) for (n, 3) X and out, (3, 3) M, (3,) t."""
    t0, t1, t2 = t[0], t[1], t[2]
    for i in prange(X.shape[0]):
        x0, x1, x2 = X[i, 0] - t0, X[i, 1] - t1, X[i, 2] - t2
        for j in range(3):
            out[i, j] = dot3(x0, x1, x2, M[j, 0], M[j, 1], M[j, 2])


@kernel(inline="always")
def unit_map(M, x0, x1, x2):
    """M @ x / |M @ x| (a zero vector gives NaN as numpy would)."""
    y0 = dot3(x0, x1, x2, M[0, 0], M[0, 1], M[0, 2])
    y1 = dot3(x0, x1, x2, M[1, 0], M[1, 1], M[1, 2])
    y2 = dot3(x0, x1, x2, M[2, 0], M[2, 1], M[2, 2])
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    return y0 / n, y1 / n, y2 / n


@parallel_kernel
def linear_rows_unit(X, M, out):
    """out[i] = M @ X[i] / |M @ X[i]| (normals)."""
    for i in prange(X.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = unit_map(M, X[i, 0], X[i, 1], X[i, 2])
