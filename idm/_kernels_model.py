"""numba records and kernels of the shared scene model, used by every engine's kernels
(the IDM engine's ``idm._kernels_render`` and the reference mesh's rebuild alike).

``ObjectRecord`` is one scene object as the kernels read it: the packed surface (``kind``,
``sp``: ``idm.surfaces._kernels.pack_surface`` with zero height bounds), the texture
(``heights``, the ``interp`` code, ``periodic``: ``idm.texture._kernels.reconstruct``'s
arguments) and the normal matrix (local -> world, ``idm.scene.Transform.normal_matrix``);
``object_record(obj)`` makes it.  ``HitArrays`` holds the arrays of a ``Hits`` (its fields,
in its order; ``hit_arrays(hits)``), which the kernels fill in place.

``blinn(fr, T_u, T_v)`` is Blinn's perturbed normal at a ``TangentFrame``
(``idm.surfaces._kernels.frame``), the formula of ``Surface.blinn_normal``.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import fields

import numpy as np

from idm._numba_config import kernel
from idm.hits import Hits
from idm.surfaces._kernels import cross, pack_surface
from idm.texture._kernels import INTERP_CODES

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
