"""harness.compare: each metric measures what its definition says (harness/metrics.py).

Frames come from the reference mesh of tiny scenes and from controlled
perturbations of them (perturbed_frames.perturb), so every expected value is
known in closed form.
"""

import copy
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import harness
import reference_mesh
from harness import metrics as M
from harness.compare import compare
from perturbed_frames import perturb

from harness_support import tiny_scene


@functools.lru_cache(maxsize=None)
def _frame(which="sphere"):
    import reference_mesh

    scene = tiny_scene(which)
    return scene, reference_mesh.render(scene, subdivisions=1)


def frame(which="sphere"):
    scene, f = _frame(which)
    return scene, copy.deepcopy(f)


def test_compare_is_exported_as_harness_compare():
    assert harness.compare is compare


def test_compare_identical_frames_have_zero_error():
    scene, f = frame()
    c = compare(f, copy.deepcopy(f), scene)
    m = c.metrics
    assert m["coverage_mismatch"] == 0 and m["shadow_mismatch"] == 0 and m["object_mismatch"] == 0
    for name in M.METRICS:
        if name == "reference_bound":                    # a facet reference certifies nothing: NaN
            assert math.isnan(m[f"{name}_max"]) and m["reference_certified"] == 0
        elif name != "blinn_vs_geometric_deg":           # Blinn vs facet normal is not zero by design
            assert m[f"{name}_max"] == 0, name
    assert m["image_psnr"] == math.inf
    assert m["image_ssim"] == pytest.approx(1.0)
    assert m["position_error_count"] == f.hit.sum()


def test_compare_position_shift_is_measured_in_world_and_texel_units():
    scene, f = frame()
    d = 1e-3
    c = compare(perturb(f, position=d), f, scene)
    assert c.metrics["position_error_median"] == pytest.approx(d, rel=1e-9)
    assert c.metrics["position_error_max"] == pytest.approx(d, rel=1e-9)
    assert c.metrics["depth_error_max"] == pytest.approx(d, rel=1e-9)
    # texel units: divide by the world texel length at each reference hit
    both = c.masks["both_hit"]
    texel = M.texel_world_length(scene, f.object_id[both], f.uv[both])
    np.testing.assert_allclose(c.maps["position_error_texels"][both], d / texel, rtol=1e-9)


def test_texel_world_length_follows_the_transform():
    scene = tiny_scene("sphere")
    scaled = tiny_scene("sphere", objects={"scale": [2.0, 2.0, 2.0]})
    uv = np.array([[0.3, 0.5], [0.7, 0.25]])
    oid = np.zeros(2, int)
    H, W = scene.objects[0].texture.shape
    base = M.texel_world_length(scene, oid, uv)
    # at the equator: |S_u| = 2 pi R, |S_v| = pi R; the longer side per texel wins
    assert base[0] == pytest.approx(max(2 * np.pi / W, np.pi / H))
    np.testing.assert_allclose(M.texel_world_length(scaled, oid, uv), 2 * base)


def test_uv_error_wraps_on_periodic_surfaces_only():
    scene = tiny_scene("sphere")
    plane = tiny_scene("plane")
    oid = np.zeros(1, int)
    a, b = np.array([[0.999, 0.5]]), np.array([[0.001, 0.5]])
    H, W = scene.objects[0].texture.shape
    assert M.uv_error_texels(scene, oid, a, b)[0] == pytest.approx(0.002 * W)
    Hp, Wp = plane.objects[0].texture.shape
    assert M.uv_error_texels(plane, oid, a, b)[0] == pytest.approx(0.998 * Wp)


def test_coverage_mismatch_separates_silhouette_from_interior():
    scene, f = frame()
    sil = M.silhouette_mask(f, M.pixel_angle(scene))
    interior = np.argwhere(f.hit & ~sil)
    edge = np.argwhere(f.hit & sil)
    g = copy.deepcopy(f)
    for (y, x) in (interior[len(interior) // 2], edge[0]):
        g.hit[y, x] = False
        g.object_id[y, x] = -1
    c = compare(g, f, scene)
    union = int((f.hit | g.hit).sum())
    assert c.metrics["coverage_mismatch_pixels"] == 2
    assert c.metrics["coverage_mismatch"] == pytest.approx(2 / union)
    assert c.metrics["coverage_mismatch_near_silhouette"] == pytest.approx(0.5)
    assert c.metrics["coverage_mismatch_interior"] == pytest.approx(1 / union)


def test_shadow_mismatch_separates_boundary_from_interior():
    scene, f = frame("plane")
    assert f.shadow[..., 0].any(), "the test scene must cast a shadow"
    boundary = M.shadow_boundary_mask(f)[..., 0]
    inner = np.argwhere(f.hit & ~boundary)
    near = np.argwhere(f.hit & boundary)
    g = copy.deepcopy(f)
    for (y, x) in (inner[0], near[0]):
        g.shadow[y, x, 0] ^= True
    c = compare(g, f, scene)
    pairs = int(f.hit.sum())
    assert c.metrics["shadow_mismatch_pixels"] == 2
    assert c.metrics["shadow_mismatch"] == pytest.approx(2 / pairs)
    assert c.metrics["shadow_mismatch_near_boundary"] == pytest.approx(0.5)
    assert c.metrics["shadow_mismatch_interior"] == pytest.approx(1 / pairs)


def test_normal_tilt_is_measured_in_degrees():
    scene, f = frame()
    c = compare(perturb(f, normal_deg=3.0), f, scene)
    assert c.metrics["normal_angle_deg_median"] == pytest.approx(3.0, abs=1e-9)
    assert c.metrics["shading_normal_angle_deg_max"] == pytest.approx(3.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(exponent=st.floats(-7.0, 2.2), seed=st.integers(0, 2**16))
def test_angle_deg_is_accurate_over_many_decades(exponent, seed):
    """Log-uniform angles from 1e-7 to ~160 degrees: atan2 keeps relative precision
    where arccos(dot) would return 0 below ~1e-6 degrees."""
    theta = math.radians(10.0 ** exponent)
    rng = np.random.default_rng(seed)
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    p = np.cross(a, rng.normal(size=3))
    p /= np.linalg.norm(p)
    b = a * math.cos(theta) + p * math.sin(theta)
    assert M.angle_deg(a, b) == pytest.approx(math.degrees(theta), rel=1e-6)


def test_summarize_matches_numpy_and_orders_worst_pixels():
    rng = np.random.default_rng(0)
    v = rng.random((5, 7))
    v[1, 2] = np.nan
    s = M.summarize(v, worst=3)
    finite = v[np.isfinite(v)]
    assert s["count"] == finite.size
    assert s["p99"] == pytest.approx(np.percentile(finite, 99))
    assert s["median"] == pytest.approx(np.median(finite))
    xs = [(x, y) for x, y, _ in s["worst"]]
    order = np.argsort(-np.nan_to_num(v, nan=-1).ravel())[:3]
    assert xs == [(int(i % 7), int(i // 7)) for i in order]
    assert [w[2] for w in s["worst"]] == sorted([w[2] for w in s["worst"]], reverse=True)
    empty = M.summarize(np.full((2, 2), np.nan))
    assert empty["count"] == 0 and math.isnan(empty["max"]) and empty["worst"] == []


def test_image_scores_handle_tiny_images():
    a = np.zeros((2, 2, 3))
    psnr, ssim = M.image_scores(a, a + 0.1)
    assert psnr == pytest.approx(20.0) and math.isnan(ssim)


def test_compare_rejects_frames_of_different_shape():
    scene, f = frame()
    _, g = frame("plane")
    g.hit = g.hit[:, :-1]
    with pytest.raises(ValueError, match="resolution"):
        compare(f, g, scene)


def test_compare_without_scene_leaves_texel_metrics_undefined():
    scene, f = frame()
    c = compare(perturb(f, position=1e-3), f)
    assert math.isnan(c.metrics["position_error_texels_max"])
    assert c.metrics["position_error_max"] == pytest.approx(1e-3)


def test_comparison_writes_exr_and_png_heatmaps(tmp_path):
    import OpenImageIO as oiio

    scene, f = frame()
    c = compare(perturb(f, position=1e-3, drop_interior=3), f, scene)
    paths = c.write_images(tmp_path)
    names = {p.name for p in paths}
    assert {"position_error.exr", "position_error.png", "coverage_mismatch.png"} <= names
    inp = oiio.ImageInput.open(str(tmp_path / "position_error.exr"))
    data = inp.read_image(oiio.FLOAT)[..., 0]
    inp.close()
    ref = c.maps["position_error"].astype(np.float32)
    assert np.array_equal(np.isnan(data), np.isnan(ref))
    np.testing.assert_array_equal(data[~np.isnan(data)], ref[~np.isnan(ref)])
    png = oiio.ImageInput.open(str(tmp_path / "position_error.png"))
    assert png.spec().width > scene.camera.resolution[0]          # the legend makes it larger
    png.close()


def test_comparison_to_dict_is_json_safe():
    import json

    scene, f = frame()
    d = compare(copy.deepcopy(f), f, scene).to_dict()
    text = json.dumps(d, allow_nan=False)                          # NaN/inf were converted
    assert '"image_psnr": "inf"' in text


def test_compare_counts_hits_with_non_finite_values():
    scene, f = frame()
    g = copy.deepcopy(f)
    ys, xs = np.nonzero(f.hit)
    g.normal[ys[0], xs[0]] = np.nan
    g.uv[ys[1], xs[1], 0] = np.inf
    c = compare(g, f, scene)
    assert c.metrics["invalid_hits"] == 2
    assert compare(f, f, scene).metrics["invalid_hits"] == 0


def test_compare_attributes_only_differences_beyond_the_reference_bound():
    from harness.compare import reference_limits
    from perturbed_frames import perturb

    scene = tiny_scene("sphere", camera={"resolution": [20, 20]})
    ref = reference_mesh.render(scene, subdivisions=1, refine=True)
    judged = ref.hit & ~ref.uncertain
    b = float(np.max(ref.bound[judged]))
    small = compare(perturb(ref, position=0.5 * float(np.min(ref.bound[judged]))), ref, scene).metrics
    large = compare(perturb(ref, position=10 * b), ref, scene).metrics
    assert small["position_error_attributable_share"] == 0.0 and small["position_error_attributable_max"] == 0.0
    assert large["position_error_attributable_share"] == 1.0
    assert large["position_error_attributable_max"] == pytest.approx(10 * b, rel=1e-3)
    assert large["reference_certified"] == 1 and large["reference_bound_max"] == pytest.approx(b)
    # unproven reference pixels are judged nowhere
    assert large["position_error_count"] == judged.sum()
    assert large["reference_uncertain_pixels"] == ref.uncertain.sum()
    # a facet reference certifies nothing, and the report says so
    facet = reference_mesh.render(scene, subdivisions=1)
    m = compare(ref, facet, scene).metrics
    assert m["reference_certified"] == 0 and math.isnan(m["position_error_attributable_share"])
    assert reference_limits(m, scene.length_scale()) and not reference_limits(large, scene.length_scale())
