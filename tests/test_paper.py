"""The paper's method (``method="paper"``): claims about its search, checked against
obviously correct references (the brute-force oracle, analytic offsets, dense
sampling of the final chord).  Reference values record how they were produced."""

import numpy as np
import pytest

import idm
from harness import brute_force
from harness.special_cases import texel_length
from idm import hits as H
from idm.texture.reconstruction import reconstruct
from idm.search import METHODS, get_method
from idm.search import _kernels_paper as K
from idm.search._kernels_records import Texture
from idm.search import paper


def sphere(texture="noise", params=None, scale=0.2, offset=0.0, interpolation="midpoint4", tiles=(1, 1), **obj):
    o = {"surface": "sphere", "radius": 1.0,
         "displacement": {"texture": texture, "params": params or {"size": [24, 12], "seed": 2, "smooth": 1},
                          "scale": scale, "offset": offset, "interpolation": interpolation, "tiles": list(tiles)}}
    o.update(obj)
    return idm.load_scene({"camera": {"eye": [0.0, 0.4, 4.0], "look_at": [0.0, 0.0, 0.0], "resolution": [20, 20]},
                           "objects": [o]})


def local_trace(scene, o, d, **kw):
    obj = scene.objects[0]
    ol = obj.transform.to_local(o)
    dl = obj.transform.vector_to_local(d)
    n = len(ol)
    return paper.trace(obj, None, ol, dl, np.zeros(n), np.full(n, np.inf), **kw)


def random_rays(rng, n, radius=1.1, dist=4.0):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = rng.normal(size=(n, 3))
    p -= np.sum(p * d, axis=1, keepdims=True) * d
    p *= (rng.uniform(0, radius, n) / np.linalg.norm(p, axis=1))[:, None]
    return p - dist * d, d


def test_paper_is_registered_with_the_method_interface():
    assert METHODS["paper"] == "idm.search.paper"
    mod = get_method("paper")
    assert callable(mod.prepare) and callable(mod.trace)
    prep = mod.prepare(sphere().objects[0])
    assert prep.nbytes == 0          # no precomputed structure: the paper scans samples


@pytest.mark.parametrize("interp,name", [(K.BILINEAR, "bilinear"), (K.MIDPOINT4, "midpoint4"),
                                         (K.BICUBIC, "bicubic")])
def test_paper_cell_solve_finds_the_first_root_of_the_chord(interp, name):
    # reference: h(s) - T(u(s), v(s)) sampled at 20001 points of the chord with
    # idm.reconstruction (independent code); the kernel's root must be the first sign
    # change within the sampling step, and it must find one iff the samples show one
    rng = np.random.default_rng(5)
    A = rng.random((6, 8))
    Hh, W = A.shape
    ss = np.linspace(0.0, 1.0, 20001)
    for _ in range(300):
        i, j = int(rng.integers(0, Hh - 1)), int(rng.integers(0, W - 1))
        fa, ga, fb, gb = rng.random(4)
        ha, hb = rng.random(2) * 1.2 - 0.1
        found, s, _ = K._cell_solve(Texture(A, interp, True), i, j, K.Chord(fa, ga, ha, fb, gb, hb), 0, 0.0, 0.0)
        u = (j + fa + ss * (fb - fa) + 0.5) / W
        v = (i + ga + ss * (gb - ga) + 0.5) / Hh
        q = ha + ss * (hb - ha) - reconstruct(A, u, v, name, True)[0]
        change = np.flatnonzero(np.sign(q[:-1]) != np.sign(q[1:]))
        assert found == bool(len(change))
        if found:
            assert abs(s - ss[change[0]]) <= 1e-4


def test_paper_is_exact_on_a_constant_texture():
    # a constant texture makes the displaced sphere a sphere of radius R + c: the new
    # bounds collapse onto it, so the paper's hit is the analytic ray-sphere root
    sc = sphere(texture="constant", params={"size": [16, 8], "value": 1.0}, scale=0.15)
    rng = np.random.default_rng(1)
    o, d = random_rays(rng, 300)
    t, u, v, fl, st = local_trace(sc, o, d)
    b = np.sum(o * d, axis=1)
    disc = b * b - (np.sum(o * o, axis=1) - 1.15 ** 2)
    t_ref = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    assert np.array_equal(np.isfinite(t), np.isfinite(t_ref))
    hit = np.isfinite(t)
    assert np.max(np.abs(t[hit] - t_ref[hit])) < 1e-12


def test_paper_is_exact_on_a_midpoint4_plane():
    # on the plane the projected ray is a straight line in (u, v, h) and midpoint4 is
    # piecewise linear: the paper's chord is exact, so it meets the oracle's bisection
    sc = idm.load_scene({"camera": {"eye": [0, -3, 2], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                    "resolution": [24, 24]},
                         "objects": [{"surface": "plane", "size": [2.0, 2.0],
                                      "displacement": {"texture": "noise", "params": {"size": [12, 12], "seed": 3},
                                                       "scale": 0.3, "interpolation": "midpoint4"}}]})
    o, d = sc.camera.rays()
    t = local_trace(sc, o, d)[0]
    ref = brute_force.intersect(sc, o, d, step=texel_length(sc) / 64)
    assert np.array_equal(np.isfinite(t), ref.hit)
    assert np.max(np.abs(t[ref.hit] - ref.t[ref.hit])) < 1e-9


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone"])
def test_paper_hits_lie_within_half_a_texel_of_the_oracle(surface):
    # claim: the paper's only error on smooth textures is the chord in the final texel,
    # which stays within half a texel; hit/miss agrees except on crossings thinner
    # than the oracle's step (none on these smooth textures)
    if surface == "sphere":
        sc = sphere()
    else:
        geo = ({"radius": 0.8, "z_min": -1.0, "z_max": 1.0} if surface == "cylinder"
               else {"half_angle_deg": 30.0, "z_min": 0.4, "z_max": 1.8})
        sc = idm.load_scene({"camera": {"eye": [3, -3, 1.5], "look_at": [0, 0, 0.5], "up": [0, 0, 1],
                                        "resolution": [24, 24]},
                             "objects": [{"surface": surface, **geo,
                                          "displacement": {"texture": "noise", "interpolation": "midpoint4",
                                                           "params": {"size": [24, 12], "seed": 4, "smooth": 1},
                                                           "scale": 0.15}}]})
    o, d = sc.camera.rays()
    t = local_trace(sc, o, d)[0]
    ref = brute_force.intersect(sc, o, d, step=texel_length(sc) / 32)
    assert np.sum(np.isfinite(t) != ref.hit) <= 2
    both = np.isfinite(t) & ref.hit
    assert np.max(np.abs(t[both] - ref.t[both])) < 0.5 * texel_length(sc)


def test_paper_rays_through_the_axis_are_split_at_the_pole():
    # lines crossing the axis exactly (a plane containing it): vertical trajectories,
    # u jumping by 1/2 at the pole; the method flags the axis plane and still lands
    # within half a texel of the oracle
    sc = sphere()
    rng = np.random.default_rng(7)
    n = 60
    z0 = rng.uniform(1.02, 1.18, n) * np.where(rng.random(n) < 0.5, 1, -1)
    phi = rng.uniform(0, 2 * np.pi, n)
    el = rng.uniform(-0.6, 0.6, n)
    d = np.stack([np.cos(el) * np.cos(phi), np.cos(el) * np.sin(phi), np.sin(el)], axis=1)
    o = np.stack([np.zeros(n), np.zeros(n), z0], axis=1) - 4.0 * d
    t, u, v, fl, st = local_trace(sc, o, d)
    assert np.all((fl & H.AXIS_PLANE) != 0)
    ref = brute_force.intersect(sc, o, d, step=texel_length(sc) / 32)
    both = np.isfinite(t) & ref.hit
    assert np.sum(np.isfinite(t) != ref.hit) <= 1
    assert np.max(np.abs(t[both] - ref.t[both])) < 0.5 * texel_length(sc)


def test_paper_shadow_probe_does_not_find_its_own_origin():
    # rays leaving surface points (sense +1: only entering the solid counts), as the
    # renderer's shadow rays do: t near 0 would be self-shadowing
    sc = sphere()
    obj = sc.objects[0]
    rng = np.random.default_rng(3)
    n = 400
    u, v = rng.random(n), rng.uniform(0.05, 0.95, n)
    T, Tu, Tv = obj.texture.evaluate(u, v)
    p = obj.surface.displaced(u, v, T)
    nrm = obj.surface.geometric_normal(u, v, T, Tu, Tv)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(np.sum(d * nrm, axis=1, keepdims=True) < 0, -d, d)
    t = paper.trace(obj, None, p, d, np.zeros(n), np.full(n, np.inf), sense=np.ones(n, np.int8))[0]
    assert np.all(~np.isfinite(t) | (t > 1e-3 * texel_length(sc)))


def test_paper_is_deterministic_and_thread_independent():
    sc = sphere(texture="spike", params={"size": [8, 8], "height": 1.0}, scale=0.25, tiles=(8, 4),
                interpolation="bilinear")
    o, d = random_rays(np.random.default_rng(2), 500)
    a = local_trace(sc, o, d)
    b = local_trace(sc, o, d)
    c = local_trace(sc, o, d, threads=1)
    for x, y, z in zip(a, b, c):
        assert np.array_equal(x, y, equal_nan=True) and np.array_equal(x, z, equal_nan=True)


def test_paper_trace_ray_records_the_same_search_as_the_batch_kernel():
    sc = sphere()
    obj = sc.objects[0]
    o, d = random_rays(np.random.default_rng(4), 20, radius=1.05)
    t, u, v, fl, st = local_trace(sc, o, d)
    for k in range(len(o)):
        r = paper.trace_ray(obj, o[k], d[k])
        assert r["t"] == t[k] or (np.isinf(r["t"]) and np.isinf(t[k]))
        assert r["flags"] == fl[k] and r["steps"] == st[k]
        kinds = [e["type"] for e in r["events"]]
        if np.isfinite(t[k]):
            assert kinds[-1] == "hit" and "piece" in kinds


def test_paper_budget_exhaustion_is_flagged():
    sc = sphere()
    obj = sc.objects[0]
    prep = paper.prepare(obj, max_nodes=1)
    o, d = random_rays(np.random.default_rng(0), 50, radius=0.9)
    t, u, v, fl, st = paper.trace(obj, prep, o, d, np.zeros(50), np.full(50, np.inf))
    t_full = paper.trace(obj, None, o, d, np.zeros(50), np.full(50, np.inf))[0]
    flagged = (fl & H.BUDGET_EXHAUSTED) != 0
    assert flagged.sum() >= 10                       # many rays need more than one node
    assert np.all(np.isinf(t[flagged]))              # a stopped search reports a miss ...
    assert np.array_equal(t[~flagged], t_full[~flagged])   # ... and only a stopped one differs


def test_paper_renders_the_papers_scenes_like_minmax():
    # Figures 2/6 (spikes) and 13 (cube), small: same coverage as minmax but for a
    # handful of silhouette pixels, no NaN anywhere in the image
    for name in ("fig6-spikes", "fig13-cube"):
        sc = idm.load_scene(name).with_resolution(24, 24)
        fp = idm.render(sc, method="paper")
        fm = idm.render(sc, method="minmax")
        assert np.all(np.isfinite(fp.image))
        assert np.sum(fp.hit != fm.hit) <= 3
        both = fp.hit & fm.hit
        assert np.median(np.abs(fp.t[both] - fm.t[both])) < 0.1 * texel_length(sc)


def test_every_listed_choice_is_marked_where_the_kernel_makes_it():
    """``idm.search.paper`` lists the choices made where the paper is ambiguous, and says each
    is marked ``CHOICE: (n)`` in the kernel: every number of the list is, and no other."""
    import re
    from pathlib import Path

    listed = [int(n) for n in re.findall(r"^(\d+)\. \*", paper.__doc__, re.M)]
    assert listed == list(range(1, len(listed) + 1)) and len(listed) >= 14
    marked = {int(n) for n in re.findall(r"CHOICE: \((\d+)\)", Path(K.__file__).read_text())}
    assert marked == set(listed)
