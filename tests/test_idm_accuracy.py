"""idm.intersect (minmax) against the brute-force oracle, closed forms and the reference mesh.

The full sweep is ``python -m harness.measure.accuracy``; this is a smaller version of
it (same scenes, same ray families, same adjudication: where the oracle and the
method disagree, the oracle re-traces at a 16x finer step and the sign of g on
either side of each answer says which root is real).
"""

import math

import numpy as np
import pytest

import idm
from harness.measure import accuracy as acc

INTERPOLATIONS = ["bilinear", "midpoint4", "bicubic"]
SURFACES = ["sphere", "cylinder", "cone", "plane"]


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("surface", SURFACES)
def test_intersect_agrees_with_brute_force(surface, interpolation):
    rng = np.random.default_rng(7)
    sc = idm.load_scene(acc.noise_scene(surface, interpolation, seed=3))
    sc_t = idm.load_scene(acc.noise_scene(surface, interpolation, seed=3, transformed=True))
    results = []
    for scene, (o, d), step in ((sc, acc.random_rays(sc, 200, rng), None),
                                (sc_t, acc.random_rays(sc_t, 200, rng), None),
                                (sc, _hard(sc, 16, rng), acc._step(sc, 4))):
        r = acc.compare(scene, o, d, step=step)
        results.append(r)
        where = f"{surface}/{interpolation}: verdicts {r['counts']}"
        # the method never misses a verified earlier root, and reports no unverifiable touch
        assert r["counts"]["method-missed"] == 0, where
        assert r["counts"]["touch"] == 0, where
        assert r["agree_adj"] >= 0.999, where
        assert r["agree"] >= 0.98, where
        assert r["frac_dt_ok_adj"] >= 0.999, where
        assert r["p999_adj"] <= 1e-7, where
    assert sum(r["both"] for r in results) > 150


def _hard(scene, n, rng):
    hard = acc.hard_rays(scene, n, rng)
    return np.vstack([v[0] for v in hard.values()]), np.vstack([v[1] for v in hard.values()])


def _const_scene(obj, c):
    obj = dict(obj)
    obj["displacement"] = {"texture": "constant", "params": {"value": c, "size": [8, 4]}}
    return idm.load_scene({"camera": {"eye": [0, -4, 1], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                      "resolution": [4, 4]}, "objects": [obj]})


def _first_positive_root(q2, q1, q0):
    """Smallest positive root of q2 t^2 + 2 q1 t + q0 (numpy, cancellation-safe)."""
    disc = q1 * q1 - q2 * q0
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    k = -(q1 + np.copysign(sq, q1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = k / q2, q0 / k
    lo = np.where(ok, np.minimum(r1, r2), np.nan)
    hi = np.where(ok, np.maximum(r1, r2), np.nan)
    return np.where(ok, np.where(lo > 0, lo, np.where(hi > 0, hi, np.inf)), np.inf), lo, hi


@pytest.mark.parametrize("c", [0.0, 0.2, -0.3])
def test_intersect_constant_sphere_is_closed_form(c):
    sc = _const_scene({"surface": "sphere", "radius": 1.0}, c)
    rng = np.random.default_rng(1)
    o = rng.normal(size=(500, 3))
    o *= 3.0 / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.normal(size=(500, 3)) * 0.5 - o / 3.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1.0 + c
    t, _, _ = _first_positive_root(np.ones(500), np.sum(o * d, 1), np.sum(o * o, 1) - r * r)
    h = idm.intersect(sc, o, d)
    assert np.array_equal(h.hit, np.isfinite(t))
    assert np.max(np.abs(h.t[h.hit] - t[h.hit])) <= 1e-9 * sc.length_scale()
    np.testing.assert_allclose(np.linalg.norm(h.position[h.hit], axis=1), r, atol=1e-9)


@pytest.mark.parametrize("c", [0.0, 0.15])
def test_intersect_constant_cylinder_and_cone_are_closed_form(c):
    rng = np.random.default_rng(2)
    n = 400
    o = np.column_stack([rng.normal(size=(n, 2)) * 3, rng.uniform(-0.5, 2.0, n)])
    tgt = np.column_stack([rng.normal(size=(n, 2)) * 0.3, rng.uniform(-0.8, 1.6, n)])
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # cylinder rho = R + c on z_min..z_max
    sc = _const_scene({"surface": "cylinder", "radius": 0.8, "z_min": -1.0, "z_max": 1.0}, c)
    r = 0.8 + c
    A = d[:, 0] ** 2 + d[:, 1] ** 2
    B = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
    C = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    _, lo, hi = _first_positive_root(A, B, C)
    want = np.full(n, np.inf)
    for cand in (hi, lo):
        z = o[:, 2] + cand * d[:, 2]
        ok = np.isfinite(cand) & (cand > 0) & (z >= -1.0) & (z <= 1.0)
        want = np.where(ok, cand, want)
    h = idm.intersect(sc, o, d)
    assert np.array_equal(h.hit, np.isfinite(want))
    assert np.max(np.abs(h.t[h.hit] - want[h.hit])) <= 1e-9 * sc.length_scale()
    # cone: rho cos a - z sin a = c, i.e. rho = (c + z sin a) / cos a, with z_s in [z_min, z_max]
    a = math.radians(30.0)
    sc = _const_scene({"surface": "cone", "half_angle_deg": 30.0, "z_min": 0.4, "z_max": 1.8}, c)
    ca, sa = math.cos(a), math.sin(a)
    w0, w1 = c + sa * o[:, 2], sa * d[:, 2]
    q2 = ca * ca * A - w1 * w1
    q1 = ca * ca * B - w0 * w1
    q0 = ca * ca * (o[:, 0] ** 2 + o[:, 1] ** 2) - w0 * w0
    _, lo, hi = _first_positive_root(q2, q1, q0)
    want = np.full(n, np.inf)
    for cand in (hi, lo):
        with np.errstate(invalid="ignore"):
            p = o + cand[:, None] * d
            rho = np.hypot(p[:, 0], p[:, 1])
            zs = ca * (rho * sa + p[:, 2] * ca)
            ok = (np.isfinite(cand) & (cand > 0) & (c + sa * p[:, 2] >= 0)
                  & (zs >= 0.4) & (zs <= 1.8))
        want = np.where(ok, cand, want)
    h = idm.intersect(sc, o, d)
    assert np.array_equal(h.hit, np.isfinite(want))
    assert np.max(np.abs(h.t[h.hit] - want[h.hit])) <= 1e-9 * sc.length_scale()


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_intersect_linear_plane_is_closed_form(interpolation):
    """T = a u + b v + c on the plane is a plane (every reconstruction reproduces linear data)."""
    a, b, c = 0.3, -0.2, 0.05
    sc = idm.load_scene({"camera": {"eye": [0, -4, 1], "look_at": [0, 0, 0], "up": [0, 0, 1]},
                         "objects": [{"surface": "plane", "size": [2.0, 2.0], "displacement": {
                             "texture": "linear", "params": {"a": a, "b": b, "c": c, "size": [16, 16]},
                             "interpolation": interpolation}}]})
    rng = np.random.default_rng(3)
    n = 400
    o = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(0.5, 3, n)])
    tgt = np.column_stack([rng.uniform(-0.9, 0.9, (n, 2)), np.zeros(n)])
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # z = a (x/2 + 1/2) + b (y/2 + 1/2) + c, but only where the samples span it:
    # the clamped border is not (outside the outer sample centres; bicubic: one
    # more texel, where the clamped samples enter the Catmull-Rom stencil)
    t = (a * (o[:, 0] / 2 + 0.5) + b * (o[:, 1] / 2 + 0.5) + c - o[:, 2]) / (
        d[:, 2] - a * d[:, 0] / 2 - b * d[:, 1] / 2)
    p = o + t[:, None] * d
    margin = (3 if interpolation == "bicubic" else 1) / 16
    inner = np.all(np.abs(p[:, :2]) < 1 - margin - 1e-6, axis=1)
    h = idm.intersect(sc, o, d)
    assert inner.sum() > 200
    assert np.all(h.hit[inner])
    assert np.max(np.abs(h.t[inner] - t[inner])) <= 1e-9 * sc.length_scale()


def test_intersect_far_origins_keep_accuracy():
    """Moving the origin 1e4 scales back along the ray adds exactly that to t."""
    sc = idm.load_scene(acc.noise_scene("sphere", "bicubic", seed=2))
    rng = np.random.default_rng(5)
    o, d = acc.random_rays(sc, 300, rng)
    L = 1e4 * sc.length_scale()
    near = idm.intersect(sc, o, d)
    far = idm.intersect(sc, o - L * d, d)
    assert np.array_equal(near.hit, far.hit)
    assert np.max(np.abs(far.t[near.hit] - L - near.t[near.hit])) <= 1e-8 * sc.length_scale()


def test_intersect_errors_against_reference_mesh_fall_with_k(monkeypatch):
    """Position error of the reference mesh against idm shrinks ~k^-2 (chords of a smooth surface)."""
    reference_mesh = pytest.importorskip("reference_mesh")
    # k steps per texel exactly: no floor of grid.MIN_AXIS_STEPS on this small texture
    monkeypatch.setattr(reference_mesh.grid, "MIN_AXIS_STEPS", 1)
    sc = idm.load_scene(acc.noise_scene("sphere", "bicubic", seed=4, smooth=2, texture_scale=0.1))
    rng = np.random.default_rng(6)
    o = rng.normal(size=(400, 3))
    o *= 4.0 / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-0.4, 0.4, (400, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = idm.intersect(sc, o, d)
    errs = []
    for k in (1, 2, 4):
        m = reference_mesh.intersect(sc, o, d, subdivisions=k, refine=False)
        both = h.hit & m.hit
        errs.append(float(np.percentile(np.linalg.norm(h.position[both] - m.position[both], axis=1), 99)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[2] > 6.0          # second order: ideally 16
