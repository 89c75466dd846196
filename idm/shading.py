"""Surface attributes at a hit and the shading model (``docs/design.md``, Normals and shading), shared by every engine.

``surface_attributes`` turns (object, u, v) into the contract's normals and
height in world space; ``shade`` applies
albedo * (ambient + sum_L intensity_L * max(0, n . l) * visible_L).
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
    """
    n_rays = len(hits)
    image = np.broadcast_to(scene.background, (n_rays, 3)).astype(np.float64).copy()
    h = hits.hit
    if not np.any(h):
        return image
    n = (hits.shading_normal if shading_normal is None else shading_normal)[h]
    facing = np.sum(n * directions[h], axis=1) > 0
    n = np.where(facing[:, None], -n, n)
    p = hits.position[h]
    light_sum = np.full(len(p), scene.ambient)
    for k, light in enumerate(scene.lights):
        l_dir, _ = light.towards(p)
        lambert = np.maximum(0.0, np.sum(n * l_dir, axis=1))
        lambert = np.nan_to_num(lambert, nan=0.0)
        light_sum += light.intensity * lambert * (~shadow[h, k])
    albedo = np.stack([o.albedo for o in scene.objects])[hits.object_id[h]]
    image[h] = albedo * light_sum[:, None]
    return image


def srgb_preview(image):
    """Linear RGB (float) to 8-bit sRGB for PNG previews."""
    x = np.clip(np.nan_to_num(np.asarray(image, dtype=np.float64)), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8)
