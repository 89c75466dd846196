"""Surface attributes at a hit and the shading model (``docs/design.md``, Normals and shading), shared by every engine.

``surface_attributes`` turns (object, u, v) into the contract's normals and
height in world space; ``shade`` applies
albedo * (ambient + sum_L intensity_L * max(0, n . l) * visible_L) (one numba pass,
``idm._kernels_frame``).
Shading is two-sided: the shading normal is turned towards the viewer first, so
the inside of an open cylinder or cone is lit like its outside.
"""

from __future__ import annotations

import numpy as np


def surface_attributes(obj, uv):
    """Geometric normal, Blinn shading normal (both world, unit) and T at local (u, v).

    Parameters
    ----------
    obj : SceneObject
    uv : (n, 2) float array

    Returns
    -------
    normal, shading_normal : (n, 3); height : (n,)
    """
    u, v = uv[:, 0], uv[:, 1]
    T, T_u, T_v = obj.texture.evaluate(u, v)
    n_geo = obj.surface.geometric_normal(u, v, T, T_u, T_v)
    n_blinn = obj.surface.blinn_normal(u, v, T_u, T_v)
    tf = obj.transform
    return tf.normal_to_world(n_geo), tf.normal_to_world(n_blinn), T


def fill_attributes(scene, hits, object_id, uv, rows=None):
    """Fill normal, shading_normal, uv, height and object_id of ``hits`` rows
    (``rows`` boolean or index array, default all) for hits on one or more objects."""
    rows = np.arange(len(hits)) if rows is None else np.flatnonzero(rows) if np.asarray(rows).dtype == bool else rows
    for k, obj in enumerate(scene.objects):
        sel = rows[object_id[rows] == k] if len(rows) else rows
        if len(sel) == 0:
            continue
        n, ns, T = surface_attributes(obj, uv[sel])
        hits.normal[sel] = n
        hits.shading_normal[sel] = ns
        hits.height[sel] = T
        hits.uv[sel] = uv[sel]
        hits.object_id[sel] = k


def shade(scene, hits, directions, shadow, shading_normal=None):
    """Linear RGB per ray.

    Parameters
    ----------
    hits : Hits of the primary rays
    directions : (n, 3) primary ray directions (for two-sided shading)
    shadow : (n, n_lights) bool, True where the light is blocked
    shading_normal : optional (n, 3) override (bump mapping passes its own)

    Per hit row: the shading normal n is turned towards the viewer (negated where
    n . direction > 0); the colour is albedo * (ambient + sum_L intensity_L * max(0, n . l_L)
    * visible_L), l_L the unit direction towards light L (``Light.towards``), a NaN
    lambert term counting 0.  Rows that miss get the background.  One kernel pass
    (``idm._kernels_frame.shade_rows``, the numbers of the numpy expressions of this
    formula bit for bit).
    """
    from ._kernels_frame import DIRECTIONAL_LIGHT, POINT_LIGHT, Lighting, shade_rows
    from ._numba_config import interleaved_workers

    n_rays = len(hits)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)       # noqa: E731
    kinds = np.array([POINT_LIGHT if light.kind == "point" else DIRECTIONAL_LIGHT for light in scene.lights],
                     np.int64)
    vectors = np.array([light.vector if light.kind == "point" else light.direction()
                        for light in scene.lights], np.float64).reshape(-1, 3)
    intensity = np.array([light.intensity for light in scene.lights], np.float64)
    albedo = np.array([o.albedo for o in scene.objects], np.float64).reshape(-1, 3)
    image = np.empty((n_rays, 3))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        shade_rows(np.ascontiguousarray(hits.hit, dtype=np.bool_),
                   f64(hits.shading_normal if shading_normal is None else shading_normal), f64(directions),
                   f64(hits.position), np.ascontiguousarray(hits.object_id, dtype=np.int64),
                   np.ascontiguousarray(shadow, dtype=np.bool_).reshape(n_rays, len(scene.lights)),
                   Lighting(float(scene.ambient), f64(np.broadcast_to(scene.background, (3,))), albedo, kinds,
                            vectors, intensity), interleaved_workers(n_rays), image)
    return image


def srgb_preview(image):
    """Linear RGB (float) to 8-bit sRGB for PNG previews."""
    x = np.clip(np.nan_to_num(np.asarray(image, dtype=np.float64)), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8)
