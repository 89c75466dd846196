"""Mesh density from a dicing rate in pixels (``docs/reference-mesh.md``).

``dicing_rate = r`` asks that no mesh edge seen by the camera project to more
than ``r`` pixels (Cycles and RenderMan default to 1 px micropolygons).  Here the
rate picks, per object, the uniform subdivision count k of ``grid`` that meets
it everywhere the camera sees the object: for each sample point of the
displaced surface inside the view frustum, the texel's edge vectors
``P_u / W`` and ``P_v / H`` (world, through the object's transform) are
projected across the view ray and divided by the pixel footprint at that
depth, ``2 tan(fov_y / 2) z / H_px``; k is the largest of those lengths over r,
rounded up.  One k per object keeps each mesh a tensor grid, crack-free by
construction; the price is that the whole object gets the density of its most
demanding visible part.  (Culling what neither the camera nor the shadows can
reach, and varying the density inside an object with crack-free transitions,
are left to a later change; ``tessellate`` already takes explicit grid lines
for that.)
"""

from __future__ import annotations

import math

import numpy as np

MAX_SUBDIVISIONS = 16
"""Upper limit on k chosen by a dicing rate (k = 16 on an 800 x 400 texture is ~164 M triangles)."""

SAMPLES_PER_AXIS = (1024, 512)
"""Most sample lines (u, v) used to measure projected texel lengths.  Up to that size the
lines are the half-texel lattice: the sample centres and the texel edges between them.
For the bilinear reconstruction that lattice holds the maxima of |T_u| (on rows through
sample centres) and |T_v| (on columns through them), so the measured lengths are exact
there; past the cap the lattice is subsampled and a narrow steep feature can be missed."""


def _lines(n, cap):
    m = min(2 * n, cap)
    return np.linspace(0.0, 1.0, m + 1)


def check_dicing_rate(dicing_rate):
    if isinstance(dicing_rate, bool) or not isinstance(dicing_rate, (int, float)) \
            or not math.isfinite(dicing_rate) or dicing_rate <= 0:
        raise ValueError(f"dicing_rate: expected a positive number of pixels, got {dicing_rate!r}")
    return float(dicing_rate)


def projected_texel_pixels(scene, obj):
    """Largest projected length (pixels) of one texel edge of ``obj`` over its visible samples.

    Returns 0.0 when no sample of the object lies inside the camera's view frustum.
    """
    cam = scene.camera
    Wpx, Hpx = cam.resolution
    H, W = obj.texture.shape
    u, v = np.meshgrid(_lines(W, SAMPLES_PER_AXIS[0]), _lines(H, SAMPLES_PER_AXIS[1]))
    u, v = u.ravel(), v.ravel()
    T, T_u, T_v = obj.texture.evaluate(u, v)
    s = obj.surface
    N = s.N(u, v)
    P = s.S(u, v) + T[:, None] * N
    P_u = s.S_u(u, v) + T_u[:, None] * N + T[:, None] * s.N_u(u, v)
    P_v = s.S_v(u, v) + T_v[:, None] * N + T[:, None] * s.N_v(u, v)
    tf = obj.transform
    X = tf.to_world(P)
    edges = (tf.vector_to_world(P_u) / W, tf.vector_to_world(P_v) / H)
    rel = X - cam.eye
    z = rel @ cam.forward
    tan_half = math.tan(math.radians(cam.fov_y_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = (rel @ cam.right) / z
        sy = (rel @ cam.true_up) / z
    # inside the frustum, with one texel of margin so edge texels count
    aspect = Wpx / Hpx
    visible = (z > 0) & (np.abs(sx) <= tan_half * aspect * 1.05) & (np.abs(sy) <= tan_half * 1.05)
    if not np.any(visible):
        return 0.0
    ray = rel[visible] / np.linalg.norm(rel[visible], axis=1, keepdims=True)
    footprint = 2.0 * tan_half * z[visible] / Hpx          # world length of one pixel at depth z
    longest = 0.0
    for e in edges:
        e = e[visible]
        across = e - np.sum(e * ray, axis=1, keepdims=True) * ray
        longest = max(longest, float(np.max(np.linalg.norm(across, axis=1) / footprint)))
    return longest


def subdivisions_for_rate(scene, dicing_rate, max_subdivisions=MAX_SUBDIVISIONS):
    """Per-object k meeting ``dicing_rate`` pixels per edge, and whether any k hit the cap.

    Returns
    -------
    ks : list of int, one per scene object (1 for objects the camera cannot see)
    texel_pixels : list of float, the measured largest projected texel length per object
    clamped : bool
    """
    rate = check_dicing_rate(dicing_rate)
    ks, lengths, clamped = [], [], False
    for obj in scene.objects:
        px = projected_texel_pixels(scene, obj)
        k = max(1, math.ceil(px / rate))
        if k > max_subdivisions:
            k, clamped = max_subdivisions, True
        ks.append(int(k))
        lengths.append(px)
    return ks, lengths, clamped
