"""What the report says: actual parameter values, units once, per-engine memory, ꟻLIP next to
PSNR/SSIM, labels that do not overlap, no empty gate column after ``run``."""

import json
import re

import numpy as np
import pytest

from harness import metrics as M
from harness.report.html import svg_histogram

from harness_support import session_report


@pytest.fixture(scope="session")
def report():
    return session_report()


def _text(html):
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", html))


def test_scene_page_shows_the_values_used_not_default(report):
    out, results = report
    r = results[0]
    text = _text((out / f"{r.slug}.html").read_text())
    tol = r.frames["idm"].stats.get("tolerance")
    if tol is not None:                                   # the real renderer states its tolerance
        assert re.search(r"IDM tolerance \S+ world units \(default: 1e-09 × scene size", text)
    k = r.frames["reference"].stats["subdivisions"]
    assert f"reference k = {k} grid steps per texel (default)" in text
    assert "IDM tolerance default" not in text and "reference default" not in text


def test_units_are_never_doubled(report):
    out, results = report
    for page in out.glob("*.html"):
        html = page.read_text()
        assert "(texels) (texels)" not in html and "(deg) (deg)" not in html, page.name
    assert M.with_unit("position error (texels)", "texels") == "position error (texels)"
    assert M.with_unit("depth error", "world") == "depth error (world)"
    assert M.with_unit("image SSIM", "") == "image SSIM"


def test_index_has_units_percentages_and_no_gate_column_after_run(report):
    out, results = report
    html = (out / "index.html").read_text()
    heads = re.findall(r"<th>(.*?)</th>", html)
    assert "coverage mismatch (%)" in heads and "shadow mismatch (%)" in heads and "image PSNR (dB)" in heads
    assert "IDM (s)" in heads and "gate" not in heads
    r = results[1]
    pct = 100 * r.comparison.metrics["shadow_mismatch"]
    from harness.report import fmt

    table = html.split('<h2 id="scenes">')[1]
    row = table.split(f'href="{r.slug}.html"')[1].split("</tr>")[0]
    assert f">{fmt(pct)}<" in row                          # as a percentage, like the CLI prints it


def test_index_colours_the_gate_verdict(tmp_path):
    from harness.gate import Check
    from harness.report import build_report

    _, results = session_report()
    import copy

    rs = [copy.copy(r) for r in results]
    rs[0].checks = [Check(rs[0].label, "image_psnr", 10.0, 20.0, "min")]
    rs[1].checks = [Check(rs[1].label, "image_psnr", 30.0, 20.0, "min")]
    index = build_report(tmp_path / "g", rs, gate={"suite": "t", "breaches": rs[0].breaches, "n_checks": 2,
                                                   "wall": "scenes rendered and compared in 1.0 s"})
    html = index.read_text()
    assert '<span class="verdict fail">1 breach</span>' in html and '<span class="verdict pass">pass</span>' in html
    assert "<th>gate</th>" in html


def test_memory_is_measured_per_engine(report):
    out, results = report
    r = results[0]
    m = json.loads((out / r.slug / "metrics.json").read_text())
    mem = m["memory"]
    assert set(mem) >= {"idm", "reference", "bump"}
    for e, v in mem.items():
        if v["peak_rss_bytes"] is not None:
            assert v["peak_rss_bytes"] >= v["extra_rss_bytes"] >= 0
    html = (out / f"{r.slug}.html").read_text()
    assert "memory added by this engine" in html or "not measured" in html
    assert ">peak_rss_bytes<" not in html                 # the process-wide mark is not shown as the engine's


def test_flip_mean_and_map_next_to_psnr_and_ssim(report):
    out, results = report
    r = results[0]
    m = r.comparison.metrics
    assert 0.0 <= m["image_flip_mean"] <= 1.0 and m["image_flip_count"] == np.prod(r.scene.camera.resolution)
    assert (out / r.slug / "maps" / "image_flip.png").is_file()
    doc = json.loads((out / r.slug / "metrics.json").read_text())
    assert doc["idm_vs_reference"]["metrics"]["image_flip_mean"] == pytest.approx(m["image_flip_mean"])
    html = (out / f"{r.slug}.html").read_text()
    assert "<code>image_flip_mean</code>" in html
    assert html.index("image_ssim</code>") < html.index("image_flip_mean</code>")      # next to PSNR, SSIM


def test_flip_is_zero_for_identical_images_and_grows_with_the_difference():
    rng = np.random.default_rng(3)
    a = rng.random((24, 24, 3))
    assert np.all(M.flip_map(a, a) == 0.0)
    small = M.flip_map(np.clip(a + 0.02, 0, 1), a).mean()
    large = M.flip_map(np.clip(a + 0.2, 0, 1), a).mean()
    assert 0.0 < small < large <= 1.0


def test_histogram_marker_labels_do_not_overlap():
    v = np.linspace(0.0, 1.0, 1000)
    svg = svg_histogram(v, "x", "u", markers={"p95": 0.95, "p99": 0.99, "max": 1.0})
    labels = re.findall(r'<text x="([\d.]+)" y="([\d.]+)" text-anchor="(start|end)" class="mkt">(\w+)</text>', svg)
    assert len(labels) == 3
    boxes = []
    for x, y, anchor, name in labels:
        w = 6.0 * len(name) + 4
        x = float(x)
        boxes.append((x if anchor == "start" else x - w, x + w if anchor == "start" else x, float(y)))
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert a[2] != b[2] or a[1] <= b[0] or b[1] <= a[0], (a, b)
        assert 0 <= a[0] and a[1] <= 360                  # inside the picture


def test_bump_image_error_states_its_unit(report):
    out, results = report
    html = (out / f"{results[0].slug}.html").read_text()
    assert "bump mapping: image error</b> against the reference" in html
    assert re.search(r"max [\d.e-]+ sRGB", html.split("bump mapping: image error")[1])


def test_steps_per_hit_pixel_is_explained(report):
    out, results = report
    text = _text((out / f"{results[0].slug}.html").read_text())
    if "steps_mean" in text:
        assert "steps_mean is over every primary ray, misses included" in text
