"""The brute-force oracle against closed forms (it is the independent truth for everything else)."""

import numpy as np
import pytest

import idm
from harness import brute_force

RNG = np.random.default_rng(99)


def _rays_at(target_pts, eye, n=None):
    d = target_pts - eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).copy(), d


def _scene(obj, eye=(0.0, -4.0, 0.3)):
    return idm.load_scene({"camera": {"eye": list(eye), "look_at": [0, 0, 0], "up": [0, 0, 1], "resolution": [8, 8]},
                           "objects": [obj]})


def _quadratic_first_root(a, b, c):
    """Smallest positive root of a t^2 + 2 b t + c (cancellation-safe), inf if none."""
    disc = b * b - a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0))
    q = -(b + np.copysign(sq, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q / a, c / q
    lo, hi = np.minimum(r1, r2), np.maximum(r1, r2)
    t = np.where(lo > 0, lo, np.where(hi > 0, hi, np.inf))
    return np.where(ok, t, np.inf)


@pytest.mark.parametrize("c", [0.0, 0.15, -0.3])
def test_brute_force_constant_height_sphere_is_sphere(c):
    s = _scene({"surface": "sphere", "radius": 1.0, "displacement": {"texture": "constant", "params": {"value": c}}})
    eye = np.array([0.3, -3.5, 0.7])
    o, d = _rays_at(RNG.normal(size=(400, 3)) * 0.6, eye)
    h = brute_force.intersect(s, o, d)
    r = 1.0 + c
    t = _quadratic_first_root(np.ones(len(o)), np.sum(o * d, 1), np.sum(o * o, 1) - r * r)
    # grazing rays whose chord inside the sphere is shorter than the marching step may be missed
    chord = 2 * np.sqrt(np.maximum(np.sum(o * d, 1) ** 2 - (np.sum(o * o, 1) - r * r), 0))
    clear = ~np.isfinite(t) | (chord > 4 * brute_force.default_step(s))
    assert np.array_equal(h.hit[clear], np.isfinite(t[clear]))
    both = h.hit & np.isfinite(t)
    assert both.sum() > 100
    assert np.max(np.abs(h.t[both] - t[both])) < 1e-10
    assert np.max(np.abs(np.linalg.norm(h.position[both], axis=1) - r)) < 1e-10
    assert np.allclose(h.normal[both], h.position[both] / r, atol=1e-9)


def test_brute_force_linear_in_v_cylinder_is_a_cone():
    H, b, c = 8, 0.4, 0.1
    s = _scene({"surface": "cylinder", "radius": 1.0, "z_min": -1.0, "z_max": 1.0,
                "displacement": {"texture": "linear", "params": {"size": [8, H], "b": b, "c": c}}})
    # exact (bilinear reproduces linear data) for v in [0.5/H, 1 - 0.5/H]; rho = a0 + m z
    L = 2.0
    m = b / L
    a0 = 1.0 + c + b * (0 - (-1.0)) / L
    eye = np.array([0.2, -4.0, 0.1])
    o, d = _rays_at(np.column_stack([RNG.uniform(-1, 1, 400), np.zeros(400), RNG.uniform(-0.6, 0.6, 400)]), eye)
    # x^2 + y^2 - (a0 + m z)^2 = 0
    qa = d[:, 0] ** 2 + d[:, 1] ** 2 - (m * d[:, 2]) ** 2
    qb = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1] - m * d[:, 2] * (a0 + m * o[:, 2])
    qc = o[:, 0] ** 2 + o[:, 1] ** 2 - (a0 + m * o[:, 2]) ** 2
    t = _quadratic_first_root(qa, qb, qc)
    h = brute_force.intersect(s, o, d)
    z = o[:, 2] + t * d[:, 2]
    inner = np.isfinite(t) & (np.abs(z) < 1 - 0.5 * L / H - 0.05)
    assert inner.sum() > 100
    assert np.all(h.hit[inner])
    assert np.max(np.abs(h.t[inner] - t[inner])) < 1e-10


def test_brute_force_linear_plane_is_tilted_plane():
    W = H = 8
    a, b, c = 0.3, -0.2, 0.05
    s = _scene({"surface": "plane", "size": [2.0, 2.0],
                "displacement": {"texture": "linear", "params": {"size": [W, H], "a": a, "b": b, "c": c}}},
               eye=(0.3, -2.5, 2.0))
    eye = np.array([0.3, -2.5, 2.0])
    o, d = _rays_at(np.column_stack([RNG.uniform(-0.7, 0.7, 300), RNG.uniform(-0.7, 0.7, 300), np.zeros(300)]), eye)
    # z = a (x/2 + 1/2) + b (y/2 + 1/2) + c  ->  linear in t
    nrm = np.array([-a / 2, -b / 2, 1.0])
    rhs = a / 2 + b / 2 + c
    t = (rhs - o @ nrm) / (d @ nrm)
    h = brute_force.intersect(s, o, d)
    assert np.all(h.hit)
    assert np.max(np.abs(h.t - t)) < 1e-10
    assert np.allclose(h.normal, nrm / np.linalg.norm(nrm), atol=1e-9)


def test_brute_force_bilinear_plane_is_hyperbolic_paraboloid():
    W = H = 8
    a, b, cc, dd = 0.1, 0.2, -0.4, 0.05
    s = _scene({"surface": "plane", "size": [2.0, 2.0],
                "displacement": {"texture": "bilinear", "params": {"size": [W, H], "a": a, "b": b, "c": cc, "d": dd}}},
               eye=(0.3, -2.5, 2.0))
    eye = np.array([0.3, -2.5, 2.0])
    o, d = _rays_at(np.column_stack([RNG.uniform(-0.7, 0.7, 300), RNG.uniform(-0.7, 0.7, 300), np.zeros(300)]), eye)
    # bilinear samples are reproduced exactly by the bilinear reconstruction in the interior:
    # z = a u + b v + c u v + d, u = x/2 + 1/2, v = y/2 + 1/2 -> quadratic in t
    def g_coeffs():
        ux0, ux1 = o[:, 0] / 2 + 0.5, d[:, 0] / 2
        vy0, vy1 = o[:, 1] / 2 + 0.5, d[:, 1] / 2
        q2 = -cc * ux1 * vy1
        q1 = d[:, 2] - (a * ux1 + b * vy1 + cc * (ux0 * vy1 + ux1 * vy0))
        q0 = o[:, 2] - (a * ux0 + b * vy0 + cc * ux0 * vy0 + dd)
        return q2, q1, q0
    q2, q1, q0 = g_coeffs()
    t = _quadratic_first_root(q2, q1 / 2, q0)
    h = brute_force.intersect(s, o, d)
    assert np.all(h.hit)
    assert np.max(np.abs(h.t - t)) < 1e-10


def test_brute_force_multi_object_takes_nearest():
    s = idm.load_scene({"camera": {"eye": [0, -5, 0], "look_at": [0, 0, 0], "up": [0, 0, 1], "resolution": [4, 4]},
                        "objects": [{"surface": "sphere", "radius": 0.5, "translate": [0, 1.0, 0]},
                                    {"surface": "sphere", "radius": 0.5, "translate": [0, -1.0, 0]}]})
    h = brute_force.intersect(s, np.array([[0, -5.0, 0]]), np.array([[0, 1.0, 0]]))
    assert h.object_id[0] == 1 and h.t[0] == pytest.approx(3.5, abs=1e-10)


def test_brute_force_rejects_bad_shapes():
    s = idm.load_scene("default")
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        brute_force.intersect(s, np.zeros((3, 3)), np.zeros((2, 3)))
