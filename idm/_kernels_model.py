"""numba records and kernels of the shared scene model, used by every engine's kernels
(the IDM engine's ``idm._kernels_render`` and the reference mesh's rebuild alike).

``ObjectRecord`` is one scene object as the kernels read it: the packed surface (``kind``,
``sp``: ``idm.surfaces._kernels.pack_surface`` with zero height bounds), the texture
(``heights``, the ``interp`` code, ``periodic``: ``idm.texture._kernels.reconstruct``'s
arguments) and the normal matrix (local -> world, ``idm.scene.Transform.normal_matrix``);
``object_record(obj)`` makes it.  ``HitArrays`` holds the arrays of a ``Hits`` (its fields,
in its order; ``hit_arrays(hits)``), which the kernels fill in place.

``blinn(fr, T_u, T_v)`` is Blinn's perturbed normal at a ``TangentFrame``
(``idm.surfaces._kernels.frame``), the formula of ``Surface.blinn_normal``;
``attributes_at`` (and ``hit_attributes``, over arrays) the contract's T, geometric and Blinn
normals at (u, v), the formulas of ``Surface.geometric_normal`` and ``Surface.blinn_normal``
(tested to agree).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import fields

import numpy as np

from numba import prange

from idm._numba_config import kernel, parallel_kernel
from idm.hits import Hits
from idm.surfaces._kernels import cross, frame, pack_surface
from idm.texture._kernels import INTERP_CODES, reconstruct

ObjectRecord = namedtuple("ObjectRecord", "kind sp heights interp periodic normal_matrix")
ObjectRecord.__doc__ = """One scene object for the kernels (``object_record``)."""
HitArrays = namedtuple("HitArrays", [f.name for f in fields(Hits)])
HitArrays.__doc__ = """The arrays of a ``Hits``, by field name (``hit_arrays``)."""


def object_record(obj):
    """The ``ObjectRecord`` of a scene object (``idm.scene.SceneObject``)."""
    kind, sp = pack_surface(obj.surface, 0.0, 0.0)
    tex = obj.texture
    return ObjectRecord(kind, sp, np.ascontiguousarray(tex.heights, np.float64), INTERP_CODES[tex.interpolation],
                        bool(tex.periodic_u), np.ascontiguousarray(obj.transform.normal_matrix, np.float64))


def hit_arrays(hits):
    """The ``HitArrays`` of a ``Hits`` (its own arrays, not copies)."""
    return HitArrays(*(getattr(hits, f.name) for f in fields(Hits)))


@kernel(inline="always")
def blinn(fr, T_u, T_v):
    """Unit Blinn normal |S_u x S_v| N + T_u (N x S_v) - T_v (N x S_u) at the ``TangentFrame``
    ``fr`` (N where it vanishes)."""
    Nx, Ny, Nz = fr.nx, fr.ny, fr.nz
    cx, cy, cz = cross(fr.sux, fr.suy, fr.suz, fr.svx, fr.svy, fr.svz)
    nl = math.sqrt(cx * cx + cy * cy + cz * cz)
    ax, ay, az = cross(Nx, Ny, Nz, fr.svx, fr.svy, fr.svz)
    bx, by, bz = cross(Nx, Ny, Nz, fr.sux, fr.suy, fr.suz)
    bnx = nl * Nx + T_u * ax - T_v * bx
    bny = nl * Ny + T_u * ay - T_v * by
    bnz = nl * Nz + T_u * az - T_v * bz
    ln = math.sqrt(bnx * bnx + bny * bny + bnz * bnz)
    if ln > 0.0 and math.isfinite(ln):
        return bnx / ln, bny / ln, bnz / ln
    return Nx, Ny, Nz


@kernel(inline="always")
def attributes_at(kind, sp, A, interp, periodic, u, v, bump):
    """(T, geometric normal (3), Blinn normal (3)) at (u, v) in the local frame: the formulas of
    ``Surface.geometric_normal`` (normalize(P_u x P_v) of P = S + T N, the limit N where it
    vanishes, turned to the side of N) and ``Surface.blinn_normal`` (``bump``: the geometric
    normal is the base normal N)."""
    T, T_u, T_v = reconstruct(A, interp, periodic, u, v)
    fr = frame(kind, sp, u, v)
    Nx, Ny, Nz, sux, suy, suz, svx, svy, svz, nux, nuy, nuz, nvx, nvy, nvz = fr
    if bump:
        gx, gy, gz = Nx, Ny, Nz
    else:
        pux, puy, puz = sux + T_u * Nx + T * nux, suy + T_u * Ny + T * nuy, suz + T_u * Nz + T * nuz
        pvx, pvy, pvz = svx + T_v * Nx + T * nvx, svy + T_v * Ny + T * nvy, svz + T_v * Nz + T * nvz
        gx, gy, gz = cross(pux, puy, puz, pvx, pvy, pvz)
        ln = math.sqrt(gx * gx + gy * gy + gz * gz)
        if ln > 0.0 and math.isfinite(ln):
            gx, gy, gz = gx / ln, gy / ln, gz / ln
        else:
            gx, gy, gz = Nx, Ny, Nz
        if gx * Nx + gy * Ny + gz * Nz < 0.0:
            gx, gy, gz = -gx, -gy, -gz
    bx, by, bz = blinn(fr, T_u, T_v)
    return T, gx, gy, gz, bx, by, bz


@parallel_kernel
def hit_attributes(obj, U, V, bump, out_T, out_n, out_s):
    """T, geometric normal (``bump``: the base normal N) and Blinn normal at (U, V), local frame,
    of the ``ObjectRecord`` obj (``attributes_at`` per row)."""
    kind, sp, A, interp, periodic = obj.kind, obj.sp, obj.heights, obj.interp, obj.periodic
    n = U.shape[0]
    for r in prange(n):
        T, gx, gy, gz, bx, by, bz = attributes_at(kind, sp, A, interp, periodic, U[r], V[r], bump)
        out_T[r] = T
        out_n[r, 0], out_n[r, 1], out_n[r, 2] = gx, gy, gz
        out_s[r, 0], out_s[r, 1], out_s[r, 2] = bx, by, bz
