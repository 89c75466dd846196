"""The hard-case (stability) suite: case definitions and checks, for every IDM method.

Each case is a scene plus a batch of world rays aimed at one difficulty: rays
through the poles, along and through the axis, grazing the equator, on the seam,
tangent to the bounds, silhouettes, origins inside the shell or on the surface,
cameras 1e4 radii away, objects scaled 1e-3 and 1e3, height ranges from 1e-6 to
0.9 R, near-singular transforms, and the open ends of cylinder, cone and plane.

Checks, per case and method (``run_case``):

* **finite** -- no NaN or inf in any output on a hit (t, position, normals, uv,
  height), unit normals; a miss has t = inf and object_id = -1.
* **repeat** -- a second run, and a run on one thread, give bitwise identical
  arrays (``np.array_equal`` with NaN positions equal).
* **oracle** -- hit/miss and t against ``harness.brute_force`` (marched at the case's
  ``bf_step``, a fraction of a texel).  A disagreement is adjudicated by a fine local
  march (``special_cases.verify_crossing``): a hit the oracle missed is accepted if a
  sign change of h - T is there (``oracle_missed``); otherwise it is a ``false`` hit
  (or ``early``); a miss of an oracle hit, or a hit behind it, is a ``miss``/``late``.
  Hits within ``APPROX_TEXELS`` of the oracle's t but beyond the tolerance are
  ``approx`` (the paper's chord in the final texel); ``agree`` within the tolerance.

Failures of a method are counted as: not finite, not repeatable, or any of
miss / false / early / late, or approx beyond ``dt_tol`` (which is the method's
stated accuracy).  ``idm-harness stress`` exits 1 when a method named in
``--fail-on`` (default ``minmax``) fails a check; the paper method's failures are
expected and reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

import idm
from idm import hits as H
from idm.search import METHODS

from . import brute_force
from .special_cases import classify, texel_length, verify_crossing

APPROX_TEXELS = 0.5      # |dt| up to this many texels with a true crossing near: "approx"
DT_TOL_REL = 1e-6        # agreement tolerance on t, relative to the scene's length scale


# --------------------------------------------------------------------------- scenes

def sphere_scene(texture="noise", params=None, scale=0.2, offset=0.0, interpolation="midpoint4", radius=1.0,
                 transform=None, camera=None, tiles=(1, 1), name="stress-sphere"):
    """A one-sphere scene dict (no lights: the suite casts rays itself)."""
    params = dict(params if params is not None else {"size": [32, 16], "seed": 3, "smooth": 1})
    obj = {"surface": "sphere", "radius": radius,
           "displacement": {"texture": texture, "params": params, "scale": scale, "offset": offset,
                            "interpolation": interpolation, "tiles": list(tiles)}}
    obj.update(transform or {})
    return {"name": name, "camera": camera or {"eye": [0.0, 0.3, 4.0], "look_at": [0.0, 0.0, 0.0],
                                                 "resolution": [16, 16]},
            "objects": [obj]}


def spike_sphere(**kw):
    """The paper's Figures 2 and 6: a sphere tiled with single-sample spikes."""
    return sphere_scene(texture="spike", params={"size": [8, 8], "height": 1.0}, scale=0.25,
                        tiles=(16, 8), interpolation=kw.pop("interpolation", "bilinear"), **kw)


def surface_scene(surface, **extra):
    objs = {
        "cylinder": {"surface": "cylinder", "radius": 0.8, "z_min": -1.0, "z_max": 1.0,
                     "displacement": {"texture": "noise", "params": {"size": [24, 16], "seed": 4, "smooth": 1},
                                      "scale": 0.15, "interpolation": "midpoint4"}},
        "cone": {"surface": "cone", "half_angle_deg": 30.0, "z_min": 0.4, "z_max": 1.8,
                 "displacement": {"texture": "noise", "params": {"size": [24, 12], "seed": 5, "smooth": 1},
                                  "scale": 0.15, "interpolation": "midpoint4"}},
        "plane": {"surface": "plane", "size": [3.0, 3.0],
                  "displacement": {"texture": "noise", "params": {"size": [24, 24], "seed": 7, "smooth": 2},
                                   "scale": 0.3, "interpolation": "bilinear"}},
    }
    obj = dict(objs[surface])
    obj.update(extra)
    return {"name": f"stress-{surface}", "camera": {"eye": [0.0, -3.0, 2.0], "look_at": [0.0, 0.0, 0.0],
                                                    "up": [0.0, 0.0, 1.0], "resolution": [16, 16]},
            "objects": [obj]}


# --------------------------------------------------------------------------- ray helpers

def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _random_unit(rng, n):
    return _unit(rng.normal(size=(n, 3)))


def _perp(d, rng):
    """A unit vector perpendicular to each row of d."""
    a = rng.normal(size=d.shape)
    a -= np.sum(a * d, axis=1, keepdims=True) * d
    return _unit(a)


def _through(points, rng, dist=4.0, dirs=None):
    """Rays through the given points, starting ``dist`` before them."""
    d = _random_unit(rng, len(points)) if dirs is None else _unit(dirs)
    return points - dist * d, d


def _closest_approach(rng, n, distance, centre=(0.0, 0.0, 0.0), dist=4.0):
    """Rays whose closest approach to ``centre`` is ``distance`` (scalar or (n,))."""
    d = _random_unit(rng, n)
    p = _perp(d, rng) * np.broadcast_to(np.asarray(distance, dtype=np.float64), (n,))[:, None]
    p = p + np.asarray(centre)
    return p - dist * d, d


# --------------------------------------------------------------------------- cases

@dataclass
class StressCase:
    """One hard case: a scene and world rays (optionally starting on the surface)."""

    name: str
    description: str
    scene: object                   # idm.Scene
    origins: np.ndarray
    directions: np.ndarray
    t_min: object = 0.0
    bf_step_texels: float = 1 / 16  # oracle step in texels (a fraction: hard cases march finely)
    on_surface: bool = False        # rays leave the surface: searched with a sense, like shadow rays
    fast: bool = True
    expect: int = 0                 # geometric flags the case is meant to exercise

    @property
    def n(self):
        return len(self.origins)


def _case(name, description, scene, o, d, **kw):
    sc = idm.load_scene(scene) if isinstance(scene, dict) else scene
    return StressCase(name, description, sc, np.ascontiguousarray(o, dtype=np.float64),
                      np.ascontiguousarray(_unit(d)), **kw)


def build_cases(fast=False, seed=0, only=None):
    """The suite's cases; ``fast`` keeps the CI subset with fewer rays each."""
    rng = np.random.default_rng(seed)
    m = 24 if fast else 1024          # rays per case
    cases = []

    def add(builder, fast_ok=True):
        if fast and not fast_ok:
            return
        c = builder()
        c.fast = fast_ok
        if only is None or any(s in c.name for s in only):
            cases.append(c)

    R = 1.0
    T_mid = 0.1                      # mid-shell height of the default noise sphere (scale 0.2)

    # ---- sphere: poles and the axis ------------------------------------------------
    def poles():
        z = np.where(rng.random(m) < 0.5, 1.0, -1.0) * (R + rng.uniform(0.0, 0.2, m))
        pts = np.stack([np.zeros(m), np.zeros(m), z], axis=1)
        return _case("sphere-pole-hit", "rays through the poles (the axis inside the shell), any direction",
                     sphere_scene(), *_through(pts, rng), expect=H.POLE | H.AXIS_PLANE)
    add(poles)

    def pole_near():
        k = rng.integers(1, 16, m)
        off = 10.0 ** (-k.astype(float))
        phi = rng.uniform(0, 2 * np.pi, m)
        z = np.where(rng.random(m) < 0.5, 1.0, -1.0) * (R + T_mid)
        pts = np.stack([off * np.cos(phi), off * np.sin(phi), z], axis=1)
        return _case("sphere-pole-near", "rays passing 1e-1 .. 1e-15 from the axis near a pole",
                     sphere_scene(), *_through(pts, rng), expect=H.THROUGH_AXIS | H.TURNING_POINT)
    add(pole_near)

    def axis_along():
        k = rng.integers(0, 17, m)
        off = np.where(k == 16, 0.0, 10.0 ** (-k.astype(float)))
        phi = rng.uniform(0, 2 * np.pi, m)
        up = rng.random(m) < 0.5
        o = np.stack([off * np.cos(phi), off * np.sin(phi), np.where(up, 3.0, -3.0)], axis=1)
        d = np.stack([np.zeros(m), np.zeros(m), np.where(up, -1.0, 1.0)], axis=1)
        # a quarter start inside the sphere and go out along the axis
        inside = rng.random(m) < 0.25
        o[inside, 2] = rng.uniform(-0.5, 0.5, inside.sum())
        return _case("sphere-axis-along", "rays along the axis (exactly on it, or 1e-15 .. 1 off), from outside "
                     "and from inside", sphere_scene(), o, d, expect=H.AXIS_PLANE | H.POLE)
    add(axis_along)

    def axis_through():
        z0 = rng.uniform(-1.2, 1.2, m)
        phi = rng.uniform(0, 2 * np.pi, m)
        el = rng.uniform(-1.4, 1.4, m)
        d = np.stack([np.cos(el) * np.cos(phi), np.cos(el) * np.sin(phi), np.sin(el)], axis=1)
        pts = np.stack([np.zeros(m), np.zeros(m), z0], axis=1)
        return _case("sphere-axis-through", "lines crossing the axis (in a plane containing it) at random heights",
                     sphere_scene(), *_through(pts, rng, dirs=d), expect=H.AXIS_PLANE)
    add(axis_through)

    # ---- sphere: equator, seam -----------------------------------------------------
    def equator():
        phi = rng.uniform(0, 2 * np.pi, m)
        rad = rng.uniform(R, R + 0.2, m)
        pts = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.zeros(m)], axis=1)
        el = rng.choice([0.0, 1e-9, 1e-4, 0.01, 0.1], m) * np.where(rng.random(m) < 0.5, 1, -1)
        psi = rng.uniform(0, 2 * np.pi, m)
        d = np.stack([np.cos(el) * np.cos(psi), np.cos(el) * np.sin(psi), np.sin(el)], axis=1)
        return _case("sphere-equator", "rays in or crossing the equatorial plane at grazing angles inside the shell",
                     sphere_scene(), *_through(pts, rng, dirs=d), expect=H.EQUATOR)
    add(equator)

    def equator_tangent():
        # tangent to the outer bound (R + T_max) exactly at the equator
        sc = idm.load_scene(sphere_scene())
        t_hi = sc.objects[0].height_bounds[1]
        phi = rng.uniform(0, 2 * np.pi, m)
        eps = rng.choice([0.0, 1e-12, -1e-12, 1e-6, -1e-6], m)
        r = (R + t_hi) * (1 + eps)
        pts = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(m)], axis=1)
        d = np.stack([-np.sin(phi), np.cos(phi), rng.choice([0.0, 1e-3], m)], axis=1)
        return _case("sphere-equator-tangent", "rays tangent to the outer bound at the equator (and 1e-12 .. 1e-6 "
                     "in or out)", sc, *_through(pts, rng, dirs=d), bf_step_texels=1 / 64, expect=H.GRAZING)
    add(equator_tangent)

    def seam():
        rad = rng.uniform(R - 0.05, R + 0.25, m)
        th = rng.uniform(-1.3, 1.3, m)
        pts = np.stack([rad * np.cos(th), np.zeros(m), rad * np.sin(th)], axis=1)
        d = _random_unit(rng, m)
        inplane = rng.random(m) < 0.2            # some lie in the seam half-plane y = 0
        d[inplane, 1] = 0.0
        return _case("sphere-seam", "rays crossing the u seam inside the shell, some lying in its plane",
                     sphere_scene(), *_through(pts, rng, dirs=d), expect=H.SEAM)
    add(seam)

    # ---- sphere: bounds, silhouettes, inside ---------------------------------------
    def tangent_bounds():
        sc = idm.load_scene(sphere_scene())
        t_lo, t_hi = sc.objects[0].height_bounds
        which = rng.random(m) < 0.5
        base = np.where(which, R + t_hi, R + t_lo)
        eps = rng.choice([0.0, 1e-14, -1e-14, 1e-9, -1e-9, 1e-5, -1e-5], m)
        o, d = _closest_approach(rng, m, base * (1 + eps))
        return _case("sphere-tangent-bounds", "rays tangent to the outer or the inner bound (and 1e-14 .. 1e-5 "
                     "off)", sc, o, d, bf_step_texels=1 / 64, expect=H.GRAZING | H.SILHOUETTE)
    add(tangent_bounds)

    def silhouettes():
        sc = idm.load_scene(spike_sphere())
        t_lo, t_hi = sc.objects[0].height_bounds
        o, d = _closest_approach(rng, m, rng.uniform(R + t_lo, R + t_hi, m))
        return _case("sphere-silhouette", "the paper's spike sphere: rays passing between the bounds (missing "
                     "the inner one)", sc, o, d, bf_step_texels=1 / 32, expect=H.SILHOUETTE)
    add(silhouettes)

    def inside_shell():
        sc = idm.load_scene(sphere_scene())
        t_lo, t_hi = sc.objects[0].height_bounds
        r = rng.uniform(R + t_lo, R + t_hi, m)
        o = _random_unit(rng, m) * r[:, None]
        return _case("sphere-inside-shell", "origins inside the shell, random directions", sc, o,
                     _random_unit(rng, m), expect=H.INSIDE_SHELL)
    add(inside_shell)

    def on_surface():
        sc = idm.load_scene(sphere_scene())
        obj = sc.objects[0]
        u, v = rng.random(m), rng.uniform(0.02, 0.98, m)
        T, Tu, Tv = obj.texture.evaluate(u, v)
        p = obj.surface.displaced(u, v, T)
        n = obj.surface.geometric_normal(u, v, T, Tu, Tv)
        d = _random_unit(rng, m)
        d = np.where(np.sum(d * n, axis=1, keepdims=True) < 0, -d, d)       # leaving the surface
        return _case("sphere-on-surface", "rays leaving a surface point (shadow probes: the origin's own root "
                     "must not count)", sc, p, d, on_surface=True)
    add(on_surface)

    # ---- the paper's scenes ---------------------------------------------------------
    def spikes_camera():
        sc = idm.load_scene("fig6-spikes").with_resolution(12 if fast else 96, 12 if fast else 96)
        o, d = sc.camera.rays()
        return _case("fig6-spikes-camera", "Figures 2 and 6: the camera's rays on the spike sphere", sc, o, d,
                     bf_step_texels=1 / 32)
    add(spikes_camera)

    def cube_camera():
        sc = idm.load_scene("fig13-cube").with_resolution(10 if fast else 64, 10 if fast else 64)
        o, d = sc.camera.rays()
        return _case("fig13-cube-camera", "Figure 13: the camera's rays on the cube-textured sphere (800x400 texture)",
                     sc, o, d, bf_step_texels=1 / 8)
    add(cube_camera)

    # ---- scale extremes ---------------------------------------------------------------
    def far_camera():
        cam = {"eye": [0.0, 1e4 * 0.1, 1e4], "look_at": [0.0, 0.0, 0.0], "fov_y_deg": 0.0138,
               "resolution": [8, 8] if fast else [48, 48]}
        sc = idm.load_scene(sphere_scene(camera=cam))
        o, d = sc.camera.rays()
        return _case("far-camera-1e4", "a camera 1e4 radii away (narrow field of view)", sc, o, d)
    add(far_camera)

    def scaled(factor):
        def build():
            s = float(factor)
            cam = {"eye": [0.0, 0.3 * s, 4.0 * s], "look_at": [0.0, 0.0, 0.0],
                   "resolution": [8, 8] if fast else [48, 48]}
            sc = idm.load_scene(sphere_scene(transform={"scale": [s, s, s], "rotate_deg": [30.0, 10.0, 0.0]},
                                             camera=cam))
            o, d = sc.camera.rays()
            return _case(f"scale-{factor:g}", f"the object scaled by {factor:g} (camera with it)", sc, o, d)
        return build
    add(scaled(1e-3))
    add(scaled(1e3))

    def heights(scale_h, offset_h):
        def build():
            sc = idm.load_scene(sphere_scene(scale=scale_h, offset=offset_h))
            t_lo, t_hi = sc.objects[0].height_bounds
            o, d = _closest_approach(rng, m, rng.uniform(0.0, R + t_hi, m))
            return _case(f"height-{scale_h:g}", f"height range {t_hi - t_lo:.3g} (scale {scale_h:g})", sc, o, d)
        return build
    add(heights(1e-6, 0.0))
    add(heights(0.9, -0.45), fast_ok=True)

    def near_singular():
        cam = {"eye": [0.0, 0.2, 4.0], "look_at": [0.0, 0.0, 0.0], "resolution": [8, 8] if fast else [48, 48]}
        sc = idm.load_scene(sphere_scene(transform={"scale": [1.5, 1.0, 1e-5], "rotate_deg": [80.0, 5.0, 20.0]},
                                         camera=cam))
        o, d = sc.camera.rays()
        return _case("near-singular", "scale [1.5, 1, 1e-5] (a flattened, rotated sphere)", sc, o, d,
                     bf_step_texels=1 / 64)
    add(near_singular, fast_ok=not fast)

    # ---- other surfaces ---------------------------------------------------------------
    def cylinder():
        sc = idm.load_scene(surface_scene("cylinder"))
        k = m // 4
        # along the axis (inside), through the open ends, from inside outwards, from outside
        o1 = np.stack([rng.uniform(-0.3, 0.3, k), rng.uniform(-0.3, 0.3, k), np.full(k, 3.0)], axis=1)
        d1 = np.stack([rng.normal(0, 0.2, k), rng.normal(0, 0.2, k), -np.ones(k)], axis=1)
        o2 = np.stack([np.zeros(k), np.zeros(k), rng.uniform(-0.9, 0.9, k)], axis=1)
        d2 = _random_unit(rng, k)
        # through the shell's end rings (radius between the bounds, at z_min / z_max); a few
        # exactly along the axis
        t_lo, t_hi = sc.objects[0].height_bounds
        rad = rng.uniform(0.8 + t_lo, 0.8 + t_hi, k)
        phi = rng.uniform(0, 2 * np.pi, k)
        ring = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.where(rng.random(k) < 0.5, 1.0, -1.0)], axis=1)
        o3, d3 = _through(ring, rng)
        o3[:2] = [[0.0, 0.0, 5.0], [0.0, 0.0, -5.0]]
        d3[:2] = [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
        o4, d4 = _closest_approach(rng, m - 3 * k, rng.uniform(0.0, 1.0, m - 3 * k))
        return _case("cylinder-axis-ends", "cylinder: rays along the axis, through the open ends and their "
                     "rims, from inside", sc, np.vstack([o1, o2, o3, o4]), np.vstack([d1, d2, d3, d4]),
                     expect=H.OPEN_END)
    add(cylinder)

    def cone():
        sc = idm.load_scene(surface_scene("cone"))
        k = m // 3
        o1 = np.stack([np.zeros(k), np.zeros(k), np.full(k, -1.0)], axis=1)     # through the apex region
        d1 = np.stack([rng.normal(0, 0.3, k), rng.normal(0, 0.3, k), np.ones(k)], axis=1)
        o2 = np.stack([np.zeros(k), np.zeros(k), np.full(k, 4.0)], axis=1)      # down the axis, from the top
        d2 = np.stack([rng.normal(0, 0.1, k), rng.normal(0, 0.1, k), -np.ones(k)], axis=1)
        # through the shell's rim at z_max: points S(u, 1) + h N with h between the bounds
        obj = sc.objects[0]
        t_lo, t_hi = obj.height_bounds
        j = m - 2 * k
        u = rng.random(j)
        h = rng.uniform(t_lo, t_hi, j)
        rim = obj.surface.S(u, np.ones(j)) + h[:, None] * obj.surface.N(u, np.ones(j))
        o3, d3 = _through(rim, rng)
        return _case("cone-apex-ends", "cone: rays through the apex and the open ends' rims, along the axis", sc,
                     np.vstack([o1, o2, o3]), np.vstack([d1, d2, d3]), expect=H.OPEN_END | H.TURNING_POINT)
    add(cone)

    def plane():
        sc = idm.load_scene(surface_scene("plane"))
        xy = rng.uniform(-1.6, 1.6, (m, 2))
        z = rng.uniform(-0.05, 0.4, m)
        pts = np.column_stack([xy, z])
        el = -rng.choice([0.0, 1e-9, 1e-4, 1e-2, 0.3], m)
        psi = rng.uniform(0, 2 * np.pi, m)
        d = np.stack([np.cos(el) * np.cos(psi), np.cos(el) * np.sin(psi), np.sin(el)], axis=1)
        return _case("plane-grazing-edges", "plane: grazing rays (slopes 0 .. 0.3), over the edges",
                     sc, *_through(pts, rng, dirs=d), bf_step_texels=1 / 32, expect=H.GRAZING | H.OPEN_END)
    add(plane)
    return cases


# --------------------------------------------------------------------------- running

@dataclass
class MethodResult:
    method: str
    n: int
    finite: bool
    repeat: bool
    counts: dict
    dt_max_texels: float
    seconds: float
    steps_mean: float
    budget: int
    worst: list = field(default_factory=list)      # (ray index, kind, t_method, t_oracle)
    problems: list = field(default_factory=list)   # text

    @property
    def failures(self):
        c = self.counts
        return ((not self.finite) + (not self.repeat) + c.get("miss", 0) + c.get("false", 0) + c.get("early", 0)
                + c.get("late", 0) + c.get("approx", 0))

    def to_dict(self):
        return {"method": self.method, "n": self.n, "finite": self.finite, "repeat": self.repeat,
                "counts": self.counts, "dt_max_texels": self.dt_max_texels, "seconds": self.seconds,
                "steps_mean": self.steps_mean, "budget": self.budget, "failures": self.failures,
                "worst": self.worst[:10], "problems": self.problems[:10]}


@dataclass
class CaseResult:
    case: StressCase
    oracle_hits: int
    oracle_seconds: float
    methods: dict                      # name -> MethodResult
    geometric: dict                    # flag name -> rays

    def to_dict(self):
        return {"case": self.case.name, "description": self.case.description, "rays": self.case.n,
                "oracle_hits": self.oracle_hits, "oracle_seconds": self.oracle_seconds,
                "geometric_cases": self.geometric,
                "methods": {k: v.to_dict() for k, v in self.methods.items()}}


_FIELDS = ("hit", "t", "position", "normal", "shading_normal", "uv", "height", "object_id", "flags", "steps")


def _hits_equal(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in _FIELDS)


def _finite_problems(h):
    out = []
    hit = h.hit
    for f in ("t", "position", "normal", "shading_normal", "uv", "height"):
        arr = getattr(h, f)[hit]
        if not np.all(np.isfinite(arr)):
            out.append(f"{f}: non-finite on {int(np.sum(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))} hits")
    if np.any(hit):
        for f in ("normal", "shading_normal"):
            ln = np.linalg.norm(getattr(h, f)[hit], axis=1)
            if not np.all(np.abs(ln - 1) < 1e-9):
                out.append(f"{f}: not unit on {int(np.sum(~(np.abs(ln - 1) < 1e-9)))} hits")
    miss = ~hit
    if not np.all(h.t[miss] == np.inf):
        out.append(f"t: not inf on {int(np.sum(h.t[miss] != np.inf))} misses")
    if not np.all(h.object_id[miss] == -1):
        out.append("object_id: not -1 on a miss")
    if np.any(np.isnan(h.t)):
        out.append("t: NaN")
    if np.any(h.steps < 0):
        out.append("steps: negative")
    return out


def _method_hits(case, method, threads=None, options=None):
    """(World Hits of the case's rays with ``method``, seconds), through the render service; rays that
    start on the surface take the engine's leaving-ray search, whose sense excludes the originating
    root (as the engine does for shadow rays)."""
    from . import service

    leaving = (np.zeros(case.n, np.int64), np.ones(case.n, np.int8)) if case.on_surface else None
    opts = {"threads": threads} if options is None else dict(options)    # an outside engine: its own options
    return service.cast("idm", case.scene, case.origins, case.directions, engine=method,
                        options=opts, t_min=case.t_min, leaving=leaving)


def _oracle(case):
    sc = case.scene
    step = texel_length(sc) * case.bf_step_texels
    t_min = case.t_min
    if case.on_surface:
        # the oracle cannot tell the origin's own root: it starts one step off the surface
        t_min = step
    return brute_force.intersect(sc, case.origins, case.directions, t_min=t_min, step=step), step


def _adjudicate(case, tm, to, dt_tol, texel, step):
    """Classify each ray's outcome against the oracle (see the module docstring)."""
    n = len(tm)
    kinds = np.full(n, "agree", dtype=object)
    hm, ho = np.isfinite(tm), np.isfinite(to)
    window = max(2.0 * step, APPROX_TEXELS * texel)
    # rays leaving a surface: only a crossing into the solid counts (the oracle starts one
    # step off the surface and cannot see a re-entry closer than that)
    t_floor = 0.0 if case.on_surface else float(np.min(np.atleast_1d(case.t_min)))
    sense = 1 if case.on_surface else 0
    for i in np.flatnonzero(hm != ho):
        if ho[i]:
            kinds[i] = "miss"
        else:
            tv = verify_crossing(case.scene, case.origins[i], case.directions[i], tm[i], window, t_min=t_floor,
                                 sense=sense)
            kinds[i] = "oracle_missed" if np.isfinite(tv) and abs(tv - tm[i]) <= window else "false"
    both = np.flatnonzero(hm & ho)
    dt = tm[both] - to[both]
    tol = np.broadcast_to(np.asarray(dt_tol, dtype=np.float64), (n,))
    for i, e in zip(both, dt):
        if abs(e) <= tol[i]:
            continue
        if e < 0:
            # the method's hit is earlier: a crossing the oracle skipped, or not?
            tv = verify_crossing(case.scene, case.origins[i], case.directions[i], tm[i], window, t_min=t_floor,
                                 t_before=to[i] - tol[i], sense=sense)
            if np.isfinite(tv):
                kinds[i] = "oracle_missed"
                continue
        kinds[i] = "approx" if abs(e) <= APPROX_TEXELS * texel else ("early" if e < 0 else "late")
    return kinds


def run_case(case, methods=tuple(METHODS), repeat_threads=1, engine_options=None):
    """Run every check of ``case`` for each method; returns a CaseResult.

    engine_options : {name: options} of methods that are outside engines (``--engine``): called
    with those options, and the thread-count repeat is a plain repeat for them."""
    t0 = time.perf_counter()
    oracle, step = _oracle(case)
    oracle_s = time.perf_counter() - t0
    texel = texel_length(case.scene)
    dt_tol = DT_TOL_REL * case.scene.length_scale() + 1e-12 * np.abs(np.where(np.isfinite(oracle.t), oracle.t, 0))
    geo = classify(case.scene, case.origins, case.directions, t_min=case.t_min,
                   t_stop=oracle.t, normals=oracle.normal)
    gcounts = {name: int(((geo & bit) != 0).sum()) for bit, name in H.FLAG_NAMES.items() if (geo & bit).any()}
    results = {}
    for m in methods:
        kw = {"options": engine_options[m]} if m in (engine_options or {}) else {}
        _method_hits(case, m, **kw)            # compile / warm up outside the timing
        h1, secs = _method_hits(case, m, **kw)
        h2, _ = _method_hits(case, m, **kw)
        h3, _ = _method_hits(case, m, threads=repeat_threads, **kw)
        problems = _finite_problems(h1)
        rep = _hits_equal(h1, h2) and _hits_equal(h1, h3)
        if not rep:
            problems.append("repeat: results differ between runs or thread counts")
        kinds = _adjudicate(case, h1.t, oracle.t, dt_tol, texel, step)
        counts = {k: int(np.sum(kinds == k)) for k in ("agree", "approx", "oracle_missed", "miss", "false",
                                                        "early", "late")}
        both = np.isfinite(h1.t) & np.isfinite(oracle.t) & (kinds != "oracle_missed")
        dtm = float(np.max(np.abs(h1.t[both] - oracle.t[both])) / texel) if np.any(both) else 0.0
        # the worst rays first: wrong outcomes, then the approximate ones by |dt|
        serious = np.flatnonzero(np.isin(kinds, ("miss", "false", "early", "late")))
        approx = np.flatnonzero(kinds == "approx")
        approx = approx[np.argsort(-np.abs(h1.t[approx] - oracle.t[approx]))]
        worst = [(int(i), str(kinds[i]), float(h1.t[i]), float(oracle.t[i]))
                 for i in np.concatenate([serious, approx])[:20]]
        results[m] = MethodResult(m, case.n, not problems or all(p.startswith("repeat") for p in problems), rep,
                                  counts, dtm, secs, float(h1.steps.mean()) if case.n else 0.0,
                                  int(((h1.flags & H.BUDGET_EXHAUSTED) != 0).sum()), worst, problems)
        if results[m].problems and not results[m].finite:
            pass
    return CaseResult(case, int(oracle.hit.sum()), oracle_s, results, gcounts)


def format_results(results, methods):
    """The per-case table, as text."""
    head = f"{'case':24s} {'rays':>5s} {'bf hit':>6s}"
    for m in methods:
        head += f" | {m:>6s} fin rep  miss false e/l  appr  bf-miss dt_max(tx)  ms"
    lines = [head, "-" * len(head)]
    for r in results:
        line = f"{r.case.name:24s} {r.case.n:5d} {r.oracle_hits:6d}"
        for m in methods:
            x = r.methods[m]
            c = x.counts
            line += (f" | {'':6s} {'ok' if x.finite else 'NO':>3s} {'ok' if x.repeat else 'NO':>3s} "
                     f"{c['miss']:5d} {c['false']:5d} {c['early'] + c['late']:3d} {c['approx']:5d} "
                     f"{c['oracle_missed']:8d} {x.dt_max_texels:10.3g} {1000 * x.seconds:4.0f}")
        lines.append(line)
    lines.append("fin/rep: finite outputs / bitwise-identical repeats; miss: oracle hits, method misses; false: "
                 "method hits where no crossing is; e/l: hit before/after the oracle's; appr: within "
                 f"{APPROX_TEXELS} texel but beyond the tolerance; bf-miss: thin crossings the oracle's step "
                 "skipped (verified by a fine local march)")
    return "\n".join(lines)


def totals(results, methods):
    out = {}
    for m in methods:
        acc = {"rays": 0, "failures": 0, "seconds": 0.0}
        for r in results:
            x = r.methods[m]
            acc["rays"] += x.n
            acc["failures"] += x.failures
            acc["seconds"] += x.seconds
            for k, v in x.counts.items():
                acc[k] = acc.get(k, 0) + v
        out[m] = acc
    return out
