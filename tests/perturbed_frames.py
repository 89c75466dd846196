"""Deliberately perturbed copies of a frame, to prove that a comparison or a gate
catches a regression (the tests' own helper)."""

from __future__ import annotations

import copy

import numpy as np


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
