"""Tests of the reference mesh (reference_mesh/): closed forms, convergence, robustness, API.

Reference values are closed forms of the displaced surface (a sphere of radius
R + c, a cylinder whose radius is linear in z, tilted planes, a hyperbolic
paraboloid) or the brute-force tracer ``harness.brute_force``; every bound used
is derived in ``reference_mesh.tolerances``.  Seeds are fixed.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import idm
import reference_mesh
from reference_mesh import tolerances
from harness.measure.mesh_bench import mesh_scene as noise_scene
from harness.measure.scenes import interior_rays
from reference_mesh.trace import shadow_rays


@pytest.fixture(autouse=True)
def texel_lattice_only(monkeypatch):
    """These tests are about the lattice of k steps per texel on small textures: switch off the
    floor of ``grid.MIN_AXIS_STEPS`` steps per axis (tested in test_reliability_reference.py)."""
    monkeypatch.setattr(reference_mesh.grid, "MIN_AXIS_STEPS", 1)


def scene_of(*objects, lights=(), resolution=(16, 16), eye=(0.0, -4.0, 0.0), look_at=(0.0, 0.0, 0.0)):
    return idm.load_scene({
        "camera": {"eye": list(eye), "look_at": list(look_at), "up": [0.0, 0.0, 1.0],
                   "resolution": list(resolution)},
        "objects": list(objects), "lights": list(lights)})


def sphere_rays(n, seed, radius=4.0, spread=1.0):
    """Rays from a sphere of the given radius toward random points within ``spread`` of the origin."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= radius / np.linalg.norm(o, axis=1, keepdims=True)
    target = rng.normal(size=(n, 3))
    target *= (spread * rng.random(n) ** (1 / 3) / np.linalg.norm(target, axis=1))[:, None]
    d = target - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def distance_to_ray(points, origins, directions):
    return np.linalg.norm(np.cross(points - origins, directions), axis=1)


# --------------------------------------------------------------------------- closed forms

@pytest.mark.parametrize("k", [1, 2, 3])
def test_build_sphere_constant_height_within_sagitta(k):
    # T = c on a sphere of radius R is the sphere of radius R + c; every mesh triangle is inscribed
    # in it, so hits lie inside it by at most the largest sagitta of the grid's triangles.
    R, c = 1.0, 0.25
    scene = scene_of({"surface": "sphere", "radius": R,
                      "displacement": {"texture": "constant", "params": {"size": [16, 8], "value": c}}})
    mesh = reference_mesh.build(scene, k)
    r = R + c
    assert np.max(np.abs(np.linalg.norm(mesh.objects[0].vertices, axis=1) - r)) <= 4e-16 * r
    bound = tolerances.sphere_grid_depth_bound(r, mesh.objects[0].u_lines, mesh.objects[0].v_lines)
    o, d = sphere_rays(3000, seed=k, spread=1.0)
    hits = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=False)
    assert hits.hit.all()                                   # every ray aims inside the sphere
    err = r - np.linalg.norm(hits.position, axis=1)
    assert err.min() >= -1e-14                               # inscribed: never outside
    assert err.max() <= bound * (1 + 1e-9)
    assert err.max() > 0.05 * bound                         # the bound is not vacuous
    assert distance_to_ray(hits.position, o, d).max() <= 1e-14
    np.testing.assert_allclose(hits.t, np.linalg.norm(hits.position - o, axis=1), rtol=0, atol=1e-14)


def _cylinder_linear_height():
    R, z0, z1, s = 0.8, -1.0, 1.0, 0.3
    scene = scene_of({"surface": "cylinder", "radius": R, "z_min": z0, "z_max": z1,
                      "displacement": {"texture": "linear", "params": {"size": [12, 6], "b": 1.0}, "scale": s}})
    texture = scene.objects[0].texture

    def radius(u, z):                  # T = s v inside the sample rows, clamped outside: linear in z per cell
        return R + texture(u, (z - z0) / (z1 - z0))
    return scene, radius, (-0.7, 0.7)


def _cone_constant_height():
    alpha, z0, z1, c = math.radians(30.0), 0.4, 1.8, 0.1
    scene = scene_of({"surface": "cone", "half_angle_deg": 30.0, "z_min": z0, "z_max": z1,
                      "displacement": {"texture": "constant", "params": {"size": [12, 6], "value": c}}})

    def radius(u, z):                  # P = S + c N: the cone moved by c along its normal
        return (z + c * math.sin(alpha)) * math.tan(alpha) + c * math.cos(alpha)
    return scene, radius, (0.7, 1.5)


@pytest.mark.parametrize("case", [_cylinder_linear_height, _cone_constant_height])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_build_surface_of_revolution_is_inscribed_polyhedron(case, k):
    # Radius linear in z between grid lines (T linear in v on a cylinder: pieces of cones; T constant
    # on a cone: a cone): each grid cell is a planar isosceles trapezoid, so at angle psi from the
    # middle of a cell of angular width dphi the mesh lies at exactly rho = r(z) cos(dphi/2) / cos(psi).
    scene, radius, (z_lo, z_hi) = case()
    mesh = reference_mesh.build(scene, k)
    rng = np.random.default_rng(10 + k)
    n = 2000
    a, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(z_lo, z_hi, n)
    o = np.stack([3 * np.cos(a), 3 * np.sin(a), z], axis=1)
    d = np.stack([-np.cos(a), -np.sin(a), rng.uniform(-0.1, 0.1, n)], axis=1)
    d += rng.uniform(-0.2, 0.2, (n, 3)) * [1, 1, 0]
    hits = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=False)
    p = hits.position[hits.hit]
    assert hits.hit.mean() > 0.95
    phi = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
    u_lines = mesh.objects[0].u_lines
    cell = np.clip(np.searchsorted(u_lines, phi / (2 * np.pi)) - 1, 0, len(u_lines) - 2)
    dphi = 2 * np.pi * (u_lines[cell + 1] - u_lines[cell])
    psi = phi - np.pi * (u_lines[cell] + u_lines[cell + 1])
    r_z = radius((phi / (2 * np.pi)) % 1.0, p[:, 2])
    rho = np.hypot(p[:, 0], p[:, 1])
    np.testing.assert_allclose(rho, r_z * np.cos(dphi / 2) / np.cos(psi), rtol=0, atol=1e-12)
    bound = tolerances.circle_sagitta(r_z, dphi)
    assert np.all(r_z - rho <= bound * (1 + 1e-9))
    assert np.max((r_z - rho) / bound) > 0.5


@pytest.mark.parametrize("k", [1, 2, 3])
def test_build_plane_linear_texture_is_exact_tilted_plane(k):
    # T = a u + b v + c is reproduced exactly by bilinear interpolation inside the sample range, so the
    # displaced plane is a plane and the mesh lies on it to float64 rounding (also under a transform).
    a, b, c, size = 0.3, -0.2, 0.1, (2.0, 1.5)
    W, H = 10, 8
    scene = scene_of({"surface": "plane", "size": list(size), "rotate_deg": [10.0, 20.0, 30.0],
                      "translate": [1.0, 2.0, 3.0],
                      "displacement": {"texture": "linear", "params": {"size": [W, H], "a": a, "b": b, "c": c}}})
    obj = scene.objects[0]
    rng = np.random.default_rng(k)
    n = 2000
    uv = np.column_stack([rng.uniform(0.5 / W, 1 - 0.5 / W, n), rng.uniform(0.5 / H, 1 - 0.5 / H, n)])
    target = obj.transform.to_world(obj.surface.S(uv[:, 0], uv[:, 1]))
    o = obj.transform.to_world(np.column_stack([rng.uniform(-1, 1, (n, 2)), np.full(n, 3.0)]))
    d = target - o
    hits = reference_mesh.intersect(scene, o, d, subdivisions=k, refine=False)
    assert hits.hit.all()
    local = obj.transform.to_local(hits.position)
    u, v = local[:, 0] / size[0] + 0.5, local[:, 1] / size[1] + 0.5
    inner = (u > 0.5 / W) & (u < 1 - 0.5 / W) & (v > 0.5 / H) & (v < 1 - 0.5 / H)
    assert inner.mean() > 0.9
    np.testing.assert_allclose(local[inner, 2], a * u[inner] + b * v[inner] + c, rtol=0, atol=1e-12)
    assert distance_to_ray(hits.position, o, d / np.linalg.norm(d, axis=1, keepdims=True)).max() <= 1e-12
    np.testing.assert_allclose(hits.height[inner], local[inner, 2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", [1, 2])
def test_build_plane_bilinear_gap_is_quarter_twist(k):
    # T = q u v (hyperbolic paraboloid) against planar triangles: the vertical gap is at most
    # q hu hv / 4 per grid cell (tolerances.bilinear_triangle_gap), reached mid-diagonal: O(h^2).
    q, W, H = 0.8, 8, 8
    scene = scene_of({"surface": "plane", "size": [2.0, 2.0],
                      "displacement": {"texture": "bilinear", "params": {"size": [W, H], "c": q}}})
    rng = np.random.default_rng(20 + k)
    n = 4000
    xy = rng.uniform(-1 + 1 / W, 1 - 1 / H, (n, 2))          # inside the sample centres: bilinear is exact
    o = np.column_stack([xy, np.full(n, 2.0)])
    d = np.tile([0.0, 0.0, -1.0], (n, 1))
    hits = reference_mesh.intersect(scene, o, d, subdivisions=k, refine=False)
    assert hits.hit.all()
    np.testing.assert_allclose(hits.position[:, :2], xy, rtol=0, atol=1e-15)  # vertical rays: only z is off
    u, v = xy[:, 0] / 2 + 0.5, xy[:, 1] / 2 + 0.5
    gap = np.abs(hits.position[:, 2] - q * u * v)
    bound = tolerances.bilinear_triangle_gap(q, 1 / (W * k), 1 / (H * k))
    assert gap.max() <= bound * (1 + 1e-9)
    assert gap.max() > 0.5 * bound


# --------------------------------------------------------------------------- convergence

@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone", "plane"])
def test_intersect_converges_second_order_to_brute_force(surface):
    # The chord error is O(h^2) in the grid step h = texel / k (tolerances): against the brute-force
    # tracer the hit positions must converge at about order 2 in k.  Rays aim well inside the
    # silhouette, so both engines hit the same sheet of surface.
    from harness.brute_force import intersect as brute_force

    scene = noise_scene(surface, size=(12, 6))
    o, d = interior_rays(surface, 300, seed=3)
    reference = brute_force(scene, o, d)
    ks = np.array([1, 2, 4, 8])
    p95 = []
    for k in ks:
        hits = reference_mesh.intersect(scene, o, d, subdivisions=int(k), refine=False)
        both = hits.hit & reference.hit
        assert both.mean() > 0.95
        p95.append(np.percentile(np.linalg.norm(hits.position[both] - reference.position[both], axis=1), 95))
    order = -np.polyfit(np.log(ks), np.log(p95), 1)[0]
    assert order > 1.5, f"{surface}: p95 errors {p95} give order {order:.2f}"


# --------------------------------------------------------------------------- tessellation structure

@pytest.mark.parametrize("surface", ["sphere", "plane"])
@pytest.mark.parametrize("interpolation", ["bilinear", "midpoint4"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_tessellate_triangles_stay_inside_one_texel_cell(surface, interpolation, k):
    # No triangle may straddle a crease (texel edge), so none wraps around the u seam either.
    params = {"radius": 1.0} if surface == "sphere" else {"size": [2.0, 2.0]}
    scene = scene_of({"surface": surface, **params,
                      "displacement": {"texture": "noise", "params": {"size": [6, 4], "seed": 1},
                                       "scale": 0.1, "interpolation": interpolation}})
    m = reference_mesh.build(scene, k).objects[0]
    H, W = scene.objects[0].texture.shape
    xy = m.uv[m.faces] * [W, H] - 0.5                       # (m, 3, 2) texel coordinates
    cell = np.floor(xy.mean(axis=1))
    assert np.all(xy.min(axis=1) >= cell - 1e-9)
    assert np.all(xy.max(axis=1) <= cell + 1 + 1e-9)
    e1, e2 = m.uv[m.faces[:, 1]] - m.uv[m.faces[:, 0]], m.uv[m.faces[:, 2]] - m.uv[m.faces[:, 0]]
    area = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert np.isclose(0.5 * area.sum(), 1.0, rtol=1e-12)    # the triangles tile the uv square exactly


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "plane"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_tessellate_midpoint4_is_linear_on_every_triangle(surface, k):
    # midpoint4 is linear on the four triangles cut by the texel diagonals; if the mesh's edges
    # follow the diagonals (also on the seam and the poles, odd k included), T is linear on every
    # mesh triangle: the reconstruction at any barycentric point equals the vertex interpolation.
    params = {"sphere": {"radius": 1.0}, "cylinder": {"radius": 1.0, "z_min": -1.0, "z_max": 1.0},
              "plane": {"size": [2.0, 2.0]}}[surface]
    scene = scene_of({"surface": surface, **params,
                      "displacement": {"texture": "noise", "params": {"size": [6, 4], "seed": 4},
                                       "interpolation": "midpoint4"}})
    obj = scene.objects[0]
    m = reference_mesh.build(scene, k).objects[0]
    rng = np.random.default_rng(k)
    w = rng.dirichlet([1, 1, 1], len(m.faces))
    uv = np.einsum("mk,mkc->mc", w, m.uv[m.faces])
    np.testing.assert_allclose(obj.texture(uv[:, 0], uv[:, 1]), np.einsum("mk,mk->m", w, m.height[m.faces]),
                               rtol=0, atol=1e-12)


def test_tessellate_midpoint4_k1_has_four_triangles_per_texel():
    scene = scene_of({"surface": "sphere", "radius": 1.0,
                      "displacement": {"texture": "noise", "params": {"size": [8, 4], "seed": 2},
                                       "interpolation": "midpoint4"}})
    m = reference_mesh.build(scene, 1).objects[0]
    H, W = scene.objects[0].texture.shape
    centroid = m.uv[m.faces].mean(axis=1) * [W, H] - 0.5
    cell = np.floor(centroid).astype(int)
    interior = (cell[:, 0] >= 0) & (cell[:, 0] < W - 1) & (cell[:, 1] >= 0) & (cell[:, 1] < H - 1)
    counts = np.bincount(cell[interior, 1] * W + cell[interior, 0], minlength=H * W)
    counts = counts.reshape(H, W)[:H - 1, :W - 1]
    np.testing.assert_array_equal(counts, 4)


def test_tessellate_seam_and_pole_vertices():
    # Seam copies (u = 0 and u = 1) are bit-identical points; pole rows lie exactly on the axis,
    # and rays along the axis (through the pole vertex) do not leak through the triangle fan.
    for interpolation in ("bilinear", "midpoint4"):
        s = scene_of({"surface": "sphere", "radius": 1.0,
                      "displacement": {"texture": "constant", "params": {"size": [16, 8], "value": 0.0},
                                       "interpolation": interpolation}})
        for k in (1, 2, 3):
            mesh = reference_mesh.build(s, k)
            m = mesh.objects[0]
            u, v = m.uv[:, 0], m.uv[:, 1]
            lo, hi = np.flatnonzero(u == 0.0), np.flatnonzero(u == 1.0)
            np.testing.assert_array_equal(v[lo], v[hi])
            np.testing.assert_array_equal(m.vertices[lo], m.vertices[hi])
            pole = (v == 0.0) | (v == 1.0)
            np.testing.assert_array_equal(m.vertices[pole, :2], 0.0)
            hits = reference_mesh.intersect(s, [[0, 0, -3.0], [0, 0, 3.0]], [[0, 0, 1.0], [0, 0, -1.0]], mesh=mesh)
            assert hits.hit.all(), (interpolation, k)
            np.testing.assert_allclose(hits.t, 2.0, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- hits contract

def test_intersect_fills_contract_fields():
    scene = noise_scene("sphere", size=(16, 8))
    obj = scene.objects[0]
    o, d = sphere_rays(500, seed=5, spread=1.6)
    hits = reference_mesh.intersect(scene, o, 3.0 * d, subdivisions=2, refine=False)   # directions need not be unit
    h = hits.hit
    assert 0.2 < h.mean() < 1.0
    np.testing.assert_allclose(np.linalg.norm(hits.normal[h], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(hits.shading_normal[h], axis=1), 1.0, atol=1e-12)
    n_surface = obj.transform.normal_to_world(obj.surface.N(hits.uv[h, 0], hits.uv[h, 1]))
    assert np.all(np.sum(hits.normal[h] * n_surface, axis=1) >= 0)        # oriented to the side of N
    _, blinn, T = idm.shading.surface_attributes(obj, hits.uv[h])
    np.testing.assert_allclose(hits.shading_normal[h], blinn, atol=1e-12)
    assert np.abs(hits.height[h] - T).max() < 0.02                         # vertex interpolation of T
    assert np.all((hits.uv[h] >= 0) & (hits.uv[h] <= 1))
    np.testing.assert_allclose(hits.t[h], np.linalg.norm(hits.position[h] - o[h], axis=1), atol=1e-12)
    assert np.all(hits.flags == 0) and np.all(hits.steps == 1)
    assert np.all(hits.object_id[h] == 0) and np.all(hits.object_id[~h] == -1)
    assert np.all(np.isinf(hits.t[~h])) and np.all(np.isnan(hits.position[~h]))


def test_intersect_nearest_hit_across_objects():
    # A sphere (object 1) above a plane (object 0): vertical rays near the axis meet the sphere
    # first, rays far from it the plane.
    scene = scene_of({"surface": "plane", "size": [4.0, 4.0]},
                     {"surface": "sphere", "radius": 0.5, "translate": [0.0, 0.0, 1.0]})
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-0.3, 0.3, 200), rng.uniform(0.8, 1.8, 200)])
    y = rng.uniform(-0.3, 0.3, 400)
    o = np.column_stack([x, y, np.full(400, 5.0)])
    d = np.tile([0.0, 0.0, -1.0], (400, 1))
    mesh = reference_mesh.build(scene, 2)
    hits = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=False)
    near = np.hypot(x, y) < 0.45
    assert np.all(hits.object_id[near] == 1) and np.all(hits.object_id[np.abs(x) > 0.8] == 0)
    o1 = mesh.objects[1]
    bound = tolerances.sphere_grid_depth_bound(0.5, o1.u_lines, o1.v_lines)
    radial = 0.5 - np.linalg.norm(hits.position[near] - [0.0, 0.0, 1.0], axis=1)
    assert np.all((radial >= -1e-15) & (radial <= bound * (1 + 1e-9)))
    assert np.all(hits.position[near, 2] > 1.0)             # the upper side: the nearest of the two
    np.testing.assert_allclose(hits.position[np.abs(x) > 0.8, 2], 0.0, atol=1e-15)


def test_render_shadow_across_objects():
    # A point light above the sphere: plane points under it are in its shadow, distant ones are lit,
    # and the sphere's own lit cap is not shadowed by itself.
    scene = scene_of({"surface": "plane", "size": [4.0, 4.0]},
                     {"surface": "sphere", "radius": 0.5, "translate": [0.0, 0.0, 1.0]},
                     lights=[{"kind": "point", "position": [0.0, 0.0, 4.0]}],
                     resolution=(96, 96), eye=(0.0, -3.5, 3.0), look_at=(0.0, 0.0, 0.3))
    frame = reference_mesh.render(scene, subdivisions=2)
    p, obj, shadow = frame.position, frame.object_id, frame.shadow[..., 0]
    r = np.hypot(p[..., 0], p[..., 1])
    under = (obj == 0) & (r < 0.3)
    far = (obj == 0) & (r > 1.2)
    assert under.sum() > 10 and far.sum() > 100
    assert shadow[under].all() and not shadow[far].any()
    cap = (obj == 1) & (p[..., 2] > 1.2)
    assert cap.sum() > 10 and not shadow[cap].any()
    assert not shadow[~frame.hit].any()
    lit = (obj == 0) & ~shadow
    assert np.all(frame.image[under] < frame.image[lit].min(axis=0) + 1e-12)


@pytest.mark.parametrize("scale, shift", [(1e-3, 0.0), (1.0, 0.0), (1e3, 0.0), (1.0, 1e4), (1e-2, 30.0)])
def test_shadow_rays_never_rehit_convex_mesh(scale, shift):
    # pbrt's claim, here for the float32 offset: a ray leaving a face of a convex mesh toward its
    # outside never meets the mesh again, whatever the object's size and distance from the origin;
    # toward the inside it always does (the mesh is closed).
    scene = scene_of({"surface": "sphere", "radius": 1.0, "scale": scale,
                      "translate": [shift, -shift, 0.5 * shift],
                      "displacement": {"texture": "constant", "params": {"size": [24, 12], "value": 0.0}}})
    mesh = reference_mesh.build(scene, 1)
    o, d = sphere_rays(4000, seed=11, spread=0.9)
    centre = np.array([shift, -shift, 0.5 * shift])
    hits = reference_mesh.intersect(scene, centre + scale * o, d, mesh=mesh, refine=False)
    assert hits.hit.all()
    tracer = mesh.tracer()
    rng = np.random.default_rng(12)
    for kind in ("point", "directional"):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        light = idm.Light(kind, centre + 3 * scale * a if kind == "point" else -a, 1.0)
        origins, directions, tfar = shadow_rays(light, hits.position, hits.normal, tracer.offset)
        blocked = tracer.occluded(origins, directions, tfar)
        towards = np.sum(hits.normal * light.towards(hits.position)[0], axis=1)
        assert np.count_nonzero(towards > 0) > 100 and np.count_nonzero(towards < 0) > 100
        assert not blocked[towards > 0].any(), f"{kind}: {np.count_nonzero(blocked[towards > 0])} self-hits"
        assert blocked[towards < 0].all()
    assert tracer.offset == tolerances.shadow_offset(tracer.extent)
    assert tracer.extent <= 1.01 * scale                     # recentred: the shift does not count


def test_render_thread_count_invariant():
    scene = idm.load_scene("plane-noise").with_resolution(256, 160)        # several ray chunks
    mesh = reference_mesh.build(scene, 1)
    a = reference_mesh.render(scene, mesh=mesh, threads=1)
    b = reference_mesh.render(scene, mesh=mesh, threads=2)
    for name in ("hit", "t", "position", "normal", "shading_normal", "uv", "height", "object_id",
                 "flags", "steps", "shadow", "image"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_render_reports_stats():
    scene = idm.load_scene("cone-noise").with_resolution(32, 32)
    mesh = reference_mesh.build(scene, 2)
    assert mesh.stats["triangles"] == mesh.n_triangles == sum(len(m.faces) for m in mesh.objects)
    assert mesh.stats["bytes"] == mesh.nbytes > 0 and mesh.stats["build_seconds"] > 0
    tm = mesh.objects[0].to_trimesh()
    assert tm.vertices.shape == mesh.objects[0].vertices.shape and len(tm.faces) == len(mesh.objects[0].faces)
    frame = reference_mesh.render(scene, mesh=mesh, threads=1, refine=False)
    st = frame.stats
    assert set(st["timings"]) >= {"tessellate", "bvh_build", "trace", "shadow", "shade", "total"}
    assert st["primary_rays"] == 32 * 32 and st["rays_cast"] == 32 * 32 + st["shadow_rays"]
    assert st["shadow_rays"] == frame.hit.sum() * len(scene.lights)
    assert st["rays_per_s"] > 0 and st["peak_rss_bytes"] > 0
    assert st["triangles"] == mesh.n_triangles and st["bytes"] == mesh.nbytes
    assert frame.image.shape == (32, 32, 3) and frame.shadow.shape == (32, 32, 1)


# --------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("k", [0, -1, 1.5, True, "2"])
def test_build_rejects_bad_subdivisions(k):
    scene = noise_scene("plane", size=(4, 4))
    with pytest.raises(ValueError, match="subdivisions: expected an integer >= 1"):
        reference_mesh.build(scene, subdivisions=k)
    with pytest.raises(ValueError, match="subdivisions"):
        reference_mesh.render(scene, subdivisions=k)


@pytest.mark.parametrize("o_shape, d_shape", [((5, 3), (4, 3)), ((5, 2), (5, 2)), ((3,), (3,))])
def test_intersect_rejects_mismatched_shapes(o_shape, d_shape):
    scene = noise_scene("plane", size=(4, 4))
    with pytest.raises(ValueError, match=rf"got {re.escape(str(o_shape))} and {re.escape(str(d_shape))}"):
        reference_mesh.intersect(scene, np.zeros(o_shape), np.ones(d_shape), subdivisions=1)


def test_intersect_rejects_bad_rays_and_foreign_mesh():
    scene = noise_scene("plane", size=(4, 4))
    with pytest.raises(ValueError, match="non-zero"):
        reference_mesh.intersect(scene, np.zeros((2, 3)), [[0, 0, 1.0], [0, 0, 0]], subdivisions=1)
    with pytest.raises(ValueError, match="finite"):
        reference_mesh.intersect(scene, [[0, 0, math.nan]], [[0, 0, 1.0]], subdivisions=1)
    other = reference_mesh.build(noise_scene("plane", size=(4, 4), seed=2), 1)
    with pytest.raises(ValueError, match="another scene"):
        reference_mesh.intersect(scene, np.zeros((1, 3)), [[0, 0, 1.0]], mesh=other)
    with pytest.raises(ValueError, match="subdivisions=1"):
        reference_mesh.intersect(scene, np.zeros((1, 3)), [[0, 0, 1.0]], subdivisions=2,
                                 mesh=reference_mesh.build(scene, 1))
    with pytest.raises(ValueError, match="threads"):
        reference_mesh.render(scene, subdivisions=1, threads=0)


def test_tessellate_rejects_lines_missing_creases():
    scene = noise_scene("sphere", size=(4, 2))
    obj = scene.objects[0]
    with pytest.raises(ValueError, match="sample centre"):
        reference_mesh.tessellate(obj, np.linspace(0, 1, 5), reference_mesh.axis_grid_lines(2, 1))
    with pytest.raises(ValueError, match="from exactly 0.0 to exactly 1.0"):
        reference_mesh.tessellate(obj, np.linspace(0.1, 1, 5), reference_mesh.axis_grid_lines(2, 1))


def test_tessellate_rejects_lines_across_midpoint4_diagonals():
    # steps of 1/2 texel in u but 1/3 in v: the texel diagonals would cut grid cells off their corners
    scene = noise_scene("plane", size=(4, 4), interpolation="midpoint4")
    with pytest.raises(ValueError, match="do not follow the midpoint4 diagonals"):
        reference_mesh.tessellate(scene.objects[0], reference_mesh.axis_grid_lines(4, 2),
                                  reference_mesh.axis_grid_lines(4, 3))
