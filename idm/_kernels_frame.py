"""numba kernels of the render driver's per-pixel work (private): camera rays, the
directions toward a point light, the sense of a shadow ray leaving its surface
(``idm.search.render._leaving_sense``) and the shading of ``idm.shading.shade``.

Each kernel does, per row, exactly the IEEE operations of the numpy expressions it
replaces (``idm.scene.Camera.pixel_directions``, ``idm.scene.Light.towards``,
``idm.shading.shade``), in their order, so the results are the same bit for bit:
elementwise + - * / and sqrt are correctly rounded in both, and the one reduction
numpy does there -- the sum over a row of 3 (``np.sum(..., axis=1)``, the squares of
``np.linalg.norm(..., axis=-1)``) -- adds left to right, ``(a0 + a1) + a2`` (checked in
``tests/test_engines.py``).  No fused multiply-add is formed (no fast-math), and every row
is computed on its own, so the thread count never changes a result.  The rows are
dealt to the threads in chunks of ``CHUNK``, round-robin (``workers``:
``idm._numba_config.interleaved_workers``), since the rows that hit sit together.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import prange

from idm._numba_config import chunk_rows, dealt_chunks, kernel, parallel_kernel

CHUNK = 256
POINT_LIGHT = 0
DIRECTIONAL_LIGHT = 1
_MAX_FLOAT = np.finfo(np.float64).max

Lighting = namedtuple("Lighting", "ambient background albedo light_kind light_vec intensity")
Lighting.__doc__ = """The scene's lighting for ``shade_rows``: ambient (float), background (3,), albedo
(objects, 3), and per light its kind (``POINT_LIGHT`` / ``DIRECTIONAL_LIGHT``), vector
(lights, 3: a point light's position, a directional light's unit direction toward it) and
intensity."""


@kernel(inline="always")
def _pixel_direction(x, y, W, H, tan_half, F, R, U):
    """Unit direction through pixel coordinates (x, y) (``Camera.pixel_directions``)."""
    sx = (2 * (x + 0.5) / W - 1) * tan_half * W / H
    sy = (1 - 2 * (y + 0.5) / H) * tan_half
    d0 = F[0] + sx * R[0] + sy * U[0]
    d1 = F[1] + sx * R[1] + sy * U[1]
    d2 = F[2] + sx * R[2] + sy * U[2]
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return d0 / n, d1 / n, d2 / n


@parallel_kernel
def camera_rays(eye, W, H, tan_half, F, R, U, out_O, out_D):
    """The H * W camera rays, row-major from the top-left pixel: origins ``eye``, unit
    directions through the pixel centres (integer + 1/2)."""
    w = int(W)
    for y in prange(int(H)):
        fy = float(y)
        for x in range(w):
            r = y * w + x
            out_O[r, 0], out_O[r, 1], out_O[r, 2] = eye[0], eye[1], eye[2]
            out_D[r, 0], out_D[r, 1], out_D[r, 2] = _pixel_direction(float(x), fy, W, H, tan_half, F, R, U)


@parallel_kernel
def pixel_directions(X, Y, W, H, tan_half, F, R, U, out_D):
    """Unit directions through the pixel coordinates (X[i], Y[i])."""
    for i in prange(X.shape[0]):
        out_D[i, 0], out_D[i, 1], out_D[i, 2] = _pixel_direction(X[i], Y[i], W, H, tan_half, F, R, U)


@kernel(inline="always")
def _towards_point(vx, vy, vz, px, py, pz):
    """(unit direction, distance) from (px, py, pz) to the point light at (vx, vy, vz)."""
    d0, d1, d2 = vx - px, vy - py, vz - pz
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return d0 / dist, d1 / dist, d2 / dist, dist


@parallel_kernel
def towards_point(V, P, workers, out_d, out_dist):
    """``Light.towards`` of a point light at V for the rows of P."""
    vx, vy, vz = V[0], V[1], V[2]
    n = P.shape[0]
    nchunks, nt = dealt_chunks(n, CHUNK, workers)
    for w in prange(nt):
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, CHUNK, n)
            for r in range(lo, hi):
                out_d[r, 0], out_d[r, 1], out_d[r, 2], out_dist[r] = _towards_point(vx, vy, vz, P[r, 0], P[r, 1],
                                                                                    P[r, 2])


@parallel_kernel
def leaving_sense(N, L, workers, out):
    """out[r] = 1 where N[r] . L[r] >= 0, else -1 (NaN: -1)."""
    n = N.shape[0]
    nchunks, nt = dealt_chunks(n, CHUNK, workers)
    for w in prange(nt):
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, CHUNK, n)
            for r in range(lo, hi):
                out[r] = 1 if N[r, 0] * L[r, 0] + N[r, 1] * L[r, 1] + N[r, 2] * L[r, 2] >= 0 else -1


@parallel_kernel
def shade_rows(hit, N, D, P, obj, shadow, lighting, workers, out):
    """``idm.shading.shade`` per row: background where not ``hit``; else, with the shading
    normal N turned toward the viewer (against D), albedo[obj] * (ambient + sum_k
    intensity_k * lambert_k * visible_k), lambert = max(0, n . l) with NaN -> 0 and inf ->
    the largest float (numpy's ``nan_to_num``); l toward a point light at light_vec[k] from
    P, or light_vec[k] itself (a directional light's unit direction toward it); ambient,
    background, albedo and the lights from the ``Lighting`` record (unpacked here, outside
    the parallel loop)."""
    ambient, background, albedo = lighting.ambient, lighting.background, lighting.albedo
    light_kind, light_vec, intensity = lighting.light_kind, lighting.light_vec, lighting.intensity
    n = hit.shape[0]
    nchunks, nt = dealt_chunks(n, CHUNK, workers)
    for w in prange(nt):
        for c in range(w, nchunks, nt):
            lo, hi = chunk_rows(c, CHUNK, n)
            for r in range(lo, hi):
                if not hit[r]:
                    out[r, 0], out[r, 1], out[r, 2] = background[0], background[1], background[2]
                    continue
                nx, ny, nz = N[r, 0], N[r, 1], N[r, 2]
                if nx * D[r, 0] + ny * D[r, 1] + nz * D[r, 2] > 0:
                    nx, ny, nz = -nx, -ny, -nz
                light_sum = ambient
                for k in range(light_kind.shape[0]):
                    if light_kind[k] == POINT_LIGHT:
                        lx, ly, lz, _ = _towards_point(light_vec[k, 0], light_vec[k, 1], light_vec[k, 2],
                                                       P[r, 0], P[r, 1], P[r, 2])
                    else:
                        lx, ly, lz = light_vec[k, 0], light_vec[k, 1], light_vec[k, 2]
                    lam = _maximum0(nx * lx + ny * ly + nz * lz)
                    if lam != lam:
                        lam = 0.0
                    elif lam == np.inf:
                        lam = _MAX_FLOAT
                    light_sum += intensity[k] * lam * (0.0 if shadow[r, k] else 1.0)
                o = obj[r]
                out[r, 0] = albedo[o, 0] * light_sum
                out[r, 1] = albedo[o, 1] * light_sum
                out[r, 2] = albedo[o, 2] * light_sum


@kernel(inline="always")
def _maximum0(x):
    """``np.maximum(0.0, x)``: NaN stays NaN, -0.0 stays -0.0 (as numpy's vector loop gives
    it; the sign of a zero lambert term never reaches the image: it is added to
    ambient + ... >= +0)."""
    if x >= 0.0 or x != x:
        return x
    return 0.0
