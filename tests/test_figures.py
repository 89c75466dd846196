"""``idm-harness figures``: the gallery of the paper's figures and its claims table, the
closed forms the normal claims rest on, and the gallery in a real browser."""

import json
import math
import os

import numpy as np
import pytest

from harness.cli import main
from harness.figures import CLAIMS, PANELS, normals as NM
from harness.figures.claims import _cube_exact
from harness.figures.panels import edge_bow

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def gallery(tmp_path_factory):
    """One cheap gallery: the panel of Figures 1 and 2 at 48 x 48 (it measures the silhouette claim)."""
    out = tmp_path_factory.mktemp("figures") / "gallery"
    assert main(["figures", "--only", "1", "--resolution", "48x48", "--out", str(out), "-q"]) == 0
    return out


def test_figures_only_one_panel_writes_the_page_pngs_and_every_claim(gallery):
    page = (gallery / "figures.html").read_text(encoding="utf-8")
    assert "Bump-mapped sphere" in page and "Displacement-mapped sphere" in page      # the paper's captions
    assert "Section 1" in page and "fig1-spikes" in page                             # quote's section, scene
    for name in ("fig01-bump", "fig02-idm", "fig01-02-reference", "fig01-02-idm-error", "fig01-02-crop-pole"):
        png = gallery / "figures" / "fig1-2" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert (gallery / "figures" / "fig1-2" / "fig1-2.png").stat().st_size > 10000            # the pairing
    assert not (gallery / "figures" / "fig13-14").exists()                          # --only: one panel
    # the difference pictures carry their colour bar (scale and unit), not only a caption
    err = page.split('src="figures/fig1-2/fig01-02-idm-error.png"', 1)[1].split("</figure>", 1)[0]
    assert '<div class="legend">' in err and "sRGB · linear scale" in err
    # the index records the command as typed: it reruns this gallery
    index = (gallery / "index.html").read_text(encoding="utf-8")
    assert "<td>idm-harness figures --only 1 --resolution 48x48 --out " in index
    claims = json.loads((gallery / "claims.json").read_text())
    assert set(claims) == {c.key for c in CLAIMS}
    for c in claims.values():
        assert {"quote", "section", "panel", "measurement", "numbers", "verdict"} <= set(c)
    sil = claims["silhouette"]
    assert sil["verdict"] in ("holds", "does not hold", "holds in part")
    # bump mapping covers exactly the undisplaced disc (a closed form), the spikes reach outside it
    assert sil["numbers"]["bump_vs_base_disc_mismatch_pixels"] == 0
    assert sil["numbers"]["reference_outside_bump_pixels"] > 0
    assert claims["speed"]["verdict"] == "not measured"
    figs = json.loads((gallery / "figures.json").read_text())
    m = figs["fig1-2"]["comparisons"][0]["metrics"]
    assert 0 <= m["coverage_mismatch"] < 0.2 and math.isfinite(m["image_psnr"])


@pytest.mark.parametrize("argv,needle", [(["--only", "99"], "--only"), (["--only", "13", "--memory-limit", "1M"],
                                                                        "--memory-limit")])
def test_figures_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    assert main(["figures", *argv, "--out", str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "g").exists()


def test_every_figure_of_the_paper_has_a_panel_and_a_builtin_scene():
    import idm

    labels = [f for p in PANELS for f in p.figures]
    for fig in ("1", "2", "3a", "3b", "6a", "6b", "9", "10", "11", "12", "13", "14a", "14b", "15", "16"):
        assert fig in labels
    for p in PANELS:
        for s in p.scenes:
            assert "Figure" in idm.load_scene(s).description                      # tied to its figure


# --------------------------------------------------------------------------- closed forms

def _smooth_T(u, v):
    return (0.2 * np.sin(2 * np.pi * u) * np.cos(np.pi * v) + 0.05,
            0.4 * np.pi * np.cos(2 * np.pi * u) * np.cos(np.pi * v),
            -0.2 * np.pi * np.sin(2 * np.pi * u) * np.sin(np.pi * v))


def test_exact_displaced_sphere_normal_matches_finite_differences():
    rng = np.random.default_rng(1)
    u, v = rng.random(50), 0.1 + 0.8 * rng.random(50)
    R, h = 1.3, 1e-6

    def P(u, v):
        N, _, _ = NM.sphere_frame(u, v)
        return (R + _smooth_T(u, v)[0])[:, None] * N

    fd = np.cross((P(u + h, v) - P(u - h, v)) / (2 * h), (P(u, v + h) - P(u, v - h)) / (2 * h))
    fd /= np.linalg.norm(fd, axis=1, keepdims=True)
    exact = NM.sphere_exact_normal(R, u, v, *_smooth_T(u, v))
    # central differences: error ~ h^2 |P'''| / 6 relative to |P_u x P_v|, far below 1e-6 rad
    assert np.max(NM.angle_deg(fd, exact)) < np.degrees(1e-6)


def test_blinn_error_closed_form_matches_the_vectors_and_vanishes_only_at_zero_height():
    rng = np.random.default_rng(2)
    u, v = rng.random(50), 0.1 + 0.8 * rng.random(50)
    R = 1.0
    T, Tu, Tv = _smooth_T(u, v)
    vec = NM.angle_deg(NM.sphere_blinn_normal(R, u, v, Tu, Tv), NM.sphere_exact_normal(R, u, v, T, Tu, Tv))
    closed = np.abs(NM.blinn_tilt_error_deg(T / R, NM.sphere_slope(R, u, v, Tu, Tv)))
    np.testing.assert_allclose(closed, vec, atol=1e-9)
    # the project's Blinn normal (idm.surfaces) is the same vector
    from idm.surfaces import Sphere

    assert np.max(NM.angle_deg(Sphere(R).blinn_normal(u, v, Tu, Tv), NM.sphere_blinn_normal(R, u, v, Tu, Tv))) < 1e-9
    assert NM.blinn_tilt_error_deg(0.0, 3.0) == 0.0 and NM.blinn_tilt_error_deg(0.3, 0.0) == 0.0
    assert NM.blinn_tilt_error_deg(-0.3, 1.0) == pytest.approx(np.degrees(np.arctan(1) - np.arctan(1 / 0.7)))


def test_the_cube_heights_have_the_cube_face_normal_exactly():
    """The exact normal of T = h / max|N_i| - R, with exact derivatives, is the face normal."""
    rng = np.random.default_rng(3)
    u, v = rng.random(400), np.arcsin(rng.uniform(-0.95, 0.95, 400)) / np.pi + 0.5
    _, _, margin = NM.cube_face(u, v)
    keep = margin > 1e-3
    u, v = u[keep], v[keep]
    n = NM.sphere_exact_normal(1.0, u, v, *_cube_exact(u, v, h=0.62, R=1.0))
    assert np.max(NM.angle_deg(n, NM.cube_normal(u, v))) < 1e-9


def test_edge_bow_is_zero_on_a_line_and_the_sagitta_on_an_arc():
    t = np.linspace(0, 1, 201)
    line = np.stack([10 + 50 * t, 20 + 30 * t], axis=1)
    bow, rms, _ = edge_bow(line, np.array([0.0, 100.0]))
    assert abs(bow) < 1e-9 and rms < 1e-9
    a = np.linspace(-0.5, 0.5, 401)
    r = 100.0
    arc = np.stack([r * np.sin(a), r * np.cos(a)], axis=1)        # bulges away from the centre (0, 0)
    bow, _, _ = edge_bow(arc, np.zeros(2))
    sagitta = r * (1 - np.cos(0.5))
    assert bow == pytest.approx(sagitta, rel=0.05) and bow > 0


# --------------------------------------------------------------------------- browser

@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is missing")
def test_browser_gallery_shows_the_panel_without_console_errors(gallery, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    from test_browser import ARGS, _check_images, _open

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            for name in ("index.html", "figures.html"):
                page, log = _open(b, (gallery / name).resolve().as_uri(), gallery)
                _check_images(page) if name == "figures.html" else None
                if name == "figures.html":
                    panel = page.locator("#fig1-2")
                    assert panel.is_visible()
                    assert "Figure 1" in panel.inner_text()
                    assert page.locator(".legend .bar").first.bounding_box()["width"] > 100   # a colour bar
                    shot = tmp_path / "figures.png"
                    page.screenshot(path=str(shot), full_page=False)
                    assert shot.stat().st_size > 10000
                else:
                    assert page.locator("#claims").is_visible()
                assert not log["outside"], log["outside"]
                assert not log["console"], log["console"]
                assert not log["failed"], log["failed"]
                page.close()
        finally:
            b.close()


def test_the_traced_rays_meet_the_cases_of_figure_10():
    """Each ray of the Figures 9-12 panel meets the special case it is chosen to show."""
    import idm
    from idm.hits import flag_names
    from harness.figures.panels import TRACE_RAYS, _trace

    obj = idm.load_scene("fig9-trace").objects[0]
    want = {"i": "through-axis", "iii": "turning-point", "iv": "equator"}
    for label, _, o, d in TRACE_RAYS:
        entry, _, _ = _trace(obj, o, d, "paper")
        names = flag_names(entry["flags"])
        if label in want:
            assert want[label] in names, (label, names)
        else:
            assert not names, (label, names)            # ii: the unexceptional case
        assert entry["events"] and entry["events"][-1]["type"] == "hit"


def test_flat_face_cells_are_those_whose_bicubic_samples_share_one_face():
    """``on_flat_face`` against the 4 x 4 samples a bicubic reconstruction reads at (u, v)."""
    from harness.figures.panels import on_flat_face

    H, W = 40, 80
    rng = np.random.default_rng(4)
    u, v = rng.random(3000), rng.random(3000)
    flat = on_flat_face(u, v, (H, W))
    j0 = np.floor(u * W - 0.5).astype(int)
    i0 = np.floor(v * H - 0.5).astype(int)
    for k in range(len(u)):
        cols = (j0[k] + np.arange(-1, 3)) % W
        rows = np.clip(i0[k] + np.arange(-1, 3), 0, H - 1)
        U, V = np.meshgrid((cols + 0.5) / W, (rows + 0.5) / H)
        face, sign, _ = NM.cube_face(U, V)
        one = len(set(zip(face.ravel().tolist(), sign.ravel().tolist()))) == 1
        assert flat[k] == one, (u[k], v[k])
    assert flat.any() and not flat.all()
