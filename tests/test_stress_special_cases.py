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
    pages = SC.report_pages(SC.run_entries([result]))
    assert len(pages) == 1 and pages[0].slug == "special-cases"
    html = "".join(sec.html for sec in pages[0].sections)
    assert "paper" in html and "minmax" in html and "all rays" in html
    index = build_report(tmp_path / "rep", [result], pages=pages)
    assert (index.parent / "special-cases.html").is_file()
    assert (index.parent / "special-cases" / "0-minmax-flags.png").is_file()


def test_case_table_judges_like_the_main_report_and_says_who_is_believed():
    """The reference judges only where it certifies; the oracle judges where the reference does not
    back the method; each cell names the engine believed."""
    flags = np.zeros(5, np.uint32)
    ref = np.array([1.0, 2.0, np.inf, 4.0, 5.0])
    unc = np.array([False, True, True, False, False])          # the reference abstains on rays 1 and 2
    bf = np.array([1.0, np.inf, 3.0, 4.0, np.inf])             # the oracle skipped ray 4's thin crossing
    m = np.array([1.0, np.inf, 3.0, 4.0, 5.0])                 # the method: right everywhere
    skipped = np.array([False, False, False, False, True])
    tab = SC.case_table(flags, {"m": m}, ref_t=ref, bf_t=bf, texel=1.0, dt_tol=0.1, ref_uncertain=unc,
                        ref_bound=np.zeros(5), ref_verified=skipped)
    row = {r["case"]: r for r in tab.rows}["all rays"]
    vs_ref, vs_bf, ref_bf = row["m"]["ref"], row["m"]["bf"], row["ref_vs_bf"]
    # against the reference: rays 1, 2 are not judged (the main report leaves them out too)
    assert (vs_ref["miss"], vs_ref["extra"], vs_ref["off"], vs_ref["unjudged"]) == (0, 0, 0, 2)
    # against the oracle: ray 4 is backed by the certified reference, rays 1, 2 agree with the oracle
    assert (vs_bf["miss"], vs_bf["extra"], vs_bf["off"], vs_bf["reference_backed"]) == (0, 0, 0, 1)
    # the reference against the oracle: ray 4 is a crossing the oracle skipped
    assert (ref_bf["miss"], ref_bf["extra"], ref_bf["off"], ref_bf["oracle_missed"]) == (0, 0, 0, 1)
    html = SC.table_html(tab)
    assert 'class="bad"' not in html
    assert "not judged (reference uncertain)" in html and "backed by the certified reference" in html
    # a method wrong where the reference certifies: the reference is believed, in red
    wrong = np.array([1.5, np.inf, 3.0, 4.0, 5.0])
    tab = SC.case_table(flags, {"m": wrong}, ref_t=ref, bf_t=bf, texel=1.0, dt_tol=0.1, ref_uncertain=unc,
                        ref_bound=np.zeros(5), ref_verified=skipped)
    row = {r["case"]: r for r in tab.rows}["all rays"]
    assert row["m"]["ref"]["off"] == 1 and row["m"]["bf"]["off"] == 1
    html = SC.table_html(tab)
    # two red cells in each of the two rows shown ("all rays" and "ordinary (ii)": every ray is ordinary)
    assert html.count('class="bad"') == 4 and "the reference is believed" in html
    # wrong only where the reference abstains: judged by the oracle alone
    wrong = np.array([1.0, 2.5, 3.0, 4.0, 5.0])
    tab = SC.case_table(flags, {"m": wrong}, ref_t=ref, bf_t=bf, texel=1.0, dt_tol=0.1, ref_uncertain=unc,
                        ref_bound=np.zeros(5), ref_verified=skipped)
    row = {r["case"]: r for r in tab.rows}["all rays"]
    assert row["m"]["ref"]["extra"] == 0 and row["m"]["bf"]["extra"] == 1
    assert "the oracle is believed" in SC.table_html(tab)


def test_the_special_cases_page_agrees_with_the_main_report(tmp_path):
    """Where the main report finds no coverage mismatch, no cell against the reference is red."""
    from harness.runner import run_scene

    sc = idm.load_scene("fig6-spikes").with_resolution(24, 24)
    result = run_scene(sc, bump=False, view=False)
    entry = SC.run_entries([result])[0]
    row = {r["case"]: r for r in entry["table"].rows}["all rays"]
    m = result.comparison.metrics
    vs_ref = row["minmax"]["ref"]
    assert vs_ref["miss"] + vs_ref["extra"] == m["coverage_mismatch_pixels"]
    assert vs_ref["unjudged"] == int(np.count_nonzero(result.frames["reference"].uncertain))
    assert set(entry["table"].timings) >= {"minmax", "paper"}
