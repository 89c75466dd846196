"""Frames for testing the harness itself: the brute-force oracle as an engine, and
deliberately perturbed copies of a frame (to prove a gate catches a regression).

Neither is used by ``idm-harness run`` or ``gate`` unless a test injects them.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from idm.hits import Frame
from idm.shading import shade

from . import brute_force


def brute_force_frame(scene, step=None):
    """Render ``scene`` with the brute-force marcher (slow; keep resolutions tiny).

    Shadow rays start one marching step off the surface (the oracle has no robust
    self-intersection handling), which is good enough for harness tests.
    """
    t0 = time.perf_counter()
    origins, dirs = scene.camera.rays()
    dt = brute_force.default_step(scene) if step is None else step
    hits = brute_force.intersect(scene, origins, dirs, step=dt)
    t1 = time.perf_counter()
    n = len(hits)
    shadow = np.zeros((n, len(scene.lights)), bool)
    h = np.flatnonzero(hits.hit)
    for k, light in enumerate(scene.lights):
        if h.size == 0:
            break
        p = hits.position[h]
        l_dir, dist = light.towards(p)
        # step off along the geometric normal turned towards the light
        n_geo = hits.normal[h]
        side = np.sign(np.sum(n_geo * l_dir, axis=1))[:, None]
        start = p + 2 * dt * side * n_geo
        sh = brute_force.intersect(scene, start, l_dir, t_min=0.0, t_max=dist, step=dt)
        shadow[h, k] = sh.hit
    t2 = time.perf_counter()
    image = shade(scene, hits, dirs, shadow)
    stats = {"timings": {"primary": t1 - t0, "shadow": t2 - t1, "shade": time.perf_counter() - t2},
             "rays": int(n + h.size * len(scene.lights)), "engine": "brute-force"}
    return Frame.from_hits(hits, scene.camera.resolution, shadow, image, stats)


def perturb(frame, *, position=0.0, normal_deg=0.0, drop_silhouette=0, drop_interior=0,
            flip_shadow=0, image=0.0, seed=0):
    """A copy of ``frame`` with errors injected.

    Parameters
    ----------
    position : move every hit point by this world distance along its normal (t changes too)
    normal_deg : tilt every normal (geometric and shading) by this angle
    drop_interior : this many hit pixels, chosen at random, become misses
    flip_shadow : this many (hit pixel, light 0) shadow states are flipped
    image : add this much (linear) to every hit pixel's colour
    seed : for the random choices
    """
    rng = np.random.default_rng(seed)
    f = copy.deepcopy(frame)
    hit = f.hit.copy()
    if position:
        f.position[hit] += position * f.normal[hit]
        f.t[hit] += position
    if normal_deg:
        for name in ("normal", "shading_normal"):
            n = getattr(f, name)
            ax = np.cross(n[hit], [0.0, 0.0, 1.0])
            ax_len = np.linalg.norm(ax, axis=1, keepdims=True)
            ax = np.where(ax_len > 1e-9, ax / np.maximum(ax_len, 1e-300), [1.0, 0.0, 0.0])
            a = np.radians(normal_deg)
            v = n[hit]
            rot = v * np.cos(a) + np.cross(ax, v) * np.sin(a) + ax * np.sum(ax * v, 1, keepdims=True) * (1 - np.cos(a))
            n[hit] = rot / np.linalg.norm(rot, axis=1, keepdims=True)
    ys, xs = np.nonzero(hit)
    if drop_interior and ys.size:
        pick = rng.choice(ys.size, size=min(drop_interior, ys.size), replace=False)
        y, x = ys[pick], xs[pick]
        f.hit[y, x] = False
        f.t[y, x] = np.inf
        f.object_id[y, x] = -1
        for name in ("position", "normal", "shading_normal", "uv", "height"):
            getattr(f, name)[y, x] = np.nan
        f.image[y, x] = 0.0
    if flip_shadow and ys.size and f.shadow.shape[-1]:
        pick = rng.choice(ys.size, size=min(flip_shadow, ys.size), replace=False)
        f.shadow[ys[pick], xs[pick], 0] ^= True
    if image:
        f.image[f.hit] += image
    return f
