"""The reference never fails silently (issue 14): degenerate textures and extreme scales either
agree with the brute-force oracle or are refused, and an empty reference is reported as an error
of the reference, not of IDM."""

import numpy as np
import pytest

import idm
import reference_mesh
from harness import brute_force
from harness.runner import check_reference
from harness_support import empty_frame


def sphere_scene(size=(16, 8), radius=1.0, scale=0.1, resolution=(24, 24), texture="noise"):
    params = {"size": list(size), "seed": 1} if texture == "noise" else {"size": list(size)}
    return idm.load_scene({
        "camera": {"eye": [2.2 * radius, 1.6 * radius, 3.0 * radius], "look_at": [0.0, 0.0, 0.0],
                   "resolution": list(resolution)},
        "objects": [{"surface": "sphere", "radius": radius,
                     "displacement": {"texture": texture, "params": params, "scale": scale}}],
        "lights": [{"kind": "point", "position": [5 * radius, 5 * radius, 5 * radius]}]})


def coverage_disagreement(scene, engine):
    """(pixels where engine and oracle disagree away from the oracle's silhouette, oracle hits)."""
    W, H = scene.camera.resolution
    o, d = scene.camera.rays()
    a = engine(scene, o, d).hit.reshape(H, W)
    b = brute_force.intersect(scene, o, d).hit.reshape(H, W)
    p = np.pad(b, 1, mode="edge")
    edge = np.zeros_like(b)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= p[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] != b
    return int(np.sum((a != b) & ~edge)), int(b.sum())


@pytest.mark.parametrize("size", [(1, 1), (1, 8), (8, 1), (2, 2)])
def test_reference_on_degenerate_textures_agrees_with_the_oracle(size):
    # was: 1x1 -> 8 triangles, 144 of 584 hits; 1 texel high -> 6.5 % coverage mismatch
    scene = sphere_scene(size)
    bad, n = coverage_disagreement(scene, reference_mesh.intersect)
    assert n > 250
    assert bad == 0, f"{size}: reference and oracle disagree on {bad} pixels away from silhouettes"


@pytest.mark.parametrize("radius", [1e-30, 1e30, 1e-100, 1e99])
def test_reference_at_extreme_scales_agrees_with_the_oracle(radius):
    # was: 0 hits at radius <= 1e-30 or >= 1e30 (Embree's float32 products under/overflowed)
    scene = sphere_scene(radius=radius, scale=0.1 * radius)
    bad, n = coverage_disagreement(scene, reference_mesh.intersect)
    assert n > 250 and bad == 0


def test_reference_with_huge_heights_is_not_empty():
    # heights of 3e37 on a unit sphere: the camera is inside the shell, every ray hits it
    scene = sphere_scene(scale=3e37)
    o, d = scene.camera.rays()
    ref, mine = reference_mesh.intersect(scene, o, d), idm.intersect(scene, o, d)
    assert ref.hit.all() and mine.hit.all()
    with pytest.raises(ValueError, match="march"):     # the oracle refuses, it does not run for days
        brute_force.intersect(scene, o[:4], d[:4])


def test_empty_reference_frame_is_an_error_of_the_reference():
    scene = sphere_scene()
    msg = check_reference(scene, empty_frame(scene))
    assert "no hits" in msg and "oracle" in msg
    good = reference_mesh.render(scene)
    assert check_reference(scene, good) == ""


def test_run_reports_a_failed_reference_as_such(tmp_path, capsys, monkeypatch):
    from harness import engines
    from harness.cli import main

    monkeypatch.setitem(engines.RENDERERS, "reference", lambda scene, **kw: empty_frame(scene))
    out = tmp_path / "r"
    code = main(["run", "default", "--resolution", "16x16", "--out", str(out), "-q", "--no-bump", "--no-annotated"])
    err = capsys.readouterr().err
    assert code == 1
    assert "reference" in err and "no hits" in err and err.count("\n") == 1
    page = (out / "default.html").read_text()
    assert 'id="reference-error"' in page and "Error in the reference, not in IDM" in page


@pytest.mark.parametrize("radius", [1e-99, 1.0, 1e99])
def test_reference_shadows_at_extreme_scales_match_idm(radius):
    # was: at radius >= 1e90 the facet normal's |n|^2 overflowed, normals came out zero and half
    # of the lit sphere shadowed itself (shadow mismatch 53 %)
    import harness.engines  # noqa: F401  (registers reference_mesh)
    from idm.engine import render

    scene = sphere_scene(radius=radius, scale=0.1 * radius)
    ref, mine = render("reference_mesh", scene), render("minmax", scene)
    assert np.array_equal(ref.hit, mine.hit) or (ref.hit != mine.hit).sum() <= 2
    both = ref.hit & mine.hit
    assert (ref.shadow[both] != mine.shadow[both]).sum() <= 2
    assert np.all(np.isfinite(ref.normal[ref.hit])) and np.allclose(np.linalg.norm(ref.normal[ref.hit], axis=1), 1.0)


@pytest.mark.parametrize("radius", [1e-100, 1e99])
def test_normals_of_a_huge_or_tiny_sphere_are_those_of_the_unit_sphere(radius):
    """Normals do not depend on scale: where |n|^2 over- or underflows they are still computed, not
    replaced by the base normal (and no overflow warning is raised on the way)."""
    import warnings

    unit, scaled = sphere_scene(radius=1.0, scale=0.1), sphere_scene(radius=radius, scale=0.1 * radius)
    rng = np.random.default_rng(5)
    u, v = rng.random(200), 0.05 + 0.9 * rng.random(200)
    got = []
    for sc, r in ((unit, 1.0), (scaled, radius)):
        obj = sc.objects[0]
        T, T_u, T_v = 0.3 * r * u, 0.2 * r + 0 * u, -0.1 * r + 0 * u       # heights scaled with the sphere
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got.append((obj.surface.geometric_normal(u, v, T, T_u, T_v), obj.surface.blinn_normal(u, v, T_u, T_v)))
    for a, b in zip(*got):
        assert np.allclose(a, b, rtol=0, atol=1e-12)
    assert not np.allclose(got[0][0], unit.objects[0].surface.N(u, v), atol=1e-3)   # really displaced
