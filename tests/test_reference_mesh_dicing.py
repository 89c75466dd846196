"""Mesh density from a dicing rate in pixels: the chosen k meets the rate on screen."""

import math

import numpy as np
import pytest

import idm
import reference_mesh
from reference_mesh.dicing import subdivisions_for_rate


def _scene(res):
    return idm.load_scene("fig6-spikes", overrides={"camera": {"resolution": [res, res]}})


def _projected_edges_px(scene, mesh):
    cam = scene.camera
    Wpx, Hpx = cam.resolution
    tan_half = math.tan(math.radians(cam.fov_y_deg) / 2)
    out = []
    for m in mesh.objects:
        rel = m.vertices - cam.eye
        z = rel @ cam.forward
        px = np.stack([(rel @ cam.right) / z / (tan_half * Wpx / Hpx) * Wpx / 2,
                       (rel @ cam.true_up) / z / tan_half * Hpx / 2], axis=1)
        f = m.faces
        inside = np.all((z[f] > 0) & (np.abs(px[f, 0]) < Wpx / 2) & (np.abs(px[f, 1]) < Hpx / 2), axis=1)
        f = f[inside]
        for a, b in ((0, 1), (1, 2), (2, 0)):
            out.append(np.linalg.norm(px[f[:, a]] - px[f[:, b]], axis=1))
    return np.concatenate(out)


@pytest.mark.parametrize("rate", [2.0, 4.0])
def test_dicing_rate_bounds_projected_edges(rate):
    scene = _scene(128)
    mesh = reference_mesh.build(scene, dicing_rate=rate)
    edges = _projected_edges_px(scene, mesh)
    # grid edges meet the rate to first order; a cell's diagonal is the sum of two edges
    assert edges.max() <= 2 * rate * 1.1
    # and the density is not wastefully high: a k one lower would break the rate somewhere
    k = mesh.stats["subdivisions_per_object"][0]
    if k > 1:
        coarser = reference_mesh.build(scene, subdivisions=k - 1)
        assert _projected_edges_px(scene, coarser).max() > rate


def test_dicing_rate_scales_with_resolution():
    k_lo, px_lo, _ = subdivisions_for_rate(_scene(32), 4.0)
    k_hi, px_hi, clamped = subdivisions_for_rate(_scene(128), 4.0)
    assert not clamped
    assert px_hi[0] == pytest.approx(4 * px_lo[0], rel=1e-9)     # pixel footprint scales with 1/resolution
    assert k_hi[0] >= 3 * k_lo[0]


def test_dicing_rate_render_matches_uniform_mesh_at_same_k():
    scene = _scene(32)
    diced = reference_mesh.render(scene, dicing_rate=3.0, refine=False)
    k = diced.stats["subdivisions_per_object"][0]
    uniform = reference_mesh.render(scene, subdivisions=k, refine=False)
    assert np.array_equal(diced.hit, uniform.hit)
    assert np.array_equal(diced.position[diced.hit], uniform.position[uniform.hit])


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "1px", True])
def test_dicing_rate_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="dicing_rate: expected a positive number of pixels"):
        reference_mesh.build(_scene(16), dicing_rate=bad)


def test_dicing_rate_and_subdivisions_are_exclusive():
    with pytest.raises(ValueError, match="expected one of them"):
        reference_mesh.build(_scene(16), subdivisions=2, dicing_rate=1.0)


# --------------------------------------------------------------------------- dicing to a tolerance

def _closed_mesh(object_mesh):
    """trimesh of one object with coincident vertices merged and zero-area (pole) triangles dropped."""
    import trimesh

    tm = trimesh.Trimesh(object_mesh.vertices, object_mesh.faces, process=False)
    tm.merge_vertices()
    tm.update_faces(tm.nondegenerate_faces())
    tm.remove_unreferenced_vertices()
    return tm


def _boundary_uv(object_mesh, tm):
    """(m, 2, 2) uv of the ends of every edge used by one triangle only."""
    from scipy.spatial import cKDTree

    e = np.sort(tm.edges, axis=1)
    u, c = np.unique(e, axis=0, return_counts=True)
    assert not np.any(c > 2), "non-manifold edges"
    bad = u[c == 1]
    if bad.size == 0:
        return np.zeros((0, 2, 2))
    _, idx = cKDTree(object_mesh.vertices).query(tm.vertices[bad.ravel()])
    return object_mesh.uv[idx].reshape(-1, 2, 2)


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone", "plane"])
@pytest.mark.parametrize("interpolation", ["bilinear", "bicubic", "midpoint4"])
def test_tolerance_dicing_meets_the_tolerance_and_is_crack_free(surface, interpolation):
    from harness.measure.scenes import noise_scene

    spec = noise_scene(surface, interpolation, size=[12, 6])
    spec["objects"][0]["displacement"]["params"]["smooth"] = 0          # uneven: neighbouring levels differ
    scene = idm.load_scene(spec)
    tol = 2e-3 * scene.length_scale()
    mesh = reference_mesh.build(scene, tolerance=tol)
    om = mesh.objects[0]
    assert om.max_bound <= tol and mesh.stats["tolerance"] == tol
    uniform = reference_mesh.build(scene, mesh.stats["per_object"][0]["max_level"])
    # never much more than the uniform grid at the finest level used (the half cells at the domain
    # edges are split like whole ones), and fewer where the levels differ
    assert mesh.n_triangles <= 1.3 * uniform.n_triangles
    tm = _closed_mesh(om)
    uv = _boundary_uv(om, tm)
    if surface == "sphere":
        # the poles of this texture vary in height (a slit on the axis): only pole rows may be open
        assert np.all(np.isin(uv[..., 1], (0.0, 1.0)))
    elif surface == "plane":
        assert np.all(np.any(np.isin(uv, (0.0, 1.0)).all(axis=1), axis=1))
    else:
        assert np.all(np.isin(uv[..., 1], (0.0, 1.0)).all(axis=1))


def test_tolerance_dicing_of_a_sphere_is_watertight_and_rays_from_inside_never_leak():
    scene = idm.load_scene("fig6-spikes")                 # constant pole rows: a closed surface
    mesh = reference_mesh.build(scene, tolerance=1e-3)
    levels = {p["max_level"] for p in mesh.stats["per_object"]}
    assert max(levels) >= 8
    tm = _closed_mesh(mesh.objects[0])
    assert tm.is_watertight and tm.euler_number == 2
    # Embree's own verify style: 10^6 rays from inside the inner bound, random directions, all hit
    obj = scene.objects[0]
    r_in = obj.surface.radius + obj.height_bounds[0]                  # local units
    rng = np.random.default_rng(0)
    n = 1_000_000
    p = rng.normal(size=(n, 3))
    p *= (0.9 * r_in * rng.random(n) ** (1 / 3) / np.linalg.norm(p, axis=1))[:, None]
    o = obj.transform.to_world(p)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    geom, _, _, _ = mesh.tracer().intersect(o, d)
    assert int(np.count_nonzero(geom < 0)) == 0


def test_tolerance_dicing_keeps_unseen_patches_coarse_and_seen_hits_on_needed_patches():
    from reference_mesh import adaptive

    # a plane seen at one corner, no lights: most patches are out of view and stay at level 1
    scene = idm.load_scene({"camera": {"eye": [0.7, 0.7, 0.6], "look_at": [0.85, 0.85, 0.0], "up": [0, 1, 0],
                                       "fov_y_deg": 30.0, "resolution": [32, 32]},
                            "objects": [{"surface": "plane", "size": [2.0, 2.0],
                                         "displacement": {"texture": "noise",
                                                          "params": {"size": [16, 16], "seed": 3},
                                                          "scale": 0.2}}], "lights": []})
    tol = 1e-4
    mesh = reference_mesh.build(scene, tolerance=tol)
    info = mesh.stats["per_object"][0]
    assert info["patches_needed"] < 0.25 * info["patches"]
    obj = scene.objects[0]
    u_lines, v_lines = reference_mesh.object_grid_lines(obj, 1)
    e1 = adaptive.patch_bounds(obj, u_lines, v_lines)
    balls = [adaptive._patch_balls(obj, u_lines, v_lines, e1.ravel())]
    need = adaptive.needed_patches(scene, balls)[0].reshape(e1.shape)
    # every camera ray's exact first hit (certified) lies on a patch the rule kept
    o, d = scene.camera.rays()
    hits = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=True)
    ok = hits.hit & ~hits.uncertain
    assert ok.sum() > 0.9 * len(o)
    iu = np.clip(np.searchsorted(u_lines, hits.uv[ok, 0], side="right") - 1, 0, len(u_lines) - 2)
    iv = np.clip(np.searchsorted(v_lines, hits.uv[ok, 1], side="right") - 1, 0, len(v_lines) - 2)
    assert need[iv, iu].all()
    # and the triangles there meet the tolerance, while the unseen ones are coarse
    assert np.max(mesh.objects[0].bound) > tol


def test_tolerance_dicing_memory_follows_the_triangles_not_the_finest_lattice():
    """A 128 x 128 plane seen through a narrow camera: a few patches at the finest level, the
    rest at level 1.  Numbering the vertices must not allocate over the finest level's lattice
    ((128 x 64 + 1)^2 keys, half a gigabyte as int64), only in proportion to the mesh."""
    import tracemalloc

    from reference_mesh import adaptive

    scene = idm.load_scene({"camera": {"eye": [0.3, 0.3, 0.3], "look_at": [0.3, 0.3, 0.0], "up": [0, 1, 0],
                                       "fov_y_deg": 0.5, "resolution": [8, 8]},
                            "objects": [{"surface": "plane", "size": [2.0, 2.0],
                                         "displacement": {"texture": "noise",
                                                          "params": {"size": [128, 128], "seed": 5},
                                                          "scale": 0.02}}], "lights": []})
    tracemalloc.start()
    try:
        mesh = reference_mesh.build(scene, tolerance=1e-9)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    info = mesh.stats["per_object"][0]
    assert info["max_level"] == adaptive.MAX_LEVEL and info["patches_needed"] < 0.01 * info["patches"]
    lattice_bytes = 8 * (128 * adaptive.MAX_LEVEL + 1) ** 2
    assert peak < 10 * mesh.nbytes + (8 << 20) < lattice_bytes / 8


def test_sorted_unique_is_numpy_unique():
    from reference_mesh.adaptive import _sorted_unique

    rng = np.random.default_rng(4)
    for n in (0, 1, 7, 10_000):
        keys = rng.integers(0, max(1, n // 3), n)
        expected = np.unique(keys)
        got = _sorted_unique(keys.copy())
        assert got.dtype == expected.dtype and np.array_equal(got, expected)


def test_dicing_bench_tolerance_rows_report_the_mesh_they_measured():
    import io

    from harness.measure import dicing_bench

    out = io.StringIO()
    rows = dicing_bench.run(("fig6-spikes",), res=32, rel_tolerance=1e-2, out=out, tolerance_only=True)
    scene = idm.load_scene("fig6-spikes").with_resolution(32, 32)
    eps = 1e-2 * scene.length_scale()
    mesh = reference_mesh.build(scene, tolerance=eps)
    assert [r["scene"] for r in rows] == ["fig6-spikes"] and rows[0]["triangles"] == mesh.n_triangles
    assert 0 < rows[0]["bound"] <= eps and rows[0]["rss"] > 50 * 2**20
    assert "fig6-spikes" in out.getvalue() and "uniform" not in out.getvalue()
