"""The certified reference: triangle bounds, exact refinement with proven bounds, proven shadows.

Independent truths: the exact surface P(u, v) sampled densely (triangle bounds),
closed forms (a constant-height sphere), and the brute-force oracle
(``harness.brute_force``), which shares only the scene model, surfaces and
reconstruction with the reference.  Bounds are derived in
``reference_mesh.tolerances`` and ``reference_mesh.refine``.
"""

from __future__ import annotations

import numpy as np
import pytest

import idm
import reference_mesh
from harness import brute_force
from harness.measure.scenes import interior_rays, noise_scene, random_rays
from reference_mesh import tolerances

SURFACES = ("sphere", "cylinder", "cone", "plane")
INTERPOLATIONS = ("bilinear", "midpoint4", "bicubic")


def small_scene(surface, interpolation, transformed=False, **kw):
    return idm.load_scene(noise_scene(surface, interpolation, size=[12, 6], transformed=transformed, **kw))


@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_triangle_bounds_hold_on_densely_sampled_exact_surfaces_and_are_tight(surface, interpolation):
    scene = small_scene(surface, interpolation, transformed=True)
    obj = scene.objects[0]
    rng = np.random.default_rng(7)
    worst = 0.0
    for k in (1, 2):
        mesh = reference_mesh.build(scene, k).objects[0]
        w = rng.dirichlet([1.0, 1.0, 1.0], size=(len(mesh.faces), 12))            # (m, 12, 3)
        uv = np.einsum("mkc,mcd->mkd", w, mesh.uv[mesh.faces])
        flat = np.einsum("mkc,mcd->mkd", w, mesh.vertices[mesh.faces])
        u, v = uv[..., 0].ravel(), uv[..., 1].ravel()
        if obj.surface.periodic_u:
            u = np.mod(u, 1.0)
        exact = obj.transform.to_world(obj.surface.displaced(u, v, obj.texture(u, v))).reshape(flat.shape)
        dist = np.linalg.norm(exact - flat, axis=-1).max(axis=1)
        assert np.all(dist <= mesh.bound), f"k={k}: a triangle is farther from the surface than its bound"
        worst = max(worst, float(np.max(dist / mesh.bound)))
    if surface == "plane" and interpolation == "midpoint4":
        # piecewise planar: the mesh is the surface, the bound is rounding only
        assert mesh.max_bound < 1e-13 * scene.length_scale()
    else:
        assert worst > 0.4, f"bound loose by more than 2.5x everywhere (best ratio {worst:.2f})"


@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_refined_hits_agree_with_the_oracle_within_their_own_bounds(surface, interpolation):
    scene = small_scene(surface, interpolation, transformed=True)
    rng = np.random.default_rng(3)
    o, d = random_rays(scene, 300, rng)
    hits = reference_mesh.intersect(scene, o, d, subdivisions=1, refine=True)
    step = brute_force.default_step(scene) / 4
    oracle = brute_force.intersect(scene, o, d, step=step)
    proven = ~hits.uncertain
    assert proven.mean() > 0.9
    # the oracle cannot see a crossing within one step of a domain edge: where the two disagree
    # it traces again at a far finer step, and that answer is the truth
    with np.errstate(invalid="ignore"):
        off = hits.hit & oracle.hit & ~(np.abs(hits.t - oracle.t) <= hits.bound)
        suspect = np.flatnonzero(proven & ((hits.hit != oracle.hit) | off))
    assert suspect.size <= 0.02 * len(o)
    if suspect.size:
        oracle.assign(suspect, brute_force.intersect(scene, o[suspect], d[suspect], step=step / 256))
    assert np.all(hits.bound[proven] >= 0) and np.all(np.isinf(hits.bound[~proven]))
    both = proven & hits.hit & oracle.hit
    assert np.array_equal(hits.hit[proven], oracle.hit[proven])
    dt = np.abs(hits.t[both] - oracle.t[both])
    assert np.all(dt <= hits.bound[both]), "a proven hit is farther from the truth than its bound"
    assert np.percentile(dt, 99) <= 1e-8 * scene.length_scale()
    assert np.all(hits.bound[proven & ~hits.hit] == 0.0)


@pytest.mark.parametrize("surface", SURFACES)
def test_refined_hits_lie_on_the_exact_surface_with_its_normal(surface):
    scene = small_scene(surface, "bicubic")
    obj = scene.objects[0]
    o, d = interior_rays(surface, 200, seed=5)
    facet = reference_mesh.intersect(scene, o, d, subdivisions=1, refine=False)
    hits = reference_mesh.intersect(scene, o, d, subdivisions=1, refine=True)
    ok = hits.hit & ~hits.uncertain
    assert ok.mean() > 0.95
    x = obj.transform.to_local(hits.position[ok])
    u, v, h = obj.surface.to_uvh(x)
    T, T_u, T_v = obj.texture.evaluate(u, v)
    assert np.max(np.abs(h - T)) < 1e-10 * scene.length_scale()
    np.testing.assert_allclose(hits.uv[ok], np.stack([u, v], axis=1), atol=1e-12)
    n = obj.transform.normal_to_world(obj.surface.geometric_normal(u, v, T, T_u, T_v))
    assert np.max(np.linalg.norm(hits.normal[ok] - n, axis=1)) < 1e-12
    # the facet normal of the same mesh is visibly off: refinement is what made these exact
    assert np.max(np.linalg.norm(facet.normal[ok] - n, axis=1)) > 1e-3
    assert np.all(np.isnan(facet.bound)) and not facet.uncertain.any()


def test_constant_sphere_closed_form_and_tangent_rays_flagged():
    # T = c on a sphere of radius R is the sphere of radius R + c: closed-form hits; rays at
    # distance R + c -+ delta from the centre hit / miss; exact tangents are their own class
    R, c = 1.0, 0.25
    scene = idm.load_scene({"camera": {"eye": [0, -4, 0], "look_at": [0, 0, 0], "up": [0, 0, 1]},
                            "objects": [{"surface": "sphere", "radius": R,
                                         "displacement": {"texture": "constant",
                                                          "params": {"size": [16, 8], "value": c}}}]})
    r = R + c
    rng = np.random.default_rng(1)
    n = 400
    p = rng.uniform(-0.95, 0.95, n) * r                       # impact parameter
    az = rng.uniform(0, 2 * np.pi, n)
    side = np.stack([np.cos(az), np.zeros(n), np.sin(az)], axis=1)
    o = p[:, None] * side + np.array([0.0, -5.0, 0.0])
    d = np.tile([0.0, 1.0, 0.0], (n, 1))
    hits = reference_mesh.intersect(scene, o, d, subdivisions=1, refine=True)
    t_exact = 5.0 - np.sqrt(r * r - p * p)
    assert hits.hit.all() and not hits.uncertain.any()
    assert np.all(np.abs(hits.t - t_exact) <= hits.bound + 4e-16 * 5)
    assert np.max(np.abs(hits.t - t_exact)) < 1e-12
    # exactly tangent: hit or miss below float64's resolution: the tangency class, its bracket
    # holding the touch point (t = 5)
    from idm.hits import TANGENT

    tangent = reference_mesh.intersect(scene, np.array([[r, -5.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]),
                                       subdivisions=1, refine=True)
    assert tangent.flags[0] & TANGENT and not tangent.uncertain[0]
    assert abs(tangent.t[0] - 5.0) <= tangent.bound[0] < 1e-5
    # clearly outside: a proven miss
    miss = reference_mesh.intersect(scene, np.array([[r + 1e-3, -5.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]),
                                    subdivisions=1, refine=True)
    assert not miss.hit[0] and not miss.uncertain[0] and miss.bound[0] == 0.0


def test_proven_shadows_agree_with_oracle_shadow_rays():
    from harness_support import tiny_scene

    scene = tiny_scene("plane", camera={"resolution": [24, 24]})
    frame = reference_mesh.render(scene, subdivisions=1, refine=True)
    assert frame.stats["refine"] is True
    light = scene.lights[0]
    rows = np.flatnonzero(frame.hit.ravel() & ~frame.uncertain.ravel())
    points = frame.position.reshape(-1, 3)[rows]
    l_dir, dist = light.towards(points)
    proven = ~frame.shadow_uncertain.reshape(-1, 1)[rows, 0]
    assert proven.mean() > 0.9
    start = 1e-6 * scene.length_scale()
    oracle = brute_force.intersect(scene, points, l_dir, t_min=start, t_max=dist,
                                   step=brute_force.default_step(scene) / 4)
    blocked = frame.shadow.reshape(-1, 1)[rows, 0]
    assert blocked[proven].any() and (~blocked[proven]).any()
    assert np.array_equal(blocked[proven], oracle.hit[proven])


def test_frames_carry_bound_and_uncertainty_through_the_cache(tmp_path):
    from harness.cache import FrameCache
    from harness_support import tiny_scene

    scene = tiny_scene("sphere", camera={"resolution": [12, 12]})
    frame = reference_mesh.render(scene, subdivisions=1, refine=True)
    cache = FrameCache(tmp_path)
    assert cache.store("k", frame)
    back = cache.load("k")
    for name in ("bound", "uncertain", "shadow_uncertain"):
        np.testing.assert_array_equal(getattr(back, name), getattr(frame, name))
    assert np.all(np.isfinite(back.bound[back.hit & ~back.uncertain]))


def _local_rays(scene, n, seed):
    """Random rays in the object's frame, their ball stretch, the facet hits and the reach of
    each hit triangle's bound slab (as ``trace._trace`` gives them to ``refine``)."""
    from idm.hits import Hits
    from reference_mesh.refine import scene_fields
    from reference_mesh.rebuild import fill_object

    rng = np.random.default_rng(seed)
    o, d = random_rays(scene, n, rng)
    mesh = reference_mesh.build(scene, 1)
    geom, prim, bu, bv = mesh.tracer().intersect(o, d, 1)
    facets, reach = Hits.empty(n), np.full(n, np.nan)
    sel = np.flatnonzero(geom == 0)
    fill_object(scene.objects[0], mesh.objects[0], facets, sel, prim[sel], bu[sel], bv[sel],
                o[sel], d[sel], reach)
    field = scene_fields(scene)[0]
    obj = scene.objects[0]
    lo_, hi = field.ball_interval(obj.transform.to_local(o), obj.transform.vector_to_local(d))
    return (field, obj.transform.to_local(o), obj.transform.vector_to_local(d),
            np.maximum(lo_, 0.0), hi, facets, reach)


def _check_slope_enclosures(field, o, d, lo, hi, rng):
    """On a random stretch of each ray: the enclosure [low, high] of g' (``_kernels_refine.terms``)
    within [-Lip, Lip] and holding every divided difference of g over 64 sub-steps, up to the
    rounding of g over the sub-step.  Returns (stretches checked, enclosures narrower than Lip)."""
    import reference_mesh._kernels_refine as k
    from reference_mesh.refine import _ray_table

    ob, rays = field.kernel_args(), _ray_table(o, d)
    checked = tight = 0
    for r in np.flatnonzero(lo <= hi):
        ray = tuple(rays[r])
        t = lo[r] + rng.random() * (hi[r] - lo[r])
        span = (hi[r] - lo[r]) * 10.0 ** rng.uniform(-4, -1)
        _, eps_g, lip, span_eff, _, low, high, gd, _ = k.terms(ob, ray, t, span)
        assert -lip <= low <= high <= lip
        if not span_eff > 0:
            continue
        ts = t + np.linspace(0.0, span_eff, 65)
        ge = np.array([k.terms(ob, ray, x, 0.0)[:2] for x in ts])
        h = ts[1] - ts[0]
        slope = np.diff(ge[:, 0]) / h
        noise = (ge[1:, 1] + ge[:-1, 1]) / h
        assert np.all(slope >= low - noise) and np.all(slope <= high + noise), (r, low, high, slope.min(),
                                                                                slope.max())
        checked += 1
        tight += (high - low) < lip
    return checked, tight


@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_the_slope_enclosure_holds_the_divided_differences_of_g(surface, interpolation):
    """The march's proof rests on an enclosure [low, high] of g' over each stretch
    [t, t + span'] (``_kernels_refine.terms``).  Checked against g itself: every divided
    difference of g over 64 sub-steps of the stretch lies in it, up to the rounding of g
    over the sub-step (g is Lipschitz, so each difference is a mean of g' over its sub-step)."""
    scene = small_scene(surface, interpolation, transformed=True)
    field, o, d, lo, hi, facets, reach = _local_rays(scene, 300, 11)
    rng = np.random.default_rng(5)
    checked, tight = _check_slope_enclosures(field, o, d, lo, hi, rng)
    assert checked > 100
    assert tight > 0.3 * checked         # signed, and narrower than the Lipschitz [-Lip, Lip]


def test_march_results_do_not_depend_on_the_thread_count():
    from idm._numba_config import set_threads
    from reference_mesh import refine

    scene = small_scene("sphere", "bicubic", transformed=True)
    field, o, d, lo, hi, facets, reach = _local_rays(scene, 2000, 9)
    rows = np.flatnonzero(facets.hit)
    b, gb = refine._bracket_end(field, o[rows], d[rows], lo[rows], facets.t[rows],
                                reach[rows], hi[rows])
    out = []
    for threads in (1, 2):
        prev = set_threads(threads)
        try:
            out.append(refine.march(field, o[rows], d[rows], lo[rows], hi[rows], b, gb,
                                    refine.GAP_RELATIVE * scene.length_scale()))
        finally:
            set_threads(prev)
    for x, y in zip(*out):
        assert np.array_equal(x, y, equal_nan=True)


def test_the_refinement_kernels_are_in_the_numba_cache_digest():
    """A changed reference kernel must purge stale numba caches like a changed idm kernel."""
    from pathlib import Path

    from idm import _numba_config
    import reference_mesh._kernels_refine as k

    assert Path(k.__file__).resolve() in [f.resolve() for f in _numba_config._kernel_sources()]
    folder = Path(k.__file__).resolve().parent / "__pycache__"
    assert folder in [f.resolve() for f in _numba_config._cache_folders()]


def test_certified_hits_do_not_depend_on_how_the_rays_are_cut():
    """``intersect`` traces, rebuilds and refines in chunks of rays (``trace.TRACE_CHUNK``,
    ``REFINE_CHUNK``): every ray must come out bit for bit the same whichever chunk it is in."""
    from dataclasses import fields

    from reference_mesh import trace

    scene = idm.load_scene("fig6-spikes").with_resolution(256, 256)
    mesh = reference_mesh.build(scene, 1)
    o, d = scene.camera.rays()
    # and as many rays from the eye away from the sphere (cheap misses), in the middle: 2 refine chunks
    half = len(o) // 2
    o = np.concatenate([o[:half], o, o[half:]])
    d = np.concatenate([d[:half], -d, d[half:]])
    assert len(o) >= 2 * trace.REFINE_CHUNK
    whole = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=True, threads=1)
    cut = 20_000                                          # not a multiple of any chunk
    parts = [reference_mesh.intersect(scene, o[s], d[s], mesh=mesh, refine=True, threads=1)
             for s in (slice(0, cut), slice(cut, None))]
    assert 0.15 * len(o) < whole.hit.sum() < 0.5 * len(o) and not whole.uncertain.all()
    for f in fields(whole):
        joined = np.concatenate([getattr(p, f.name) for p in parts])
        assert np.array_equal(getattr(whole, f.name), joined, equal_nan=joined.dtype.kind == "f"), f.name


def test_ray_chunks_cover_the_rays_in_order_with_chunks_no_smaller_than_asked():
    from reference_mesh.trace import ray_chunks

    for n, size in ((0, 8), (5, 8), (8, 8), (15, 8), (16, 8), (100_003, 32_768), (65_536, 32_768)):
        chunks = ray_chunks(n, size)
        assert chunks[0].start == 0 and chunks[-1].stop == n
        assert all(a.stop == b.start for a, b in zip(chunks[:-1], chunks[1:]))
        lengths = [c.stop - c.start for c in chunks]
        assert len(chunks) == 1 or min(lengths) >= size
        assert max(lengths) < 2 * size or len(chunks) == 1


def test_the_answer_does_not_depend_on_the_mesh_density():
    """The mesh only places brackets: the spikes at k = 1 (tips cut off by more than a bracket
    reaches) and k = 2 give the same hits, misses and uncertain pixels, silhouettes included, and
    both brackets hold the same first root; almost nothing is left uncertain."""
    scene = idm.load_scene("fig6-spikes").with_resolution(96, 96)
    a, b = (reference_mesh.render(scene, subdivisions=k) for k in (1, 2))
    assert np.array_equal(a.uncertain, b.uncertain)
    assert a.uncertain.mean() <= 1e-3
    judged = ~a.uncertain
    assert np.array_equal(a.hit[judged], b.hit[judged])
    both = judged & a.hit
    assert np.all(np.abs(a.t[both] - b.t[both]) <= a.bound[both] + b.bound[both])    # the same root
    facet = reference_mesh.render(scene, subdivisions=1, refine=False)
    assert np.count_nonzero(facet.hit != a.hit) > 0      # the facets' silhouettes differ; the proof's do not


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_rays_along_a_spheres_axis_are_proven_and_agree_with_the_oracle(interpolation):
    """Rays parallel to the sphere's axis keep rho and u constant (x, y do not change along
    them): the march neither caps its stretch by the distance to the axis nor pays |grad u|
    for them, so on the axis, within 1e-9 of it and inside the shell they are all proven, and
    their hits agree with the brute-force oracle (which evaluates g at the same x, y) within the
    reported bound plus the oracle's own bisection floor."""
    from harness import brute_force

    scene = small_scene("sphere", interpolation)
    obj = scene.objects[0]
    R, (_, t_hi) = obj.surface.radius, obj.height_bounds
    rng = np.random.default_rng(3)
    rad = np.concatenate([np.zeros(8), 1e-9 * rng.random(8), 1e-5 * rng.random(8),
                          (R + t_hi) * rng.random(16)])
    phi = 2 * np.pi * rng.random(len(rad))
    sgn = np.where(rng.random(len(rad)) < 0.5, -1.0, 1.0)
    o = np.stack([rad * np.cos(phi), rad * np.sin(phi), -sgn * 4 * (R + t_hi)], axis=1)
    d = np.stack([np.zeros(len(rad)), np.zeros(len(rad)), sgn], axis=1)
    o, d = obj.transform.to_world(o), obj.transform.vector_to_world(d)
    hits = reference_mesh.intersect(scene, o, d, subdivisions=1)
    assert not hits.uncertain.any(), np.flatnonzero(hits.uncertain)
    ora = brute_force.intersect(scene, o, d, step=brute_force.default_step(scene) / 16)
    assert np.array_equal(hits.hit, ora.hit)
    both = hits.hit & ora.hit
    assert both.sum() >= 30
    assert np.all(np.abs(hits.t[both] - ora.t[both]) <= hits.bound[both] + 1e-9 * scene.length_scale())


def test_the_slope_enclosure_holds_near_a_spheres_axis():
    """The enclosure of g' with the stretch capped by |d_xy| and the u part scaled by it: rays
    nearly parallel to the axis (|d_xy| from 1e-9 to 1e-2 of |d|) passing near it."""
    from reference_mesh.refine import scene_fields

    scene = small_scene("sphere", "bicubic")
    field = scene_fields(scene)[0]
    R, (_, t_hi) = scene.objects[0].surface.radius, scene.objects[0].height_bounds
    rng = np.random.default_rng(8)
    n = 60
    tilt = 10.0 ** rng.uniform(-9, -2, n)
    phi, psi = 2 * np.pi * rng.random(n), 2 * np.pi * rng.random(n)
    d = np.stack([tilt * np.cos(psi), tilt * np.sin(psi), np.ones(n)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rad = 10.0 ** rng.uniform(-6, -1, n)
    o = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.full(n, -2.0 * (R + t_hi))], axis=1)
    lo, hi = field.ball_interval(o, d)
    checked, _ = _check_slope_enclosures(field, o, d, lo, hi, rng)
    assert checked > 40


def test_rays_tangent_within_float64_are_their_own_class():
    """A sphere of constant height, rays touching it (offsets within 1e-14 of the tangent line,
    where g stays within its rounding floor around the touch): the reference reports the
    tangency class (``idm.hits.TANGENT``, not uncertain) with a bracket holding the closed-form
    touch point; rays 1e-6 off either side are decided, not tangent."""
    from idm.hits import TANGENT

    scene = idm.load_scene(noise_scene("sphere", "bilinear", texture_scale=0.0, offset=0.0))
    R = scene.objects[0].surface.radius
    offs = np.array([0.0, 1e-16, -1e-16, 1e-15, -1e-15, 1e-14, -1e-14, 1e-6, -1e-6])
    o = np.stack([np.full(len(offs), -5.0), R + offs, np.zeros(len(offs))], axis=1)
    d = np.tile([1.0, 0.0, 0.0], (len(offs), 1))
    h = reference_mesh.intersect(scene, o, d, subdivisions=1)
    tangent = (h.flags & TANGENT) != 0
    touching = np.abs(offs) < 1e-13
    assert np.array_equal(tangent, touching)
    assert not h.uncertain.any()
    # the touch at x = 0 (t = 5): inside the reported bracket, which float64's floor makes wide
    assert np.all(h.hit[touching]) and np.all(np.abs(h.t[touching] - 5.0) <= h.bound[touching])
    assert np.all(h.bound[touching] < 1e-5)
    # decided: 1e-6 outside misses, 1e-6 inside hits where the closed form says
    assert not h.hit[-2] and h.hit[-1]
    t_in = 5.0 - np.sqrt(R * R - (R - 1e-6) ** 2)
    assert abs(h.t[-1] - t_in) <= h.bound[-1] + 1e-12


def test_a_tangent_reference_pixel_is_judged_neither_way():
    """compare: where the reference's class is tangent, a test frame's hit and its miss are both
    right (left out of the coverage mismatch), and the pixel is counted apart."""
    from harness.compare import compare
    from idm.hits import TANGENT

    scene = small_scene("sphere", "bilinear").with_resolution(24, 24)
    ref = reference_mesh.render(scene)
    test = idm.render(scene)
    base = compare(test, ref, scene).metrics
    assert base["reference_tangent_pixels"] == 0
    rows, cols = np.nonzero(ref.hit & test.hit & ~ref.uncertain)
    y, x = rows[len(rows) // 2], cols[len(cols) // 2]
    test.hit[y, x] = False                                  # a miss where the reference hits
    missed = compare(test, ref, scene).metrics
    assert missed["coverage_mismatch_pixels"] == base["coverage_mismatch_pixels"] + 1
    ref.flags[y, x] |= TANGENT                              # ... where the reference says tangent
    judged = compare(test, ref, scene).metrics
    assert judged["coverage_mismatch_pixels"] == base["coverage_mismatch_pixels"]
    assert judged["reference_tangent_pixels"] == 1


@pytest.mark.parametrize("surface", SURFACES)
@pytest.mark.parametrize("interpolation", ["bilinear", "bicubic"])
def test_every_stretch_the_march_skips_is_root_free(surface, interpolation):
    """Where ``terms`` lets the march skip a stretch whole (``dom``: the shell, the sphere's polar
    band, the range of T over the cells it can reach), g sampled densely over the stretch inside
    the domain never takes both sure signs: no root is stepped over."""
    import reference_mesh._kernels_refine as k
    from reference_mesh.refine import _ray_table

    scene = small_scene(surface, interpolation, transformed=True)
    field, o, d, lo, hi, facets, reach = _local_rays(scene, 400, 12)
    rng = np.random.default_rng(6)
    ob, rays = field.kernel_args(), _ray_table(o, d)
    skipped = 0
    for r in np.flatnonzero(lo <= hi):
        ray = tuple(rays[r])
        for _ in range(4):
            t = lo[r] + rng.random() * (hi[r] - lo[r])
            span = (hi[r] - lo[r]) * 10.0 ** rng.uniform(-3, 0)
            g, eps_g, lip, span_eff, dom, *_ = k.terms(ob, ray, t, span)
            if not (dom > 0 and dom >= span_eff):
                continue
            ts = t + np.linspace(0.0, min(dom, hi[r] - t), 257)
            vals = np.array([k.terms(ob, ray, x, 0.0) for x in ts], dtype=object)
            gs, es, inside = (np.array([v[i] for v in vals], dtype=float) for i in (0, 1, 8))
            inside = inside.astype(bool)
            assert not (np.any((gs > es) & inside) and np.any((gs < -es) & inside)), (r, t, dom)
            skipped += 1
    assert skipped > 100


@pytest.mark.parametrize("surface", ("sphere", "plane"))           # a periodic and a clamped texture
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_the_dilated_tables_hold_t_and_its_slopes_at_every_point_within_their_radius(surface, interpolation):
    """The march's per-level tables (``_DerivativeTables.cells``: the ranges of T_u, T_v and T
    over the cells within a radius, rounded to float32 upward) against the reconstruction
    sampled at random points: every sample within a level's radius of a cell (rows clamped,
    columns wrapped on a periodic texture) lies inside that cell's ranges."""
    from reference_mesh.refine import _DerivativeTables

    tex = small_scene(surface, interpolation).objects[0].texture
    tables = _DerivativeTables(tex)
    H, W = tex.shape
    rng = np.random.default_rng(11)
    u, v = rng.random(20000), rng.random(20000)
    T, T_u, T_v = (np.asarray(x) for x in tex.evaluate(u, v))
    rows = np.clip(np.floor(v * H - 0.5), -1, H - 1).astype(int) + 1
    cols = np.floor(u * W - 0.5).astype(int)
    cols = cols % W if tex.periodic_u else np.clip(cols, -1, W - 1) + 1
    values = np.stack([-T_u, T_u, -T_v, T_v, -T, T], axis=1)
    checked = 0
    for level, radius in enumerate(list(tables.radii) + [None]):
        for _ in range(24):
            r0, c0 = rng.integers(tables.cells.shape[1]), rng.integers(tables.cells.shape[2])
            dc = np.abs(cols - c0)
            if tex.periodic_u:
                dc = np.minimum(dc, W - dc)
            near = np.ones(len(u), bool) if radius is None else (np.abs(rows - r0) <= radius) & (dc <= radius)
            bound = tables.cells[level, r0, c0].astype(np.float64)
            assert np.all(values[near] <= bound), (level, r0, c0)
            checked += int(near.sum())
    assert checked > 20000
    # not looser than needed: the widest level is the texture's own range of T
    assert np.isclose(-tables.cells[-1, 0, 0, 4], float(np.min(tex.cell_bounds()[0])), rtol=1e-6)


def test_shadow_hints_never_return_the_hit_points_own_triangle(monkeypatch):
    """The mesh's hint for a shadow segment is asked from where the object's largest triangle
    bound plus the float32 shadow offset clears the hit point's tangent plane (and again past a
    hinted triangle's slab thickened by the offset): on
    the spike tile, whose flat floor the mesh tessellates exactly, Embree would otherwise meet the
    triangle through the hit point at t ~ 0, before the segment starts, in every round.  Every
    hint handed to the bracket search lies inside its segment, and the proven shadows stay those
    of the oracle's shadow rays."""
    from reference_mesh import refine as refine_module

    scene = idm.load_scene("fig3-spike-tile").with_resolution(40, 40)
    seen, in_shadows = [], [False]
    bracket_end, shadow_proofs = refine_module._bracket_end, refine_module.shadow_proofs

    def recording_bracket_end(field, o, d, lo, t_mesh, *rest, **kwargs):
        if in_shadows[0]:
            seen.append((np.asarray(lo).copy(), np.asarray(t_mesh).copy()))
        return bracket_end(field, o, d, lo, t_mesh, *rest, **kwargs)

    def flagged_shadow_proofs(*args, **kwargs):
        in_shadows[0] = True
        try:
            return shadow_proofs(*args, **kwargs)
        finally:
            in_shadows[0] = False

    monkeypatch.setattr(refine_module, "_bracket_end", recording_bracket_end)
    monkeypatch.setattr(refine_module, "shadow_proofs", flagged_shadow_proofs)
    frame = reference_mesh.render(scene, subdivisions=1)
    rows = np.flatnonzero(frame.hit.ravel() & ~frame.uncertain.ravel())
    assert rows.size > 500 and seen
    lo = np.concatenate([s[0] for s in seen])
    t_mesh = np.concatenate([s[1] for s in seen])
    assert np.all(t_mesh >= lo), f"{np.count_nonzero(t_mesh < lo)} of {lo.size} hints before their segment"
    assert lo.size < rows.size / 4           # the hints are the blocked segments, not every segment
    light = scene.lights[0]
    points = frame.position.reshape(-1, 3)[rows]
    l_dir, dist = light.towards(points)
    proven = ~frame.shadow_uncertain.reshape(-1, 1)[rows, 0]
    assert proven.all()
    oracle = brute_force.intersect(scene, points, l_dir, t_min=1e-6 * scene.length_scale(), t_max=dist,
                                   step=brute_force.default_step(scene) / 4)
    assert np.array_equal(frame.shadow.reshape(-1, 1)[rows, 0], oracle.hit)


def test_a_ray_table_that_does_not_match_the_rays_is_refused():
    """The march's kernels index the caller's ray table by row without checks: one of another
    length (or layout) is a ValueError, not a read past the end."""
    from reference_mesh import refine as refine_module

    scene = small_scene("sphere", "bilinear")
    field = refine_module.scene_fields(scene)[0]
    o = np.column_stack([np.linspace(-0.5, 0.5, 8), np.zeros(8), np.full(8, -5.0)])
    d = np.tile([0.0, 0.0, 1.0], (8, 1))
    lo, hi = field.ball_interval(o, d)
    good = refine_module._ray_table(o, d)
    status = refine_module.march(field, o, d, lo, hi, table=good)[0]
    assert np.array_equal(status, refine_module.march(field, o, d, lo, hi)[0])
    for bad in (good[:4], np.asfortranarray(good), good.astype(np.float32)):
        with pytest.raises(ValueError, match="table"):
            refine_module.march(field, o, d, lo, hi, table=bad)
