"""numba kernels that cast rays with Embree's ``rtcIntersect1`` / ``rtcOccluded1`` (private).

``reference_mesh.embree`` loads Embree's C library and passes the addresses of these two
functions and of its scene; the kernels fill one ``RTCRayHit`` per ray in a small slot
buffer and call Embree directly from numba's threads, so no per-ray Python, no float32
copies of the rays and no output dictionaries are made.  Each ray is set up exactly as
embreex's ``EmbreeScene.run`` does it (the recentred origin clipped to float32's range
and rounded to float32, the unit direction rounded to float32, tnear = 0, tfar =
``FAR``, mask all ones, time 0, flags 0, the ids invalid), so the hits are Embree's
for the same rays.  Every ray is independent: results do not depend on the thread count
or on which slot traced a ray.

Layout of one ``RTCRayHit`` (Embree 4, ``rtcore_ray.h``), in 32-bit words:
org 0-2, tnear 3, dir 4-6, time 7, tfar 8, mask 9, id 10, flags 11, Ng 12-14, u 15,
v 16, primID 17, geomID 18, instID 19 (instPrimID 20 where built with instance arrays);
16-byte aligned, at most 96 bytes: ``SLOT_WORDS`` = 32 words (128 bytes) a slot.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from llvmlite import ir
from numba import prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from idm._numba_config import kernel, parallel_kernel

SLOT_WORDS = 32
INVALID = np.uint32(0xFFFFFFFF)
FAR = np.float32(1e37)
"""tfar of a nearest-hit ray (embreex's)."""
F32_MAX = 3.4028234663852886e38

EmbreeRays = namedtuple("EmbreeRays", "origins directions lengths centre unit")
EmbreeRays.__doc__ = """Rays (O[r], D[r] / L[r]) (world, (n, 3); L empty: D is unit) and the frame Embree's
scene is built in: world x -> (x - centre) * unit."""
Nearest = namedtuple("Nearest", "geom prim bu bv")
Nearest.__doc__ = """``intersect_rays``' answers per ray: geometry and primitive ids (-1 on a miss) and
Embree's barycentrics (0 on a miss)."""


@intrinsic
def _rtc_call(typingctx, fn, scene, buf, slot):
    """``fn(scene, &buf[slot, 0], NULL)``: Embree's ``rtcIntersect1`` or ``rtcOccluded1`` at
    address ``fn``.  The ray's pointer is taken from ``buf`` itself, so the compiler knows the
    call reads and writes that slot."""
    sig = types.void(fn, scene, buf, slot)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        ary = context.make_array(signature.args[2])(context, builder, args[2])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[2], ary,
                                       [args[3], context.get_constant(types.intp, 0)])
        builder.call(target, [builder.inttoptr(args[1], i8p), builder.bitcast(ptr, i8p),
                              ir.Constant(i8p, None)])
        return context.get_dummy_value()

    return sig, codegen


@kernel
def direction(D, L, r, j):
    """Component j of ray r's unit direction: D[r, j] / L[r] (numpy's ``d / length[:, None]``,
    bit for bit), or D[r, j] itself when L is empty (D is unit already)."""
    return D[r, j] / L[r] if L.shape[0] > 0 else D[r, j]


@kernel
def _set_ray(buf, words, s, rays, r, tfar):
    """Slot ``s`` (``buf`` float32, ``words`` its uint32 view) gets ray r of the ``EmbreeRays``
    in Embree's frame."""
    O, D, L, centre, unit = rays
    for j in range(3):
        x = (O[r, j] - centre[j]) * unit
        buf[s, j] = np.float32(min(max(x, -F32_MAX), F32_MAX))
        buf[s, 4 + j] = np.float32(direction(D, L, r, j))
    buf[s, 3] = 0.0
    buf[s, 7] = 0.0
    buf[s, 8] = tfar
    words[s, 9] = INVALID
    words[s, 10] = 0
    words[s, 11] = 0
    words[s, 17] = INVALID
    words[s, 18] = INVALID
    words[s, 19] = INVALID
    words[s, 20] = INVALID


@kernel
def _intersect_span(fn, scene, buf, s, lo, hi, rays, out):
    # the uint32 view is made here, from the one buffer: two array arguments of a parallel
    # loop are taken not to alias, and the view must be seen to share the call's memory
    words = buf.view(np.uint32)
    geom, prim, bu, bv = out
    for r in range(lo, hi):
        _set_ray(buf, words, s, rays, r, FAR)
        _rtc_call(fn, scene, buf, s)
        g = words[s, 18]
        if g == INVALID:
            geom[r], prim[r], bu[r], bv[r] = -1, -1, 0.0, 0.0
        else:
            geom[r], prim[r], bu[r], bv[r] = g, words[s, 17], buf[s, 15], buf[s, 16]


@kernel
def _occluded_span(fn, scene, buf, s, lo, hi, rays, far, blocked):
    words = buf.view(np.uint32)
    unit = rays.unit
    for r in range(lo, hi):
        _set_ray(buf, words, s, rays, r, np.float32(far[r] * unit))
        _rtc_call(fn, scene, buf, s)
        blocked[r] = buf[s, 8] < 0.0          # Embree 4 marks an occluded ray with tfar = -inf


@parallel_kernel
def intersect_rays(fn, scene, buf, rays, out):
    """Nearest hit of the ``EmbreeRays`` on the scene, into the ``Nearest`` arrays ``out``:
    geom, prim (-1 on a miss) and Embree's barycentrics bu, bv (0 on a miss).  ``buf``:
    (slots, SLOT_WORDS) float32, 16-byte aligned; slot s traces the s-th of ``slots`` equal
    spans of the rays."""
    n = rays.origins.shape[0]
    slots = buf.shape[0]
    for s in prange(slots):
        _intersect_span(fn, scene, buf, s, s * n // slots, (s + 1) * n // slots, rays, out)


@parallel_kernel
def occluded_rays(fn, scene, buf, rays, far, blocked):
    """Whether anything lies on each ray between 0 and far[r] (world units); as ``intersect_rays``."""
    n = rays.origins.shape[0]
    slots = buf.shape[0]
    for s in prange(slots):
        _occluded_span(fn, scene, buf, s, s * n // slots, (s + 1) * n // slots, rays, far, blocked)


@parallel_kernel
def ray_lengths(O, D, L, finite):
    """L[r] = |D[r]| (numpy's ``np.linalg.norm(D, axis=1)``, bit for bit: the squares summed in
    order, then the square root); finite[r]: all six coordinates of ray r are finite."""
    for r in prange(O.shape[0]):
        x, y, z = D[r, 0], D[r, 1], D[r, 2]
        L[r] = math.sqrt((x * x + y * y) + z * z)
        finite[r] = (math.isfinite(O[r, 0]) and math.isfinite(O[r, 1]) and math.isfinite(O[r, 2])
                     and math.isfinite(x) and math.isfinite(y) and math.isfinite(z))
