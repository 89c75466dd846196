"""Engine-independent properties, checked on every registered engine (``idm.engine``).

Closed forms are the truth here, never another engine:

* a constant-height sphere is a sphere of radius R + c: t from the ray-sphere quadratic;
* a plane with a linear height map is a tilted plane: t from the ray-plane formula;
* a convex surface never shadows a point that faces the light (a shadow ray leaving its
  own surface must not find it again: the self-intersection rule of each engine);
* the one render driver gives every engine's ``Frame.stats`` the same keys.

Bump mapping sees the undisplaced base surface, so its closed form is the base quadric.
"""

from __future__ import annotations

import numpy as np
import pytest

import idm
from harness import engines as harness_engines

ENGINES = harness_engines.engine_names()
# the oracle marches with a step; its t is exact (bisected) but it is slow: small images
RES = [24, 24]


def _options(name):
    return {"reference_mesh": {"subdivisions": 4}}.get(name, {})


def _sphere_scene(height):
    return idm.load_scene({
        "name": "constant-sphere",
        "camera": {"eye": [0.3, -3.5, 0.8], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
                   "fov_y_deg": 40.0, "resolution": RES},
        "objects": [{"surface": "sphere", "radius": 1.0,
                     "displacement": {"texture": "constant", "params": {"value": height, "size": [16, 8]}}}],
        "lights": [{"kind": "point", "position": [2.0, -3.0, 2.5]}],
    })


def _sphere_t(o, d, radius):
    b = np.sum(o * d, axis=1)
    c = np.sum(o * o, axis=1) - radius * radius
    disc = b * b - c
    t = np.full(len(o), np.inf)
    ok = disc >= 0
    t[ok] = -b[ok] - np.sqrt(disc[ok])
    return t


def test_registry_holds_every_engine_with_a_role():
    assert {"minmax", "paper", "bump", "reference_mesh", "brute_force"} <= set(ENGINES)
    assert set(harness_engines.method_names()) == set(idm.search.METHODS)
    with pytest.raises(ValueError, match="engine: expected one of"):
        idm.get_engine("no-such-engine")


@pytest.mark.parametrize("name", ENGINES)
def test_engine_constant_height_sphere_matches_the_closed_form(name):
    c = 0.15
    scene = _sphere_scene(c)
    radius = 1.0 if name == "bump" else 1.0 + c
    frame = idm.engine.render(name, scene, **_options(name))
    o, d = scene.camera.rays()
    t_true = _sphere_t(o, d, radius).reshape(frame.t.shape)
    hit_true = np.isfinite(t_true)
    # coverage: identical away from the silhouette (the mesh is a polyhedron inside the sphere)
    interior = np.isfinite(_sphere_t(o, d, 0.97 * radius)).reshape(frame.t.shape)
    assert np.all(frame.hit[interior]) and not np.any(frame.hit[~hit_true])
    radial = np.linalg.norm(frame.position[interior], axis=1)
    if name == "reference_mesh":
        # vertices on the sphere, so facets lie inside it, at most the depth of a triangle's
        # circumcentre below it: r (1 - cos rho), rho <= half the diagonal of a grid cell,
        # (sqrt 2 / 2) pi / 32 for 16 x 8 texels at k = 4
        depth = radius * (1 - np.cos(np.sqrt(2) * np.pi / 64))
        assert radial.min() >= radius - depth and radial.max() <= radius * (1 + 1e-12)
    else:
        err = np.abs(frame.t[interior] - t_true[interior])
        assert err.max() <= 1e-7, (name, err.max())
        np.testing.assert_allclose(radial, radius, atol=1e-7)


@pytest.mark.parametrize("name", ENGINES)
def test_engine_linear_height_plane_is_the_tilted_plane(name):
    a, b, c0 = 0.2, -0.1, 0.05
    scene = idm.load_scene({
        "name": "tilted-plane",
        "camera": {"eye": [0.2, -2.0, 2.2], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
                   "fov_y_deg": 30.0, "resolution": RES},
        "objects": [{"surface": "plane", "size": [2.0, 2.0],
                     "displacement": {"texture": "linear", "params": {"a": a, "b": b, "c": c0, "size": [8, 8]}}}],
        "lights": [{"kind": "directional", "direction": [0.2, 0.3, -1.0]}],
    })
    frame = idm.engine.render(name, scene, **_options(name))
    o, d = scene.camera.rays()
    # plane z = T(u, v) = a u + b v + c0 with u = x/2 + 1/2, v = y/2 + 1/2 (bump: z = 0)
    if name == "bump":
        n, k = np.array([0.0, 0.0, 1.0]), 0.0
    else:
        n, k = np.array([-a / 2, -b / 2, 1.0]), a / 2 + b / 2 + c0
    t_true = (k - o @ n) / (d @ n)
    x = o + t_true[:, None] * d
    # away from the outermost half texel, where the clamped reconstruction is constant
    inside = (np.abs(x[:, 0]) < 0.8) & (np.abs(x[:, 1]) < 0.8)
    t_true = t_true.reshape(frame.t.shape)
    inside = inside.reshape(frame.t.shape)
    assert inside.sum() > 100 and np.all(frame.hit[inside])
    assert np.max(np.abs(frame.t[inside] - t_true[inside])) <= 1e-7
    # a flat surface lit from above casts no shadow on itself
    assert not np.any(frame.shadow[inside])


@pytest.mark.parametrize("name", ENGINES)
def test_engine_shadow_rays_never_rehit_their_own_convex_surface(name):
    scene = _sphere_scene(0.1)
    frame = idm.engine.render(name, scene, **_options(name))
    light = scene.lights[0]
    l_dir, _ = light.towards(frame.position[frame.hit])
    facing = np.sum(frame.normal[frame.hit] * l_dir, axis=1) > 0.05
    assert facing.sum() > 50
    assert not np.any(frame.shadow[frame.hit][facing, 0]), name
    # ... and the far side of a sphere is shadowed by the sphere itself
    away = np.sum(frame.normal[frame.hit] * l_dir, axis=1) < -0.05
    assert np.all(frame.shadow[frame.hit][away, 0]), name


def test_driver_gives_every_engine_the_same_stats_keys():
    scene = _sphere_scene(0.1).with_resolution(8, 8)
    common = None
    for name in ENGINES:
        stats = idm.engine.render(name, scene, **_options(name)).stats
        keys = {"engine", "engine_name", "timings", "rays_cast", "primary_rays", "shadow_rays", "rays_per_s",
                "steps_mean", "shadow_steps_mean", "peak_rss_bytes", "texture_bytes"}
        assert keys <= set(stats), (name, keys - set(stats))
        assert {"trace", "shadow", "shade", "total"} <= set(stats["timings"])
        assert stats["engine_name"] == name and stats["primary_rays"] == 64
        common = keys if common is None else common & set(stats)
    assert common == keys
