"""The cycles engine (``harness.cycles``): the export of a scene to Blender's data in numpy
(always), and real Cycles renders (where bpy, the ``[blender]`` extra, is installed).

Each Cycles convention of ``docs/engines.md`` ("Blender Cycles") has a test here: the
camera and its one ray per pixel, the planar Depth pass, the height image's rows, texel
centres and wrap/clamp (through an AOV holding Cycles' own lookup), the refusals, and the
convergence of the surface with the base mesh against the certified reference.
"""

import math

import numpy as np
import pytest

import idm
from harness.cycles import export
from harness.cycles.export import CyclesUnsupported
from idm.texture.reconstruction import reconstruct

# the sphere's seam (u = 0, phi = 0) faces +x: the camera looks at it, so the wrap shows
SPHERE = {
    "name": "cycles-test-sphere",
    "camera": {"eye": [4.0, 0.3, 0.9], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_y_deg": 35.0,
               "resolution": [32, 24]},
    "objects": [{"surface": "sphere", "radius": 1.0,
                 "displacement": {"texture": "noise", "params": {"size": [16, 8], "seed": 5, "smooth": 1},
                                  "scale": 0.05}}],
}

PLANE = {
    "name": "cycles-test-plane",
    "camera": {"eye": [0.3, -2.2, 2.0], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_y_deg": 50.0,
               "resolution": [32, 24]},
    "objects": [{"surface": "plane", "size": [2.0, 1.5], "rotate_deg": [0.0, 0.0, 20.0],
                 "displacement": {"texture": "noise", "params": {"size": [6, 5], "seed": 2}, "scale": 0.1}}],
}


def scene_with(base, **object_changes):
    data = {**base, "objects": [dict(base["objects"][0])]}
    disp = dict(data["objects"][0]["displacement"])
    disp.update(object_changes)
    data["objects"][0]["displacement"] = disp
    return idm.load_scene(data)


# --------------------------------------------------------------------------- export (no bpy)

@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone", "plane"])
def test_base_mesh_vertices_normals_and_winding(surface):
    params = {"sphere": {"radius": 1.3}, "cylinder": {"radius": 0.8, "z_min": -1.0, "z_max": 1.0},
              "cone": {"half_angle_deg": 30.0, "z_min": 0.5, "z_max": 1.5}, "plane": {"size": [2.0, 3.0]}}[surface]
    scene = idm.load_scene({"camera": {"eye": [0, -4, 0.5], "look_at": [0, 0, 0], "up": [0, 0, 1]},
                            "objects": [{"surface": surface, **params}]})
    surf = scene.objects[0].surface
    nu, nv = 8, 6
    mesh = export.base_mesh(surf, nu, nv)
    V, Nv, F, sizes, uv = (mesh[k] for k in ("vertices", "normals", "faces", "face_sizes", "corner_uv"))
    # every corner's vertex is the exact base point of the corner's (u, v), its normal the exact N
    np.testing.assert_allclose(V[F], surf.S(uv[:, 0], uv[:, 1]), atol=1e-12)
    pole = (uv[:, 1] == 0) | (uv[:, 1] == 1)
    np.testing.assert_allclose(Nv[F][~pole], surf.N(uv[~pole, 0], uv[~pole, 1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(Nv, axis=1), 1.0, atol=1e-12)
    # periodic seams and the sphere's poles share vertices: one vertex per distinct point
    expected = {"sphere": nu * (nv - 1) + 2, "plane": (nu + 1) * (nv + 1)}.get(surface, nu * (nv + 1))
    assert len(V) == expected
    # the faces cover the domain once, each counter-clockwise seen from +N
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    area = 0.0
    for s, n in zip(starts, sizes):
        p = V[F[s:s + n]]
        q = uv[s:s + n]
        nrm = np.cross(p[1] - p[0], p[2] - p[0])
        assert nrm @ Nv[F[s:s + n]].mean(axis=0) > 0
        area += 0.5 * sum(q[i, 0] * q[(i + 1) % n, 1] - q[(i + 1) % n, 0] * q[i, 1] for i in range(n))
    assert area == pytest.approx(1.0 if surface != "sphere" else 1.0 - 1.0 / nv, rel=1e-12)


def test_padded_image_with_clamped_lookup_is_the_contract_wrap():
    # Cycles' Linear lookup with Extend, emulated: x = u_image * width - 1/2, edges clamped
    scene = scene_with(SPHERE)
    tex = scene.objects[0].texture
    img = export.texture_image(tex).astype(np.float64)
    su, ou = export.texture_u_map(tex)
    rng = np.random.default_rng(1)
    u = np.concatenate([rng.random(500), [0.0, 1e-9, 1 - 1e-9, 0.5 / 16, 15.5 / 16]])
    v = np.concatenate([rng.random(500), [0.0, 0.02, 0.98, 1.0, 0.5]])
    H, W = img.shape
    x, y = (su * u + ou) * W - 0.5, v * H - 0.5
    j, i = np.floor(x).astype(int), np.floor(y).astype(int)
    f, g = x - j, y - i

    def at(ii, jj):
        return img[np.clip(ii, 0, H - 1), np.clip(jj, 0, W - 1)]

    lookup = ((1 - f) * (1 - g) * at(i, j) + f * (1 - g) * at(i, j + 1) + (1 - f) * g * at(i + 1, j)
              + f * g * at(i + 1, j + 1))
    T = reconstruct(tex.heights, u, v, "bilinear", True)[0]
    np.testing.assert_allclose(lookup, T, atol=1e-7 * np.abs(tex.heights).max())
    # the first image row is the contract's row 0 (v = 0): no flip
    np.testing.assert_array_equal(img[:, 1:-1], tex.heights.astype(np.float32))


@pytest.mark.parametrize("interpolation, word", [("midpoint4", "four triangles"), ("bicubic", "B-spline")])
def test_refuses_what_cycles_cannot_represent(interpolation, word):
    scene = scene_with(SPHERE, interpolation=interpolation)
    with pytest.raises(CyclesUnsupported) as e:
        export.check_scene(scene)
    msg = str(e.value)
    assert "\n" not in msg and "objects[0].displacement.interpolation" in msg and word in msg


@pytest.mark.parametrize("options, key", [({"dicing_rate": 0}, "dicing_rate"), ({"dicing_rate": True}, "dicing_rate"),
                                          ({"dicing_rate": float("nan")}, "dicing_rate"), ({"threads": 0}, "threads"),
                                          ({"timeout": -1}, "timeout"), ({"base_resolution": "2"}, "base_resolution")])
def test_engine_option_errors(options, key):
    from harness.cycles import CyclesEngine

    with pytest.raises(ValueError, match=f"^{key}: expected") as e:
        CyclesEngine(idm.load_scene(PLANE), **options)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text", ["256", "0x4", "ax3", "3x4x5", ""])
def test_base_resolution_errors(text):
    with pytest.raises(ValueError, match="base_resolution"):
        export.parse_base_resolution(text)
    assert export.parse_base_resolution("12X7") == (12, 7)


def test_registered_by_entry_point():
    import tomllib
    from pathlib import Path

    data = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    target = data["project"]["entry-points"]["idm_harness.engines"]["cycles"]
    module, _, attr = target.partition(":")
    import importlib

    cls = getattr(importlib.import_module(module), attr)
    assert cls.name == "cycles" and cls.role == "outside"
    assert "bpy" in " ".join(data["project"]["optional-dependencies"]["blender"])


def test_camera_matrix_is_the_contract_camera():
    cam = idm.load_scene(SPHERE).camera
    m = np.array(export.camera_job(cam)["matrix_world"])
    R = m[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Blender's camera looks down its -Z with +Y up
    np.testing.assert_allclose(-R[:, 2], cam.forward, atol=1e-15)
    np.testing.assert_allclose(R[:, 1], cam.true_up, atol=1e-15)
    np.testing.assert_allclose(m[:3, 3], cam.eye)


# --------------------------------------------------------------------------- real Cycles

@pytest.fixture(scope="module")
def cycles():
    pytest.importorskip("bpy", reason="the cycles engine needs bpy (pip install -e '.[blender]')")
    from harness import cycles

    return cycles


@pytest.fixture(scope="module")
def sphere_runs(cycles):
    """The test sphere at two base resolutions, each compared along its own rays."""
    scene = idm.load_scene(SPHERE)
    return scene, {b: cycles.compare(scene, base_resolution=b, dicing_rate=0.5) for b in ("24x12", "48x24")}


def pixel_of(camera, d):
    """Sub-pixel coordinates (x from the left, y from the top, centres at integers) of directions d."""
    W, H = camera.resolution
    th = math.tan(math.radians(camera.fov_y_deg) / 2)
    f = d @ camera.forward
    x = ((d @ camera.right) / f / (th * W / H) + 1) * W / 2 - 0.5
    y = (1 - (d @ camera.true_up) / f / th) * H / 2 - 0.5
    return x, y


def test_one_ray_per_pixel_within_the_box_filter(cycles, sphere_runs):
    scene, runs = sphere_runs
    cmp, frame, ref = runs["48x24"]
    W, H = scene.camera.resolution
    engine = cycles.CyclesEngine(scene)
    # the rays Cycles traced: from the eye through its Position pass, within Cycles' 0.01 px
    # box filter of the pixel centres, and not exactly on them (hence judging along them)
    hit = frame.hit.reshape(-1)
    d = (frame.position.reshape(-1, 3)[hit] - scene.camera.eye)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y = pixel_of(scene.camera, d)
    X, Y = np.meshgrid(np.arange(W), np.arange(H))
    dx, dy = x - X.reshape(-1)[hit], y - Y.reshape(-1)[hit]
    off = np.hypot(dx, dy)
    assert hit.sum() > 0.3 * W * H
    assert off.max() < 0.005 * math.sqrt(2) and off.min() > 0
    # and the same offset at every pixel (Cycles' sample of its filter table, measured 4.9e-4 px
    # right and up), to the float32 rounding of raster coordinates (64 units of W 2^-24): a camera
    # whose field of view or axes differed from the contract's by 1e-5 would spread it wider
    spread = 64 * W * 2.0 ** -24
    assert np.ptp(dx) < spread and np.ptp(dy) < spread
    assert engine.scene.lights == [] and frame.stats["engine_name"] == "cycles"
    with pytest.raises(ValueError, match="camera rays"):
        engine.first_hits(np.zeros((1, 3)), np.ones((1, 3)))


def read_parts(path):
    """Every pass of a Blender multilayer EXR as {pass: (H, W, channels)}, channels in file order
    (a plain reading for the tests; the engine reads through harness.frame_files.read_frame)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    out, k = {}, 0
    while inp.seek_subimage(k, 0):
        spec = inp.spec()
        px = np.asarray(inp.read_image(k, 0, 0, spec.nchannels, oiio.FLOAT)).reshape(spec.height, spec.width, -1)
        for c, name in enumerate(spec.channelnames):
            layer, pas, ch = name.rsplit(".", 2)
            out.setdefault(pas, {})[ch] = px[..., c].astype(np.float64)
        k += 1
    inp.close()
    return out


@pytest.fixture(scope="module")
def sphere_exr(cycles, tmp_path_factory):
    """What Blender wrote for the test sphere (24x12 base mesh), and the engine."""
    engine = cycles.CyclesEngine(idm.load_scene(SPHERE), base_resolution="24x12")
    path = engine.render_exr(tmp_path_factory.mktemp("cycles") / "passes.exr")
    return read_parts(path), engine


def test_depth_pass_is_planar(sphere_exr):
    passes, engine = sphere_exr
    cam = engine.scene.camera
    hit = passes["Combined"]["A"] > 0.5
    P = np.stack([passes["Position"][c] for c in "XYZ"], axis=-1)
    z = passes["Depth"]["Z"][hit]
    planar = (P[hit] - cam.eye) @ cam.forward
    dist = np.linalg.norm(P[hit] - cam.eye, axis=1)
    np.testing.assert_allclose(z, planar, rtol=4e-7)              # float32 passes
    assert np.max(dist - planar) > 1e3 * 4e-7 * dist.max()        # and not the distance along the ray
    # rows: the EXR's first row is the image's top (the contract's y = 0): z falls down the image
    top = np.where(hit, P[..., 2], np.nan)
    seen = hit.any(axis=1)
    rows = np.array([np.mean(r[np.isfinite(r)]) for r in top[seen]])
    assert seen.sum() > 10 and np.all(np.diff(rows) < 0)


def test_height_lookup_matches_the_contract_at_cycles_uv(sphere_exr):
    # Cycles' own lookup of the height image (AOV) at the UV it interpolated, against the
    # contract's bilinear reconstruction at that UV: rows bottom-up, texel centres and the
    # u wrap (the camera looks at the seam) all agree to float32
    passes, engine = sphere_exr
    hit = passes["Combined"]["A"] > 0.5
    u, v = passes["UV"]["U"][hit], passes["UV"]["V"][hit]
    aov = passes["height"]["X"][hit]
    tex = engine.scene.objects[0].texture
    T = tex(np.mod(u, 1.0), v)
    assert np.any(u < 0.05) and np.any(u > 0.95)               # both sides of the seam are seen
    span = np.ptp(tex.heights)
    # float32: the UV (2^-24 relative) moves the lookup by at most W 2^-24 texels, |dT| <= span per texel
    bound = 4 * 2.0 ** -24 * (tex.shape[1] + 2) * span + 2 * 2.0 ** -24 * np.abs(tex.heights).max()
    assert np.max(np.abs(aov - T)) < bound
    # a half-texel shift (a corner-centred lookup) or flipped rows would be far off
    shifted = tex(np.mod(u + 0.5 / tex.shape[1], 1), v)
    flipped = tex(np.mod(u, 1.0), 1 - v)
    assert np.median(np.abs(aov - shifted)) > 100 * bound
    assert np.median(np.abs(aov - flipped)) > 100 * bound


def test_combined_is_the_contract_shading_without_lights(sphere_exr, sphere_runs):
    # the emission of albedo * ambient, untouched by the view transform, over the background
    passes, engine = sphere_exr
    scene = engine.scene
    hit = passes["Combined"]["A"] > 0.5
    rgb = np.stack([passes["Combined"][c] for c in "RGB"], axis=-1)
    want = np.asarray(scene.objects[0].albedo) * scene.ambient
    np.testing.assert_allclose(rgb[hit], np.broadcast_to(want, rgb[hit].shape), rtol=2.0 ** -23)
    assert np.all(rgb[~hit] == 0)
    cmp = sphere_runs[1]["48x24"][0]
    assert cmp.metrics["image_psnr"] > 30


def test_sphere_converges_with_the_base_mesh(sphere_runs):
    # flat base faces put the surface O(h^2) off: about 4x less per doubling of the base mesh
    scene, runs = sphere_runs
    coarse, fine = (runs[b][0].metrics for b in ("24x12", "48x24"))
    ratio = coarse["depth_error_median"] / fine["depth_error_median"]
    assert 3.0 < ratio < 5.5, ratio
    # the face's sagitta bounds the error's scale: R (1 - cos(dtheta / 2)), dtheta = pi / NV
    sagitta = 1.0 - math.cos(math.pi / 24 / 2)
    assert fine["depth_error_median"] < 4 * sagitta
    for m in (coarse, fine):
        assert m["coverage_mismatch_interior"] == 0.0
        assert m["reference_certified"] == 1.0 and m["invalid_hits"] == 0.0


def test_plane_clamps_both_axes(cycles):
    scene = idm.load_scene(PLANE)
    cmp, frame, ref = cycles.compare(scene, base_resolution="4x4", dicing_rate=0.5)
    m = cmp.metrics
    hit = frame.hit
    tex = scene.objects[0].texture
    span = np.ptp(tex.heights)
    T = tex(frame.uv[hit, 0], frame.uv[hit, 1])
    assert np.max(np.abs(frame.height[hit] - T)) < 8 * 2.0 ** -24 * (tex.shape[1] + 1) * span
    # a flat base has no faceting error: what is left is the 0.5 px dicing of the bilinear
    # heights, whose cross term c f g is off its linear interpolation by at most |c| d^2 / 4
    # over a micro-polygon of d texels (d: 0.5 px at the eye's distance, in the shorter texel)
    A = tex.heights
    c = np.abs(A[1:, 1:] - A[1:, :-1] - A[:-1, 1:] + A[:-1, :-1]).max()
    cam = scene.camera
    px = np.linalg.norm(cam.eye) * 2 * math.tan(math.radians(cam.fov_y_deg) / 2) / cam.resolution[1]
    d = 0.5 * px / min(2.0 / A.shape[1], 1.5 / A.shape[0])
    assert m["coverage_mismatch_interior"] == 0.0 and m["hit_pixels_test"] > 100
    assert m["depth_error_median"] < c * d * d / 4


def test_frame_does_not_depend_on_the_thread_count(cycles, sphere_runs):
    from idm.engine import render_frame

    scene, runs = sphere_runs
    two = runs["24x12"][1]                                     # rendered with the default 2 threads
    one = render_frame(cycles.CyclesEngine(scene, base_resolution="24x12", threads=1))
    assert two.stats["threads"] == 2 and one.stats["threads"] == 1
    for name in ("hit", "t", "position", "normal", "uv", "height", "object_id"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)


def test_convergence_module_prints_and_writes_the_table(cycles, tmp_path, capsys):
    import json

    from harness.measure import cycles_convergence as cc

    out = tmp_path / "conv"
    assert cc.main(["--base", "12x6", "24x12", "--resolution", "32x24", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rows = json.loads((out / "cycles_convergence.json").read_text())["rows"]
    assert [r["base_resolution"] for r in rows] == ["12x6", "24x12"]
    assert rows[0]["ratio"] is None and rows[1]["ratio"] == pytest.approx(rows[0]["depth_median"] / rows[1]["depth_median"])
    assert rows[1]["ratio"] > 2.5
    table = (out / "cycles_convergence.md").read_text()
    for r in rows:
        assert cc.format_row(r) in table and cc.format_row(r) in printed


def test_convergence_module_rejects_bad_options(tmp_path):
    import subprocess
    import sys

    (tmp_path / "file").write_text("mine")
    for argv in (["--base", "0x3"], ["--dicing", "-1"], ["--resolution", "160"], ["--out", str(tmp_path / "file")]):
        p = subprocess.run([sys.executable, "-m", "harness.measure.cycles_convergence", *argv], capture_output=True,
                           text=True, timeout=120)
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
        assert p.stderr.startswith("python -m harness.measure.cycles_convergence: error:")
    assert (tmp_path / "file").read_text() == "mine"


def test_found_by_the_engine_registry(cycles):
    # the registry's MODULE:ATTR route (the entry point names the same target) and the one driver
    from idm.engine import render

    scene = idm.load_scene(PLANE)
    frame = render("harness.cycles:CyclesEngine", scene, base_resolution="2x2", dicing_rate=1.0)
    assert frame.stats["engine_name"] == "cycles" and frame.stats["base_resolution"] == "2x2"
    assert frame.hit.sum() > 100 and frame.shadow.shape[-1] == 0


def test_blender_that_does_not_finish_is_one_line(cycles, tmp_path):
    engine = cycles.CyclesEngine(idm.load_scene(PLANE), base_resolution="2x2", timeout=0.05)
    with pytest.raises(cycles.CyclesError) as e:
        engine.render_exr(tmp_path / "never.exr")
    assert "\n" not in str(e.value) and "did not finish within 0.05 s" in str(e.value)
    assert not (tmp_path / "never.exr").exists()
