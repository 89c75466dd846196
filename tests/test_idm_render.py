"""idm.render / idm.intersect: the public API, shadows, bump mapping, flags, threads."""

import numba
import numpy as np
import pytest

import idm
from harness import brute_force
from idm import hits as H
from idm.search import METHODS, get_method

from harness.measure import accuracy as acc


def _scene(obj, lights=None, resolution=(32, 32), eye=(0.0, -4.0, 1.0)):
    return idm.load_scene({"camera": {"eye": list(eye), "look_at": [0, 0, 0], "up": [0, 0, 1],
                                      "resolution": list(resolution)},
                           "objects": obj if isinstance(obj, list) else [obj],
                           "lights": lights or [{"kind": "point", "position": [3.0, -3.0, 3.0]}]})


def _noise_sphere(interpolation="bilinear", **extra):
    return {"surface": "sphere", "radius": 1.0, **extra,
            "displacement": {"texture": "noise", "params": {"size": [24, 12], "seed": 2, "smooth": 1},
                             "scale": 0.2, "interpolation": interpolation}}


def test_render_frame_has_every_field():
    sc = _scene(_noise_sphere())
    fr = idm.render(sc)
    H_, W_ = 32, 32
    assert fr.hit.shape == (H_, W_) and fr.image.shape == (H_, W_, 3) and fr.shadow.shape == (H_, W_, 1)
    assert fr.position.shape == (H_, W_, 3) and fr.uv.shape == (H_, W_, 2)
    assert fr.hit.any() and not fr.hit.all()
    for field in (fr.normal, fr.shading_normal):
        assert np.all(np.isfinite(field[fr.hit]))
        np.testing.assert_allclose(np.linalg.norm(field[fr.hit], axis=1), 1.0, atol=1e-12)
    assert np.all(np.isfinite(fr.image))
    for key in ("prepare", "trace", "shadow", "shade", "total"):
        assert fr.stats["timings"][key] >= 0
    assert fr.stats["structure_bytes"] > 0 and fr.stats["engine"] == "idm"
    assert fr.stats["rays_cast"] == H_ * W_ + int(fr.hit.sum())


def test_render_matches_intersect_on_camera_rays():
    sc = _scene(_noise_sphere("bicubic"))
    fr = idm.render(sc)
    o, d = sc.camera.rays()
    h = idm.intersect(sc, o, d)
    assert np.array_equal(fr.hit.ravel(), h.hit)
    assert np.array_equal(fr.t.ravel()[h.hit], h.t[h.hit])


def test_intersect_results_do_not_depend_on_thread_count():
    sc = idm.load_scene(acc.noise_scene("sphere", "bicubic", seed=5))
    rng = np.random.default_rng(0)
    o, d = acc.random_rays(sc, 3000, rng)
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has a single thread")
    a = idm.intersect(sc, o, d, threads=1)
    b = idm.intersect(sc, o, d, threads=2)
    for f in ("t", "uv", "flags", "steps"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@pytest.mark.parametrize("transform", [{}, {"rotate_deg": [30.0, 10.0, -20.0], "scale": [1.4, 0.7, 1.1],
                                            "translate": [0.2, 0.1, -0.3]}])
def test_shadow_rays_never_rehit_a_convex_surface(transform):
    """A sphere with constant displacement is convex: a point facing the light is lit,
    one facing away is shadowed by the body itself -- with no epsilon anywhere."""
    obj = {"surface": "sphere", "radius": 1.0, **transform,
           "displacement": {"texture": "constant", "params": {"value": 0.1, "size": [16, 8]}}}
    sc = _scene(obj, [{"kind": "point", "position": [2.0, -3.0, 2.5]},
                      {"kind": "directional", "direction": [0.3, 1.0, -0.4]}], resolution=(48, 48))
    fr = idm.render(sc)
    hit = fr.hit
    for k, light in enumerate(sc.lights):
        l_dir, _ = light.towards(fr.position[hit])
        cos = np.sum(fr.normal[hit] * l_dir, axis=1)
        clear = np.abs(cos) > 1e-6
        assert not np.any(fr.shadow[hit, k][clear & (cos > 0)])
        assert np.all(fr.shadow[hit, k][clear & (cos < 0)])


def test_shadows_agree_with_brute_force_on_a_cast_shadow():
    """A sphere over a displaced plane: the shadow mask matches the oracle's (started off the
    surface by a generous offset, which only the oracle needs) on all but boundary pixels."""
    sc = idm.load_scene("plane-noise").with_resolution(48, 48)
    fr = idm.render(sc)
    hit = fr.hit.ravel()
    p = fr.position.reshape(-1, 3)[hit]
    n = fr.normal.reshape(-1, 3)[hit]
    light = sc.lights[0]
    l_dir, dist = light.towards(p)
    off = 1e-6 * sc.length_scale()
    ref = brute_force.intersect(sc, p + off * np.sign(np.sum(n * l_dir, 1))[:, None] * n, l_dir,
                                t_min=0.0, t_max=dist)
    mine = fr.shadow.reshape(-1, len(sc.lights))[hit, 0]
    assert mine.sum() > 30
    assert np.mean(mine == ref.hit) >= 0.99


def test_bump_render_is_the_base_surface():
    sc = _scene(_noise_sphere())
    fr = idm.render(sc, shading="bump")
    obj = sc.objects[0]
    x = obj.transform.to_local(fr.position[fr.hit])
    _, _, h = obj.surface.to_uvh(x)
    assert np.max(np.abs(h)) < 1e-12
    T, T_u, T_v = obj.texture.evaluate(fr.uv[fr.hit][:, 0], fr.uv[fr.hit][:, 1])
    np.testing.assert_allclose(fr.shading_normal[fr.hit],
                               obj.surface.blinn_normal(fr.uv[fr.hit][:, 0], fr.uv[fr.hit][:, 1], T_u, T_v),
                               atol=1e-12)
    assert fr.stats["shading"] == "bump" or fr.stats.get("method") == "bump"


def test_bump_equals_idm_for_a_flat_texture():
    for obj in ({"surface": "cylinder", "radius": 0.7, "z_min": -0.8, "z_max": 0.8},
                {"surface": "plane", "size": [2.0, 2.0]}):
        obj = dict(obj, displacement={"texture": "constant", "params": {"value": 0.0, "size": [8, 8]}})
        sc = _scene(obj, eye=(0.5, -3.0, 1.5))
        a, b = idm.render(sc), idm.render(sc, shading="bump")
        assert np.array_equal(a.hit, b.hit)
        np.testing.assert_allclose(a.t[a.hit], b.t[b.hit], atol=1e-9)
        np.testing.assert_array_equal(a.shadow, b.shadow)
        np.testing.assert_allclose(a.image, b.image, atol=1e-9)


def test_flags_mark_the_special_cases():
    sc = idm.load_scene(acc.noise_scene("sphere", "bilinear", seed=1))
    # in a plane through the axis; down onto the north pole; across the equator inside the
    # shell; past the limb (missing the inner bound); from inside the shell
    o = np.array([[0.0, -3.0, 0.5], [0.0, 0.0, 3.0], [0.1, -3.0, 0.3], [2.0, -3.0, 1.0], [0.95, 0.0, 0.0]])
    d = np.array([[0.0, 1.0, 0.0], [1e-3, 0.0, -1.0], [0.0, 1.88, -0.3], [0.0, 1.0, 0.0], [0.0, 1.0, 0.3]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = idm.intersect(sc, o, d)
    names = [set(idm.flag_names(f)) for f in h.flags]
    assert "axis-plane" in names[0]                         # x = 0: a plane through the axis
    assert "pole" in names[1] and "through-axis" not in names[2]
    assert "equator" in names[2] and "seam" not in names[0]
    assert "silhouette" in names[3] or not h.hit[3]
    assert "inside-shell" in names[4]
    cyl = idm.load_scene(acc.noise_scene("cylinder", "bilinear", seed=1))
    h = idm.intersect(cyl, np.array([[0.0, -0.85, 2.0]]), np.array([[0.0, 0.05, -1.0]]))
    assert "open-end" in idm.flag_names(h.flags[0])
    # crossing the seam (y = 0, x > 0) just inside the outer bound (radius 1.15)
    seam = idm.intersect(sc, np.array([[3.0, -0.3, 0.0]]), np.array([[1.149 - 3.0, 0.3, 0.0]]))
    assert "seam" in idm.flag_names(seam.flags[0])


def test_hits_never_have_nan_normals_on_the_poles():
    sc = idm.load_scene(acc.noise_scene("sphere", "bicubic", seed=1))
    o = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0], [1e-12, 0.0, 3.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    h = idm.intersect(sc, o, d)
    assert np.all(h.hit)
    assert np.all(np.isfinite(h.normal)) and np.all(np.isfinite(h.shading_normal))
    assert all(int(f) & H.POLE for f in h.flags)


def test_public_api_rejects_bad_input():
    sc = _scene(_noise_sphere())
    o = np.zeros((3, 3))
    with pytest.raises(ValueError, match="directions"):
        idm.intersect(sc, o, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="origins"):
        idm.intersect(sc, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        idm.intersect(sc, np.full((1, 3), np.nan), np.ones((1, 3)))
    with pytest.raises(ValueError, match="method"):
        idm.intersect(sc, o, np.ones((3, 3)), method="nope")
    with pytest.raises(ValueError, match="tolerance"):
        idm.intersect(sc, o, np.ones((3, 3)), tolerance=0.0)
    with pytest.raises(ValueError, match="t_min"):
        idm.intersect(sc, o, np.ones((3, 3)), t_min=np.zeros(2))
    with pytest.raises(ValueError, match="shading"):
        idm.render(sc, shading="phong")
    h = idm.intersect(sc, np.array([[0.0, -3.0, 0.0]]), np.zeros((1, 3)))
    assert not h.hit[0] and h.t[0] == np.inf and h.object_id[0] == -1


def test_method_registry_interface():
    assert "minmax" in METHODS
    mod = get_method("minmax")
    assert callable(mod.prepare) and callable(mod.trace)
    sc = _scene(_noise_sphere())
    prep = mod.prepare(sc.objects[0])
    assert prep.nbytes > 0
    o = np.array([[0.0, -3.0, 0.1]])
    d = np.array([[0.0, 1.0, 0.0]])
    t, u, v, flags, steps = mod.trace(sc.objects[0], prep, o, d, np.zeros(1), np.full(1, np.inf), 1e-9, None,
                                      np.zeros(1, np.int8))
    assert np.isfinite(t[0]) and 0 <= u[0] < 1 and 0 <= v[0] <= 1 and steps[0] > 0
    with pytest.raises(ValueError, match="method"):
        get_method("unknown")


def test_multiple_objects_take_the_nearest_hit():
    objs = [_noise_sphere(translate=[0.0, 0.0, 0.0]),
            {"surface": "plane", "size": [3.0, 3.0], "translate": [0.0, 0.0, -1.3],
             "displacement": {"texture": "noise", "params": {"size": [16, 16], "seed": 3}, "scale": 0.1}}]
    sc = _scene(objs, eye=(0.0, -4.0, 2.0))
    rng = np.random.default_rng(4)
    o = np.broadcast_to(np.array([0.0, -4.0, 2.0]), (500, 3)).copy()
    d = rng.normal(size=(500, 3)) * 0.3 + np.array([0.0, 1.0, -0.6])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = idm.intersect(sc, o, d)
    ref = brute_force.intersect(sc, o, d)
    assert np.mean(h.hit == ref.hit) >= 0.99
    both = h.hit & ref.hit
    assert np.mean(h.object_id[both] == ref.object_id[both]) >= 0.99
    assert set(np.unique(h.object_id[h.hit])) == {0, 1}


@pytest.mark.parametrize("name", ["fig15-cube-int", "cone-noise", "plane-noise", "cylinder-noise", "fig9-trace"])
def test_any_hit_shadow_search_agrees_with_the_full_search(name):
    """Shadow rays stop at the first proven crossing (``any_hit``; or at a sign change of
    g between a segment's start and its piece's end where g is continuous): the same
    rays are blocked as when the first root is solved for, and t stays inside the
    segment."""
    from idm.engine import get_engine
    from idm.search.render import _leaving_sense

    sc = idm.load_scene(name).with_resolution(40, 40)
    eng = get_engine("minmax")(sc)
    o, d = sc.camera.rays()
    h = eng.first_hits(o, d)
    sub = h.take(np.flatnonzero(h.hit))
    l_dir, dist = sc.lights[0].towards(sub.position)
    sense = _leaving_sense(sub.normal, l_dir)
    zeros = np.zeros(len(sub))
    t_full = eng.nearest(sub.position, l_dir, zeros, dist, sub.object_id, sense)[0]
    t_any, _, _, _, steps_any = eng.nearest(sub.position, l_dir, zeros, dist, sub.object_id, sense, any_hit=True)
    assert np.array_equal(np.isfinite(t_any), np.isfinite(t_full))
    blocked = np.isfinite(t_any)
    assert np.all((t_any[blocked] > 0) & (t_any[blocked] <= dist[blocked]))
    if name != "plane-noise":
        assert blocked.any()        # the case exercises blocked rays


@pytest.mark.parametrize("name", ["fig6-spikes", "cylinder-noise", "cone-noise", "plane-noise"])
def test_any_hit_agrees_with_the_full_search_on_rays_through_the_shell(name):
    """Rays from outside aimed near the object's centre (many pass the axis and the
    poles) with a random far end: ``any_hit`` says blocked exactly where the full search
    finds a first root before that end."""
    from idm.engine import get_engine

    sc = idm.load_scene(name)
    eng = get_engine("minmax")(sc)
    obj = sc.objects[0]
    rng = np.random.default_rng(7)
    n = 3000
    centre = obj.transform.to_world(np.zeros((1, 3)))[0]
    o = centre + rng.normal(size=(n, 3)) * 1e-3 + np.array([0.0, 0.0, 3.0])
    o[: n // 2] = centre + rng.normal(size=(n // 2, 3)) * 2.5     # from all around too
    d = centre + rng.normal(size=(n, 3)) * 0.3 - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_max = rng.uniform(0.5, 8.0, n)
    zeros = np.zeros(n)
    t_full = eng.nearest(o, d, zeros, t_max)[0]
    t_any = eng.nearest(o, d, zeros, t_max, any_hit=True)[0]
    assert np.array_equal(np.isfinite(t_any), np.isfinite(t_full))
    blocked = np.isfinite(t_any)
    assert 0.05 < blocked.mean() < 0.95           # both answers are exercised


@pytest.mark.parametrize("name", ["fig6-spikes", "cylinder-noise", "cone-noise", "plane-noise", "fig15-cube-int"])
def test_any_hit_agrees_with_the_full_search_for_either_sense(name):
    """Random rays in and around the shell, each searched with a random sense (as a
    shadow ray leaving its surface outward or inward): ``any_hit`` says blocked exactly
    where the full search, with the same sense, finds a first root."""
    from idm.engine import get_engine

    sc = idm.load_scene(name)
    eng = get_engine("minmax")(sc)
    rng = np.random.default_rng(12)
    n = 5000
    centre = sc.objects[0].transform.to_world(np.zeros((1, 3)))[0]
    o = centre + rng.normal(size=(n, 3)) * 1.2
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_max = rng.uniform(0.05, 4.0, n)
    sense = rng.choice([-1, 1], n).astype(np.int8)
    own = np.zeros(n, np.int64)
    zeros = np.zeros(n)
    t_full = eng.nearest(o, d, zeros, t_max, own, sense)[0]
    t_any = eng.nearest(o, d, zeros, t_max, own, sense, any_hit=True)[0]
    assert np.array_equal(np.isfinite(t_any), np.isfinite(t_full))
    assert 0.02 < np.isfinite(t_any).mean() < 0.98
