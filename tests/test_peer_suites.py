"""Peer test suites, re-implemented here and run on every engine (issue 14).

Each test cites the suite it follows.  The engines come from the registry (``idm.engine``):
IDM ``minmax`` and ``paper``, ``bump`` where the claim holds for the base surface, the
reference mesh (``reference_mesh``) and the brute-force oracle (``brute_force``).  Ray counts
are modest by default; ``IDM_PEER_SCALE=10`` multiplies them.  Every assertion message names
the seed that failed, so ``-k`` plus the seed reproduces it.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

import idm
from harness import engines as harness_engines
from idm.engine import get_engine
from idm.scene import Light

SCALE = max(1, int(os.environ.get("IDM_PEER_SCALE", "1")))
ENGINES = ("minmax", "paper", "bump", "reference_mesh", "brute_force")
assert set(ENGINES) <= set(harness_engines.engine_names())
OPTIONS = {"reference_mesh": {"subdivisions": 2}}
SURFACES = {
    "sphere": {"radius": 1.0},
    "cylinder": {"radius": 1.0, "z_min": -1.0, "z_max": 1.0},
    "cone": {"half_angle_deg": 30.0, "z_min": 0.5, "z_max": 1.5},
}


def engine(name, scene):
    return get_engine(name)(scene, **OPTIONS.get(name, {}))


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_directions(rng, n):
    return unit(rng.normal(size=(n, 3)))


def object_scene(surface, params, height=0.0, translate=(0.0, 0.0, 0.0), rotate=(0.0, 0.0, 0.0),
                 scale=(1.0, 1.0, 1.0), texture=None, size=(16, 8)):
    disp = texture or {"texture": "constant", "params": {"value": float(height), "size": list(size)}}
    obj = {"surface": surface, **params, "translate": list(map(float, translate)),
           "rotate_deg": list(map(float, rotate)), "scale": list(map(float, scale)), "displacement": disp}
    t = np.asarray(translate, float)
    far = 10.0 * float(np.max(np.abs(scale))) * 3.0
    return idm.load_scene({"name": f"peer-{surface}",
                           "camera": {"eye": (t + [0.0, 0.0, far]).tolist(), "look_at": t.tolist(),
                                      "up": [0.0, 1.0, 0.0], "resolution": [4, 4]},
                           "objects": [obj]})


def inside_points(surface, params, rng, n):
    """Random local points strictly inside the convex solid of a constant-height-0 surface."""
    if surface == "sphere":
        p = random_directions(rng, n) * (0.8 * rng.random((n, 1)) ** (1 / 3))
        return p * params["radius"]
    z = rng.uniform(0.2, 0.8, n) * (params["z_max"] - params["z_min"]) + params["z_min"]
    r = params["radius"] if surface == "cylinder" else z * math.tan(math.radians(params["half_angle_deg"]))
    phi = rng.uniform(0, 2 * np.pi, n)
    rho = 0.8 * r * np.sqrt(rng.random(n))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


# --------------------------------------------------------------------------- pbrt-v4 reintersection
# pbrt-v4 src/pbrt/shapes_test.cpp, TestReintersectConvex (Sphere/Cylinder/... Reintersect): random
# shapes with radius 10^U(-4, 4) under random transforms, ray origins with coordinates 10^U(-8, 8)
# aimed into the shape; from each hit, rays spawned into the outward hemisphere must not hit the
# (convex) shape again, and a ray spawned toward a point of the shape must not hit before it.

def random_shape(seed):
    rng = np.random.default_rng(seed)
    surface = ("sphere", "cylinder", "cone")[seed % 3]
    params = dict(SURFACES[surface])
    size = 10 ** rng.uniform(-4, 4)
    if "radius" in params:
        params["radius"] = size
    if surface != "sphere":
        params["z_min"], params["z_max"] = (size * params["z_min"], size * params["z_max"])
    scale = 10 ** rng.uniform(-4, 4, 3) * rng.choice([-1.0, 1.0], 3)
    translate = rng.choice([-1.0, 1.0], 3) * 10 ** rng.uniform(-8, 8, 3)
    rotate = rng.uniform(-200, 200, 3)
    return rng, surface, params, scale, translate, rotate


def hits_into_shape(name, scene, surface, params, rng, n):
    obj = scene.objects[0]
    target = obj.transform.to_world(inside_points(surface, params, rng, n))
    origin = rng.choice([-1.0, 1.0], (n, 3)) * 10 ** rng.uniform(-8, 8, (n, 3))
    d = unit(target - origin)
    eng = engine(name, scene)
    hits = eng.first_hits(origin, d)
    return eng, hits.take(np.flatnonzero(hits.hit)), target


# the spread of scales, as pbrt's test: per-axis scale over 8 decades makes ellipsoids 1e8 times
# flatter than wide; `reintersection_cases` keeps the shapes every engine can represent (below)
REINTERSECT_SEEDS = range(12 * SCALE)


def representable(name, scene):
    """Whether an engine can hold the shape at all: Embree's float32 and the oracle's marching
    step have a resolution relative to the object's largest extent.  For the mesh the limit is
    the dihedral angle between neighbouring facets: an axis ratio a turns a grid step of
    2 pi / 128 into up to a * 2 pi / 128 at the tips of the flattened section, and the mesh's
    shadow offset (4 float32 ulps along one facet's normal, ``reference_mesh.tolerances``) does
    not lift a ray leaving a sharp edge clear of the other facet (measured: axis ratio 1.6e3,
    cone seed 20, every outward ray from one edge point re-hit).  Ratio < 16 keeps the facet
    angles below ~45 degrees."""
    s = np.abs(scene.objects[0].transform.scale)
    if name == "reference_mesh":
        return s.max() / s.min() < 16.0
    if name == "brute_force":
        return s.max() / s.min() < 1e3
    return True


@pytest.mark.parametrize("name", ENGINES)
def test_pbrt_reintersection_from_hits_on_random_convex_shapes(name):
    checked = 0
    for seed in REINTERSECT_SEEDS:
        rng, surface, params, scale, translate, rotate = random_shape(seed)
        scene = object_scene(surface, params, 0.0, translate, rotate, scale)
        if not representable(name, scene):
            continue
        try:
            eng, hits, _ = hits_into_shape(name, scene, surface, params, rng, 24)
        except ValueError as exc:           # the oracle refuses a march longer than its budget
            assert name == "brute_force" and "march" in str(exc), (name, seed, exc)
            continue
        if len(hits) == 0:
            continue
        checked += len(hits)
        n = hits.normal
        for k, w in enumerate(random_directions(rng, 6)):
            out = np.sum(n * w, axis=1) > 1e-3              # the outward hemisphere at each hit
            if not np.any(out):
                continue
            blocked = eng.occluded(hits.take(np.flatnonzero(out)), Light("directional", -w, 1.0)).blocked
            assert not np.any(blocked), (f"{name} seed {seed} ({surface}, scale {scale}, translate {translate}): "
                                         f"{int(blocked.sum())} of {int(out.sum())} outward rays re-hit the shape")
        # toward a point just inside the solid: the open chord crosses nothing
        # 1e-3 of the solid's thinnest extent (its base size times its smallest scale factor) inside,
        # when that is far above the rounding of coordinates there (else no point is "just inside")
        j = rng.integers(len(hits))
        thin = scene.objects[0].surface.length_scale() * float(np.min(np.abs(scale)))
        p2 = hits.position[j] - 1e-3 * thin * n[j]
        resolution = 1e6 * np.finfo(float).eps * float(np.max(np.abs(hits.position[j])))
        if name == "reference_mesh":        # Embree's float32, at the mesh's extent (reference_mesh.tolerances)
            from reference_mesh.tolerances import float32_ulp

            extent = float(np.max(np.abs(hits.position - scene.objects[0].transform.translate)))
            resolution = max(resolution, 64 * float32_ulp(extent))
        if not 1e-3 * thin > resolution:
            continue
        others = np.flatnonzero(np.linalg.norm(hits.position - p2, axis=1) > 1e-2 * thin)
        if others.size:
            blocked = eng.occluded(hits.take(others), Light("point", p2, 1.0)).blocked
            assert not np.any(blocked), (f"{name} seed {seed} ({surface}): {int(blocked.sum())} of {others.size} "
                                         f"chords toward a point just inside hit the shape first")
    assert checked >= 20, f"{name}: only {checked} hits to check"


# --------------------------------------------------------------------------- Embree verify
# Embree tutorials/verify/verify.cpp, "watertight_*" tests: a sphere placed far from the origin,
# rays from inside it in random directions must all hit it (Embree allows no miss for its robust
# mode's watertight primitives).  Here the sphere is displaced; rays start inside its inner bound.

FAR = np.array([148376.0, 1234.0, -223423.0])


@pytest.mark.parametrize("name", ENGINES)
def test_embree_watertight_displaced_sphere_far_from_the_origin(name):
    n = {"brute_force": 400}.get(name, 20000) * SCALE
    seed = 7
    rng = np.random.default_rng(seed)
    tex = {"texture": "noise", "params": {"size": [32, 16], "seed": 5, "smooth": 1}, "scale": 0.2}
    scene = object_scene("sphere", {"radius": 1.0}, translate=FAR, texture=tex)
    t_lo, _ = scene.objects[0].height_bounds
    inner = 1.0 + (0.0 if name == "bump" else t_lo)
    o = FAR + random_directions(rng, n) * (0.9 * inner * rng.random((n, 1)) ** (1 / 3))
    d = random_directions(rng, n)
    hits = engine(name, scene).first_hits(o, d)
    misses = int(np.count_nonzero(~hits.hit))
    allowed = 2e-5 * n if name == "reference_mesh" else 0
    assert misses <= allowed, f"{name} seed {seed}: {misses} of {n} rays from inside escaped"


# --------------------------------------------------------------------------- Mitsuba test_sphere
# Mitsuba 3 src/shapes/tests/test_sphere.py: test03_ray_intersect (a 21 x 21 grid of axis-parallel
# rays hits iff it passes within the radius), test04_differentiable_surface_interaction_ray_forward
# (derivatives against finite differences) and the frame at the poles.

@pytest.mark.parametrize("name", ENGINES)
def test_mitsuba_axis_parallel_ray_grid_hits_within_the_radius(name):
    c, R = 0.1, 2.0
    centre = np.array([3.0, -1.0, 0.5])
    scene = object_scene("sphere", {"radius": R}, c, translate=centre)
    r = R + (0.0 if name == "bump" else c)
    g = np.linspace(-1.1, 1.1, 21) * r
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    for axis in range(3):
        o = np.zeros((len(x), 3))
        a, b = [k for k in range(3) if k != axis]
        o[:, a], o[:, b], o[:, axis] = x, y, -10.0 * r
        d = np.zeros_like(o)
        d[:, axis] = 1.0
        hits = engine(name, scene).first_hits(o + centre, d)
        expect = x * x + y * y < r * r
        assert np.array_equal(hits.hit, expect), f"{name} axis {axis}: {np.flatnonzero(hits.hit != expect)}"
        cos_in = np.sqrt(np.where(expect, r * r - x * x - y * y, 0.0)) / r
        t_true = 10.0 * r - r * cos_in
        if name == "reference_mesh":
            # inscribed: at most the depth of a grid cell's diagonal chord below the sphere
            # (128 steps per axis here, grid.MIN_AXIS_STEPS), seen along the ray: / cos(incidence)
            depth = r * (1 - np.cos(np.sqrt(2) * np.pi / 128))
            tol = depth / np.maximum(cos_in, 1e-12)
        else:
            tol = np.full_like(cos_in, 1e-9 * r)
        bad = np.abs(hits.t - t_true) > tol
        assert not np.any(bad & expect), (name, axis, np.max(np.abs(hits.t - t_true)[expect]))


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone", "plane"])
def test_mitsuba_surface_derivatives_match_finite_differences(surface):
    params = SURFACES.get(surface, {"size": [2.0, 2.0]})
    tex = {"texture": "noise", "params": {"size": [12, 6], "seed": 3, "smooth": 1}, "scale": 0.1,
           "interpolation": "bicubic"}
    obj = object_scene(surface, params, texture=tex).objects[0]
    s = obj.surface
    rng = np.random.default_rng(11)
    u, v = rng.uniform(0.05, 0.95, 200), rng.uniform(0.1, 0.9, 200)
    h = 1e-6

    def P(u, v):
        return s.displaced(u, v, obj.texture(u, v))

    T, T_u, T_v = obj.texture.evaluate(u, v)
    N = s.N(u, v)
    P_u = s.S_u(u, v) + T_u[:, None] * N + T[:, None] * s.N_u(u, v)
    P_v = s.S_v(u, v) + T_v[:, None] * N + T[:, None] * s.N_v(u, v)
    fd_u = (P(u + h, v) - P(u - h, v)) / (2 * h)
    fd_v = (P(u, v + h) - P(u, v - h)) / (2 * h)
    # central differences: O(h^2) truncation plus rounding eps |P| / h ~ 1e-10
    scale = max(1.0, float(np.max(np.linalg.norm(P_u, axis=1))))
    assert np.max(np.linalg.norm(fd_u - P_u, axis=1)) <= 1e-6 * scale, surface
    assert np.max(np.linalg.norm(fd_v - P_v, axis=1)) <= 1e-6 * scale, surface


@pytest.mark.parametrize("name", ["minmax", "paper", "brute_force"])
def test_mitsuba_hit_normals_match_finite_difference_normals(name):
    tex = {"texture": "noise", "params": {"size": [12, 6], "seed": 3, "smooth": 1}, "scale": 0.1,
           "interpolation": "bicubic"}
    scene = object_scene("sphere", {"radius": 1.0}, texture=tex)
    rng = np.random.default_rng(2)
    n = 200
    target = random_directions(rng, n) * 0.3
    o = random_directions(rng, n) * 4.0
    hits = engine(name, scene).first_hits(o, unit(target - o))
    assert hits.hit.all()
    obj = scene.objects[0]
    u, v = hits.uv[:, 0], hits.uv[:, 1]
    h = 1e-6

    def P(u, v):
        return obj.surface.displaced(u, v, obj.texture(u, v))

    fd = np.cross((P(u + h, v) - P(u - h, v)), (P(u, v + h) - P(u, v - h)))
    fd = unit(fd) * np.sign(np.sum(fd * obj.surface.N(u, v), axis=1))[:, None]
    angle = np.degrees(np.arccos(np.clip(np.sum(fd * hits.normal, axis=1), -1, 1)))
    assert angle.max() <= 1e-3, f"{name}: normal off the finite-difference normal by {angle.max():.3g} deg"


@pytest.mark.parametrize("name", ENGINES)
@pytest.mark.parametrize("texture", ["constant", "noise"])
def test_mitsuba_frame_is_well_defined_at_the_poles(name, texture):
    # constant height: the pole is a regular point, the normal is the axis.  A noise texture
    # whose pole row varies in u makes the pole a segment of the axis (P(u, 1) differs with u),
    # where the normal is legitimately sideways: there only a finite unit frame is asked for.
    tex = ({"texture": "constant", "params": {"value": 0.1}} if texture == "constant"
           else {"texture": "noise", "params": {"size": [16, 8], "seed": 1}, "scale": 0.1})
    scene = object_scene("sphere", {"radius": 1.0}, texture=tex)
    o = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, -5.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    hits = engine(name, scene).first_hits(o, d)
    assert hits.hit.all(), name
    for field in ("position", "normal", "shading_normal", "uv"):
        assert np.all(np.isfinite(getattr(hits, field))), (name, field)
    np.testing.assert_allclose(np.linalg.norm(hits.normal, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(hits.shading_normal, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(hits.uv[:, 1], [1.0, 0.0], atol=1e-6)
    if texture == "constant":
        # the mesh's pole facets tilt by up to one grid step in v (pi / 128 here): its facet normal
        # is that far off the axis; every other engine's normal is the axis
        atol = np.pi / 128 if name == "reference_mesh" else 1e-6
        np.testing.assert_allclose(hits.normal, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], atol=atol, err_msg=name)
        np.testing.assert_allclose(hits.position[:, 2], [1.1 if name != "bump" else 1.0,
                                                         -1.1 if name != "bump" else -1.0], rtol=1e-9)


# --------------------------------------------------------------------------- trimesh test_ray
# trimesh tests/test_ray.py: test_rps / test_contain... and "rays aimed at mesh vertices": a ray
# aimed exactly at a vertex returns exactly one hit, at that vertex; and results do not change
# when the scene is scaled (there by 1e4, with the tolerances following the scale).

@pytest.mark.parametrize("name", ENGINES)
def test_trimesh_rays_aimed_at_grid_vertices_hit_there(name):
    import reference_mesh

    tex = {"texture": "noise", "params": {"size": [12, 6], "seed": 4, "smooth": 1}, "scale": 0.15}
    scene = object_scene("sphere", {"radius": 1.0}, texture=tex, translate=(0.5, -0.2, 0.1))
    mesh = reference_mesh.build(scene, 1)
    verts = mesh.objects[0].vertices
    rng = np.random.default_rng(9)
    eye = np.array([0.3, -4.0, 1.5]) + [0.5, -0.2, 0.1]
    normals = scene.objects[0].transform.normal_to_world(
        scene.objects[0].surface.N(mesh.objects[0].uv[:, 0], mesh.objects[0].uv[:, 1]))
    facing = np.flatnonzero(np.sum(normals * unit(eye - verts), axis=1) > 0.3)
    pick = rng.choice(facing, size=min(200, facing.size), replace=False)
    target = verts[pick]
    d = unit(target - eye)
    o = np.broadcast_to(eye, d.shape).copy()
    if name == "bump":
        return                  # the base sphere holds no displaced vertex
    eng = get_engine(name)(scene, **({"mesh": mesh} if name == "reference_mesh" else OPTIONS.get(name, {})))
    hits = eng.first_hits(o, d)
    assert hits.hit.all(), f"{name}: {int((~hits.hit).sum())} rays at vertices missed"
    dist = np.linalg.norm(hits.position - target, axis=1)
    length = np.linalg.norm(target - eye, axis=1)
    texel = 2 * np.pi / 12                      # the texture's u texel at the equator (world units)
    if name == "paper":
        # the paper's final chord: hits up to about half a texel off, occasionally late (its
        # documented weakness, idm/search/paper.py); the vertex must be found within that
        assert np.all(hits.t <= length + 0.5 * texel), name
        assert np.median(dist) <= 0.01 * texel and np.mean(dist <= 0.1 * texel) >= 0.95, (name, np.median(dist))
        return
    # the first hit is the vertex (or a point in front of it on a fold): never beyond it
    beyond = hits.t > length * (1 + 1e-9)
    # measured: Embree 4's robust mode lets 1 of these 200 rays aimed exactly at a vertex through
    # the vertex's fan of six triangles (watertight along edges, not at every vertex); the same
    # ray from an origin moved along it hits.  Any other engine: none.
    allowed = 0.01 * len(hits) if name == "reference_mesh" else 0
    assert beyond.sum() <= allowed, f"{name}: {int(beyond.sum())} rays passed through their vertex"
    near = dist <= 1e-6
    assert near.mean() >= 0.9, f"{name}: only {near.mean():.2%} of rays hit their vertex"


@pytest.mark.parametrize("name", ENGINES)
def test_trimesh_results_are_invariant_under_scaling_by_1e4(name):
    tex = {"texture": "noise", "params": {"size": [12, 6], "seed": 6, "smooth": 1}, "scale": 0.15}
    rng = np.random.default_rng(3)
    n = 300
    o = random_directions(rng, n) * 4.0
    d = unit(random_directions(rng, n) * 0.8 - o)
    results = []
    for s in (1.0, 1e4):
        t = dict(tex, scale=0.15 * s)
        scene = object_scene("sphere", {"radius": s}, texture=t)
        results.append(engine(name, scene).first_hits(o * s, d))
    a, b = results
    assert np.array_equal(a.hit, b.hit), f"{name}: {int((a.hit != b.hit).sum())} rays changed hit/miss"
    h = a.hit
    if name == "paper":
        # scaling changes the last bits of the search's boxes; a box edge one ulp across a sample
        # centre changes which samples bound it, hence the final chord (measured: 26 of 300 rays,
        # up to 1.7e-4 relative): the same answer within the paper's own half-texel accuracy
        texel = 2 * np.pi / 12
        assert np.max(np.abs(b.t[h] / 1e4 - a.t[h])) <= 0.5 * texel, name
        assert np.mean(np.abs(b.t[h] / 1e4 - a.t[h]) <= 1e-9 * a.t[h]) >= 0.8, name
        return
    np.testing.assert_allclose(b.t[h], 1e4 * a.t[h], rtol=1e-9, err_msg=name)
    np.testing.assert_allclose(b.uv[h], a.uv[h], atol=1e-9, err_msg=name)
    np.testing.assert_allclose(b.normal[h], a.normal[h], atol=1e-9, err_msg=name)
