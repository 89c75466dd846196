"""The method-independent classification of special cases and the per-case tables."""

import numpy as np

import idm
from harness import special_cases as SC
from idm import hits as H


def sphere():
    return idm.load_scene({"camera": {"eye": [0, 0.3, 4], "look_at": [0, 0, 0], "resolution": [16, 16]},
                           "objects": [{"surface": "sphere", "radius": 1.0,
                                        "displacement": {"texture": "noise", "params": {"size": [16, 8], "seed": 1},
                                                         "scale": 0.2}}]})


def one(sc, o, d, **kw):
    return int(SC.classify(sc, np.array([o], float), np.array([d], float), **kw)[0])


def test_classify_names_the_geometric_cases_of_constructed_rays():
    sc = sphere()
    # straight down the axis: axis plane, through the axis at the pole
    f = one(sc, [0, 0, 3], [0, 0, -1])
    assert f & H.AXIS_PLANE and f & H.POLE and f & H.THROUGH_AXIS
    # passing between the bounds at the equator, horizontally: silhouette + equator plane
    f = one(sc, [-3, 1.1, 0.0], [1, 0, 0.001])
    assert f & H.SILHOUETTE and not f & H.AXIS_PLANE
    # crossing the equator obliquely through the shell
    d = np.array([0.0, 1.0, 0.3]) / np.linalg.norm([0.0, 1.0, 0.3])
    f = one(sc, np.array([0.3, -1.1, 0.0]) - 3 * d, d)
    assert f & H.EQUATOR
    # crossing the seam (y = 0, x > 0) inside the shell
    f = one(sc, [1.05, -2, 0.2], [0, 1, 0])
    assert f & H.SEAM
    # starting inside the shell
    f = one(sc, [1.1, 0.01, 0.0], [0, 1, 0])
    assert f & H.INSIDE_SHELL
    # an ordinary ray through the middle of the visible disc
    f = one(sc, [0.2, 0.3, 4], [0, 0.1, -1], t_stop=np.array([3.0]))
    assert f & SC.GEOMETRIC_BITS == 0


def test_case_table_counts_misses_extras_and_offsets():
    flags = np.array([0, H.POLE, H.POLE | H.SEAM, 0], np.uint32)
    ref = np.array([1.0, 2.0, np.inf, 4.0])
    m = np.array([1.0, np.inf, 3.0, 4.5])
    tab = SC.case_table(flags, {"m": m}, ref_t=ref, texel=1.0, dt_tol=0.1)
    rows = {r["case"]: r for r in tab.rows}
    assert rows["all rays"]["m"]["ref"] == {**rows["all rays"]["m"]["ref"], "miss": 1, "extra": 1, "off": 1}
    assert rows["pole"]["rays"] == 2 and rows["pole"]["m"]["ref"]["miss"] == 1
    assert rows["ordinary (ii)"]["rays"] == 2 and rows["ordinary (ii)"]["m"]["ref"]["off"] == 1
    assert "miss/extra/off" in SC.format_table(tab, against=("ref",))


def test_verify_crossing_sees_what_a_coarse_march_skips():
    # a ray passing 1e-12 from the pole: u sweeps half a turn in a vanishing t interval
    sc = sphere()
    o = np.array([1e-12, 0.0, 1.1]) - 4 * np.array([0.6, 0.0, -0.8])
    d = np.array([0.6, 0.0, -0.8])
    from idm import intersect

    h = intersect(sc, o[None], d[None], method="minmax")
    if h.hit[0]:
        t = SC.verify_crossing(sc, o, d, h.t[0], window=0.05)
        assert np.isfinite(t)
    # and nothing is "verified" in empty space
    assert np.isinf(SC.verify_crossing(sc, np.array([5.0, 5, 5]), np.array([1.0, 0, 0]), 1.0, 0.5))


def test_special_cases_page_for_a_run_report(tmp_path):
    # the page provider for `run` reports: reuses the method run rendered, renders the
    # other one, and writes the per-case table with both methods' flag overlays
    from harness.report import build_report
    from harness.runner import run_scene

    sc = idm.load_scene("fig6-spikes").with_resolution(16, 16)
    result = run_scene(sc, method="paper", bump=False)
    pages = SC.report_pages([result])
    assert len(pages) == 1 and pages[0].slug == "special-cases"
    html = "".join(sec.html for sec in pages[0].sections)
    assert "paper" in html and "minmax" in html and "all rays" in html
    index = build_report(tmp_path / "rep", [result], pages=pages)
    assert (index.parent / "special-cases.html").is_file()
    assert (index.parent / "special-cases" / "0-minmax-flags.png").is_file()
