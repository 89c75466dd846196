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
    diced = reference_mesh.render(scene, dicing_rate=3.0)
    k = diced.stats["subdivisions_per_object"][0]
    uniform = reference_mesh.render(scene, subdivisions=k)
    assert np.array_equal(diced.hit, uniform.hit)
    assert np.array_equal(diced.position[diced.hit], uniform.position[uniform.hit])


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "1px", True])
def test_dicing_rate_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="dicing_rate: expected a positive number of pixels"):
        reference_mesh.build(_scene(16), dicing_rate=bad)


def test_dicing_rate_and_subdivisions_are_exclusive():
    with pytest.raises(ValueError, match="expected one of them"):
        reference_mesh.build(_scene(16), subdivisions=2, dicing_rate=1.0)
