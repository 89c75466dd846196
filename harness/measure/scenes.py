"""The one scene and ray factory of the measurements and the tests.

Single-object scenes with seeded noise textures on each surface (``noise_scene``,
a dict for ``idm.load_scene``), and ray sets over them: ``random_rays`` (from
outside toward random points of the object's ball), ``hard_rays`` (poles, through
and along the axis, the seam, tangent to the bounds, grazing, from inside the
shell, from 1e4 scales away) and ``interior_rays`` (well inside the silhouette).
"""

from __future__ import annotations

import math

import numpy as np

SURFACE_PARAMS = {
    "sphere": {"radius": 1.0},
    "cylinder": {"radius": 0.8, "z_min": -1.0, "z_max": 1.0},
    "cone": {"half_angle_deg": 30.0, "z_min": 0.4, "z_max": 1.8},
    "plane": {"size": [2.0, 2.0]},
}
TEXTURE = {
    "sphere": ([32, 16], 0.25, -0.1),
    "cylinder": ([32, 16], 0.25, -0.1),
    "cone": ([32, 16], 0.15, 0.0),
    "plane": ([24, 24], 0.3, 0.0),
}

HARD_KINDS = ("pole", "through-axis", "along-axis", "seam", "tangent-outer", "tangent-inner",
              "grazing", "inside-shell", "far")


def noise_scene(surface, interpolation="bilinear", seed=1, transformed=False, smooth=1, texture_scale=None,
                size=None, offset=None):
    """A one-object scene dict: ``surface`` with a seeded noise displacement.

    The texture's size, scale and offset default to ``TEXTURE[surface]``;
    ``transformed`` adds a rotation, translation and non-uniform scale.
    """
    size0, scale0, offset0 = TEXTURE[surface]
    obj = {"surface": surface, **SURFACE_PARAMS[surface],
           "displacement": {"texture": "noise",
                            "params": {"size": list(size0 if size is None else size), "seed": seed,
                                       "smooth": smooth},
                            "scale": scale0 if texture_scale is None else texture_scale,
                            "offset": offset0 if offset is None else offset,
                            "interpolation": interpolation}}
    if transformed:
        obj.update({"translate": [0.3, -0.2, 0.5], "rotate_deg": [20.0, -35.0, 50.0], "scale": [1.3, 0.8, 1.1]})
    return {"name": f"{surface}-{interpolation}", "camera": {"eye": [0.0, -4.0, 1.0], "look_at": [0.0, 0.0, 0.0],
                                                          "up": [0.0, 0.0, 1.0], "resolution": [8, 8]},
            "objects": [obj], "lights": [{"kind": "point", "position": [3.0, -2.0, 4.0]}]}


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _random_dirs(rng, n):
    return _unit(rng.normal(size=(n, 3)))


def random_rays(scene, n, rng):
    """Rays from a sphere of 3 ball radii around each object toward random points of its ball."""
    obj = scene.objects[0]
    c, r = obj.world_bounding_ball()
    o = c + 3 * r * _random_dirs(rng, n)
    target = c + r * _random_dirs(rng, n) * rng.random((n, 1)) ** (1 / 3)
    return o, _unit(target - o)


def _local_to_world(obj, o, d):
    tf = obj.transform
    return tf.to_world(o), _unit(tf.vector_to_world(d))


def hard_rays(scene, n, rng):
    """dict kind -> (origins, unit directions) in world space, n rays per kind."""
    obj = scene.objects[0]
    s = obj.surface
    t_lo, t_hi = obj.height_bounds
    name = s.name
    out = {}
    c, r = s.bounding_ball(t_lo, t_hi)
    u = rng.random(n)
    v = rng.random(n)
    if name != "plane":
        # a point on the axis inside / near the shell, lines through it
        if name == "sphere":
            zr = s.radius + t_lo + (t_hi - t_lo + 0.05) * rng.random(n)
            z = np.where(rng.random(n) < 0.5, -zr, zr)
        else:
            z = s.z_min + (s.z_max - s.z_min) * rng.random(n)
        p = np.stack([np.zeros(n), np.zeros(n), z], axis=1)
        d = _random_dirs(rng, n)
        if name == "sphere":
            out["pole"] = _local_to_world(obj, p - 2.5 * r * d, d)
        zz = c[2] + (rng.random(n) - 0.5) * 2 * r
        p2 = np.stack([np.zeros(n), np.zeros(n), zz], axis=1)
        d2 = _random_dirs(rng, n)
        out["through-axis"] = _local_to_world(obj, p2 - 2.5 * r * d2, d2)
        # along the axis: parallel to z at radii 0, tiny, and inside the shell
        if name == "sphere":
            rad = np.concatenate([np.zeros(n // 4), 1e-9 * rng.random(n // 4),
                                  (s.radius + t_hi) * rng.random(n - 2 * (n // 4))])
        elif name == "cylinder":
            rad = s.radius + t_lo + (t_hi - t_lo) * rng.random(n)
        else:
            rad = (s.z_min + (s.z_max - s.z_min) * rng.random(n)) * math.tan(s.alpha) + t_hi * rng.random(n)
        phi = 2 * np.pi * rng.random(n)
        sgn = np.where(rng.random(n) < 0.5, -1.0, 1.0)
        o3 = np.stack([rad * np.cos(phi), rad * np.sin(phi), c[2] - sgn * 2.5 * r], axis=1)
        d3 = np.stack([np.zeros(n), np.zeros(n), sgn], axis=1)
        if name == "cone":
            # the cone's analogue: along a generator (u constant), at a height inside the shell
            uu, vv = phi / (2 * np.pi), rng.random(n)
            hh = t_lo + (t_hi - t_lo) * rng.random(n)
            d3 = _unit(s.S_v(uu, vv)) * sgn[:, None]
            o3 = s.displaced(uu, vv, hh) - 2.5 * r * d3
        out["along-axis"] = _local_to_world(obj, o3, d3)
        # in the seam's half-plane (y = 0, x > 0) and across it
        half = n // 2
        o4 = np.stack([(0.2 + 2 * rng.random(half)) * r, np.zeros(half), c[2] + (rng.random(half) - 0.5) * 4 * r], 1)
        tgt = np.stack([rng.random(half) * r, np.zeros(half), c[2] + (rng.random(half) - 0.5) * r], 1)
        d4 = _unit(tgt - o4)
        pts = s.displaced(np.zeros(n - half) + 1e-12 * rng.random(n - half), rng.random(n - half),
                          np.zeros(n - half))
        d5 = _unit(np.stack([rng.normal(size=n - half) * 0.2, np.ones(n - half) * np.where(
            rng.random(n - half) < 0.5, -1, 1), rng.normal(size=n - half) * 0.5], 1))
        o5 = pts - 2.5 * r * d5
        out["seam"] = _local_to_world(obj, np.vstack([o4, o5]), np.vstack([d4, d5]))
    else:
        # plane: rays in (or almost in) the plane z = const, across the edges and corners
        z = t_lo + (t_hi - t_lo) * rng.random(n)
        phi = 2 * np.pi * rng.random(n)
        d = np.stack([np.cos(phi), np.sin(phi), 1e-3 * rng.normal(size=n)], 1)
        d = _unit(d)
        p = np.stack([(rng.random(n) - 0.5) * s.size[0], (rng.random(n) - 0.5) * s.size[1], z], 1)
        out["along-axis"] = _local_to_world(obj, p - 3 * r * d, d)
        edge = np.stack([np.where(rng.random(n) < 0.5, -0.5, 0.5) * s.size[0],
                         (rng.random(n) - 0.5) * s.size[1], z], 1)
        d2 = _random_dirs(rng, n)
        out["seam"] = _local_to_world(obj, edge - 2.5 * r * d2, d2)
    # tangent to the outer / inner offset surfaces and grazing the displaced surface
    for kind, h in (("tangent-outer", t_hi), ("tangent-inner", t_lo)):
        p = s.displaced(u, v, np.full(n, h))
        nrm = s.N(u, v)
        d = _unit(np.cross(nrm, _random_dirs(rng, n)))
        out[kind] = _local_to_world(obj, p - 2.5 * r * d, d)
    # nearly tangent to the displaced surface: offset from an exact tangent line by
    # a log-uniform 1e-8 .. 1e-3 of the scale, to either side
    T, T_u, T_v = obj.texture.evaluate(u, v)
    p = s.displaced(u, v, T)
    ng = s.geometric_normal(u, v, T, T_u, T_v)
    d = _unit(np.cross(ng, _random_dirs(rng, n)))
    off = 10.0 ** rng.uniform(-8, -3, n) * np.where(rng.random(n) < 0.5, -1, 1) * s.length_scale()
    out["grazing"] = _local_to_world(obj, p + off[:, None] * ng - 2.5 * r * d, d)
    # from inside the shell
    hh = t_lo + (t_hi - t_lo) * rng.random(n)
    p = s.displaced(u, v, hh)
    out["inside-shell"] = _local_to_world(obj, p, _random_dirs(rng, n))
    # from 1e4 scales away
    cw, rw = obj.world_bounding_ball()
    o = cw + 1e4 * scene.length_scale() * _random_dirs(rng, n)
    tgt = cw + rw * _random_dirs(rng, n) * rng.random((n, 1)) ** (1 / 3)
    out["far"] = (o, _unit(tgt - o))
    return out


def interior_rays(surface, n, seed=0):
    """(origins, unit directions) aimed well inside the silhouette of the objects of ``noise_scene`` (untransformed).

    Sphere: from radius 4 toward points within 0.4 of the centre; cylinder and cone: from
    4 off the axis toward points within 0.2 of it, away from the open ends; plane: from
    3 above toward points of its inner part.
    """
    rng = np.random.default_rng(seed)
    if surface == "sphere":
        o = rng.normal(size=(n, 3))
        o *= 4.0 / np.linalg.norm(o, axis=1, keepdims=True)
        target = rng.uniform(-0.4, 0.4, (n, 3))
    elif surface in ("cylinder", "cone"):
        a = rng.uniform(0.0, 2 * np.pi, n)
        z = rng.uniform(-0.6, 0.6, n) if surface == "cylinder" else rng.uniform(0.7, 1.5, n)
        o = np.stack([4 * np.cos(a), 4 * np.sin(a), z], axis=1)
        target = np.stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n),
                           z + rng.uniform(-0.1, 0.1, n)], axis=1)
    else:
        xy = rng.uniform(-0.7, 0.7, (n, 2))
        o = np.column_stack([xy, np.full(n, 3.0)])
        target = np.column_stack([xy + rng.uniform(-0.3, 0.3, (n, 2)), np.zeros(n)])
    d = target - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


__all__ = ["HARD_KINDS", "SURFACE_PARAMS", "TEXTURE", "hard_rays", "interior_rays", "noise_scene", "random_rays"]
