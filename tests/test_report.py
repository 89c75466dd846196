"""The HTML report: complete, self-contained, atomic, extensible; inspector data exact."""

import base64
import json
import re
import zlib
from pathlib import Path

import numpy as np
import pytest

from harness.cli import UsageError
from harness.report import MARKER, Page, Section, build_report, is_report_folder
from harness.report.inspector import pack

from harness_support import session_report

URL_ATTR = re.compile(r'\b(?:src|href)="([^"]*)"')


@pytest.fixture(scope="session")
def report():
    return session_report()


def _pages(out):
    return sorted(out.glob("*.html"))


def test_report_has_index_scene_pages_and_marker(report):
    out, results = report
    assert (out / "index.html").is_file() and is_report_folder(out)
    for r in results:
        assert (out / f"{r.slug}.html").is_file()
        assert (out / r.slug / "metrics.json").is_file()
        for e in ("idm", "reference", "bump"):
            assert (out / r.slug / f"{e}.png").is_file() and (out / r.slug / f"{e}.exr").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["scenes"]) == {r.slug for r in results}


def test_report_links_resolve_inside_the_folder(report):
    out, _ = report
    for page in _pages(out):
        for url in URL_ATTR.findall(page.read_text()):
            if url.startswith(("#", "data:")):
                continue
            assert ":" not in url.split("/")[0], f"{page.name}: external or absolute URL {url}"
            target = (out / url.split("#")[0]).resolve()
            assert out.resolve() in target.parents and target.is_file(), f"{page.name}: missing {url}"


def test_report_pages_need_no_network(report):
    out, _ = report
    for page in _pages(out):
        text = page.read_text()
        assert "<link" not in text and "@import" not in text and "url(" not in text
        # the only http URL allowed is the SVG namespace, which is never fetched
        assert set(re.findall(r"https?://[^\s\"'<>]+", text)) <= {"http://www.w3.org/2000/svg"}


def _decode(page_text):
    meta = json.loads(re.search(r'id="inspector-meta">(.*?)</script>', page_text, re.S).group(1))
    blob = re.search(r'id="inspector-data">(.*?)</script>', page_text, re.S).group(1)
    raw = zlib.decompress(base64.b64decode(blob))
    out = {}
    for a in meta["arrays"]:
        chunk = np.frombuffer(raw[a["offset"]:a["offset"] + a["bytes"]], np.uint8)
        n = a["bytes"] // a["itemsize"]
        data = chunk.reshape(a["itemsize"], n).T.copy().view(np.dtype(a["dtype"])).ravel()
        out[a["name"]] = data.reshape(n // a["comps"], a["comps"]) if a["comps"] > 1 else data
    return meta, out


def test_report_inspector_data_round_trips(report):
    out, results = report
    r = results[0]
    meta, data = _decode((out / f"{r.slug}.html").read_text())
    W, H = r.scene.camera.resolution
    assert (meta["width"], meta["height"]) == (W, H)
    for e in ("idm", "reference"):
        f = r.frames[e]
        t = np.where(f.hit, f.t, np.nan).ravel().astype(np.float32)
        np.testing.assert_array_equal(data[f"{e}.t"], t)
        np.testing.assert_array_equal(data[f"{e}.object_id"], f.object_id.ravel())
        np.testing.assert_array_equal(data[f"{e}.flags"], f.flags.ravel())
        np.testing.assert_allclose(data[f"{e}.normal"][f.hit.ravel()], f.normal[f.hit], atol=1e-3)
    np.testing.assert_array_equal(data["err.position_error"],
                                  r.comparison.maps["position_error"].ravel().astype(np.float32))


def test_report_inspector_data_of_512x512_stays_small(report):
    """Size budget: a 512x512 page's pixel data in base64 (smooth synthetic frames
    with the hit pattern tiled from a real render) stays under 12 MB."""
    _, results = report
    r = results[0]
    big = _upscale(r, 16)
    manifest, blob = pack(big, [(n, n, "") for n in big.comparison.maps])
    assert (manifest["width"], manifest["height"]) == (512, 512)
    assert len(blob) < 12e6, f"{len(blob) / 1e6:.1f} MB"


def _upscale(r, k):
    """A SceneResult with every frame and map repeated k x k (nearest)."""
    import copy
    from dataclasses import fields

    from idm.hits import Frame

    big = copy.copy(r)
    W, H = r.scene.camera.resolution
    big.scene = r.scene.with_resolution(W * k, H * k)

    def rep(a):
        return np.repeat(np.repeat(a, k, axis=0), k, axis=1)

    big.frames = {e: Frame(**{fl.name: rep(getattr(f, fl.name)) for fl in fields(Frame) if fl.name != "stats"},
                           stats=f.stats) for e, f in r.frames.items()}
    cmp = copy.copy(r.comparison)
    cmp.maps = {n: rep(m) for n, m in r.comparison.maps.items()}
    cmp.masks = {n: rep(m) for n, m in r.comparison.masks.items()}
    big.comparison = cmp
    if r.bump_comparison is not None:
        b = copy.copy(r.bump_comparison)
        b.maps = {n: rep(m) for n, m in r.bump_comparison.maps.items()}
        big.bump_comparison = b
    return big


def test_report_replaces_a_previous_report_and_leaves_no_temporaries(report, tmp_path):
    _, results = report
    out = tmp_path / "rep"
    build_report(out, results[:1], title="first")
    (out / "stale.txt").write_text("from the first report")
    build_report(out, results[:1], title="second")
    assert "second" in (out / "index.html").read_text()
    assert not (out / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_report_refuses_a_folder_that_is_not_ours(report, tmp_path):
    _, results = report
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    with pytest.raises(UsageError, match="not an idm-harness report"):
        build_report(out, results[:1])
    assert (out / "thesis.tex").read_text() == "precious" and not (out / MARKER).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_report_failure_keeps_the_previous_report(report, tmp_path):
    _, results = report
    out = tmp_path / "rep"
    build_report(out, results[:1], title="good")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))

    class Boom:
        def __str__(self):
            raise RuntimeError("boom while writing")

    with pytest.raises(RuntimeError, match="boom"):
        build_report(out, results[:1], title="bad", pages=[Page("extra", "Extra", files={"x.txt": Boom()})])
    assert "good" in (out / "index.html").read_text()
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_report_accepts_extra_pages_and_sections(report, tmp_path):
    _, results = report
    r = results[0]
    r_extra = type(r)(**{**r.__dict__, "extra_sections": [Section("Notes from trace", "<p id=tr>traced</p>")]})
    page = Page("special-cases", "Special cases", sections=[Section("Poles", "<img src='special-cases/p.png'>")],
                files={"p.png": (Path(__file__).parent / "harness_support.py").read_bytes()}, summary="hard rays")
    out = tmp_path / "rep"
    build_report(out, [r_extra], pages=[page], index_sections=[Section("Extra table", "<table id=xt></table>")])
    index = (out / "index.html").read_text()
    assert 'href="special-cases.html"' in index and "id=xt" in index and "hard rays" in index
    assert "Special cases" in (out / f"{r.slug}.html").read_text()          # in the navigation
    assert "<p id=tr>traced</p>" in (out / f"{r.slug}.html").read_text()
    assert (out / "special-cases" / "p.png").is_file() and (out / "special-cases.html").is_file()


def test_report_rejects_a_page_slug_that_collides(report, tmp_path):
    _, results = report
    with pytest.raises(ValueError, match="collides"):
        build_report(tmp_path / "rep", results[:1], pages=[Page("index", "x")])


def test_report_with_only_extra_pages(tmp_path):
    """Commands without scenes (stress, figures) can still use the builder."""
    out = tmp_path / "rep"
    build_report(out, [], title="stress", pages=[Page("hard", "Hard cases", [Section("a", "<p>x</p>")])])
    assert "Hard cases" in (out / "index.html").read_text() and (out / "hard.html").is_file()


def test_report_shows_the_reference_error_and_a_3d_view(report):
    import pyvista as pv

    out, results = report
    for r in results:
        html = (out / f"{r.slug}.html").read_text()
        assert 'id="reference-error"' in html and "reference_uncertain.png" in html
        poly = pv.read(str(out / r.slug / "view3d" / "reference.vtp"))
        assert {"attributable_error_texels", "reference_bound", "object_id"} <= set(poly.point_data.keys())
        assert "triangle_bound" in poly.cell_data.keys()
        bound = np.asarray(poly.point_data["reference_bound"])
        assert np.isfinite(bound).any() and np.nanmax(bound) <= np.nanmax(r.frames["reference"].bound[
            r.frames["reference"].hit & ~r.frames["reference"].uncertain])
        for png in ("view_error.png", "view_bound.png"):
            assert (out / r.slug / "view3d" / png).stat().st_size > 1000


def test_index_warns_when_the_reference_limits_a_comparison(tmp_path):
    import reference_mesh
    from harness import runner
    from harness.report import build_report
    from harness_support import tiny_scene

    scene = tiny_scene("sphere", camera={"resolution": [16, 16]})
    facet = lambda s, **kw: reference_mesh.render(s, subdivisions=1)      # noqa: E731 - a facet reference
    res = runner.run_scene(scene, bump=False, engines={"reference": facet})
    index = build_report(tmp_path / "rep", [res])
    text = index.read_text()
    assert 'id="reference-limits"' in text and "certifies nothing" in text
    assert "idm-harness run" in text and "--subdivisions" in text


# --------------------------------------------------------------------------- colours, legends, image scores

def test_the_built_in_magma_table_is_matplotlibs():
    from matplotlib import colormaps

    from harness.report.images import _lut

    want = np.round(colormaps["magma"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)
    assert np.array_equal(_lut("magma"), want)


@pytest.mark.parametrize("shape, win", [((64, 64, 3), 7), ((33, 50, 3), 7), ((5, 9, 3), 5), ((40, 40, 3), 3)])
def test_ssim_is_scikit_images(shape, win):
    from skimage.metrics import structural_similarity

    from harness.metrics import image_scores, ssim

    rng = np.random.default_rng(sum(shape) + win)
    a = rng.random(shape)
    b = np.clip(a + rng.normal(0.0, 0.05, shape), 0.0, 1.0)
    want = structural_similarity(a, b, data_range=1.0, channel_axis=2, win_size=win)
    assert ssim(a, b, win) == pytest.approx(want, abs=1e-14)
    psnr, _ = image_scores(b, a)
    assert psnr == pytest.approx(10 * np.log10(1.0 / np.mean((a - b) ** 2)), rel=1e-15)


def test_annotated_png_shows_the_map_its_bar_and_labels(tmp_path):
    """The map enlarged by a whole factor (each pixel a square block), the bar running from the colour
    map's top (vmax) down to its bottom, and text (dark pixels) beside the bar and above the map."""
    import OpenImageIO as oiio

    from harness.report import images as I

    v = np.random.default_rng(3).random((48, 64)) ** 4
    hm = I.heatmap(v, unit="texels")
    p = I.write_legend_png(tmp_path / "m.png", hm, title="position error")
    a = oiio.ImageBuf(str(p)).get_pixels(oiio.UINT8)
    f = -(-256 // 64)
    top, pad = 10 + I.LEGEND_FONT_PX + 8, 10
    shown = a[top:top + 48 * f, pad:pad + 64 * f]
    assert np.array_equal(shown, np.repeat(np.repeat(hm.rgb, f, 0), f, 1))
    bx = pad + 64 * f + pad
    lut = I._lut("magma")
    assert np.array_equal(a[top, bx + 8], lut[-1]) and np.array_equal(a[top + 48 * f - 1, bx + 8], lut[0])
    labels = a[top:top + 48 * f, bx + 16 + 6:]
    assert (labels.max(axis=-1) < 100).sum() > 50                     # tick labels drawn
    assert (a[:top - 4, pad:].max(axis=-1) < 100).sum() > 50         # the title


def test_flag_legend_says_what_each_flag_means_and_that_flags_describe_rays():
    """Each flag of the legend is explained; a silhouette is painted on misses too, and that is said
    (the flag is a property of the ray: most silhouette rays miss the surface)."""
    import idm
    from idm import hits as H
    from harness.report.html import esc, swatch_legend
    from harness.report.images import COVERAGE_COLOURS, FLAG_COLOURS, FLAG_MEANINGS

    assert set(FLAG_MEANINGS) == set(H.FLAG_NAMES.values()) == set(FLAG_COLOURS)
    text = swatch_legend({k: FLAG_COLOURS[k] for k in ("silhouette", "pole")}, {"silhouette": 7, "pole": 2})
    assert esc(FLAG_MEANINGS["silhouette"]) in text and "(7)" in text and "flagged pixel need not show" in text
    assert "need not show" not in swatch_legend(COVERAGE_COLOURS)
    frame = idm.render(idm.load_scene("fig6-spikes").with_resolution(32, 32))
    sil = (frame.flags & H.SILHOUETTE) != 0
    assert np.any(sil & ~frame.hit) and np.any(sil & frame.hit)           # why the legend says so


def test_blinn_vs_geometric_sits_under_the_shading_model_not_under_idm_errors(report):
    out, results = report
    text = (out / f"{results[0].slug}.html").read_text()
    diff = text.index('id="differences"')
    model = text.index('id="shading-model"')
    blinn = text.index("maps/blinn_vs_geometric_deg.png")
    assert diff < model < blinn and text.index("maps/position_error.png") < model
    assert "not an IDM error" in text[model:blinn]


def test_timings_tables_list_no_unset_knob_and_no_idm_setting_for_bump(report):
    out, results = report
    text = (out / f"{results[0].slug}.html").read_text()
    timings = text[text.index('id="timings"'):]
    timings = timings[:timings.index("</div></div>") if "</div></div>" in timings else None]
    assert "None" not in timings
    bump = timings[timings.index("bump"):] if "bump" in timings else ""
    assert "<td>tolerance</td>" not in bump and "<td>engine</td>" not in bump
