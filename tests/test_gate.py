"""idm-harness gate: suites are validated, thresholds judged, regressions caught,
reference frames cached, and the outputs (JUnit XML, JSON summary, report) written."""

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from harness import engines as harness_engines, runner
from harness.cache import FrameCache, frame_key
from harness.code_version import engine_version
from harness.cli import UsageError, main
from harness.gate import Check, load_suite, suggest
from perturbed_frames import perturb

from harness_support import PLANE, SPHERE, tiny_scene

CI_SUITE = Path(__file__).resolve().parents[1] / "harness" / "suites" / "ci.toml"
GATED = ("coverage_mismatch", "coverage_mismatch_interior", "position_error_texels_p99",
         "normal_angle_deg_median", "shadow_mismatch", "image_psnr")


def _toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def write_scene(path, data):
    lines = []

    def table(prefix, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict) and not (isinstance(v, list) and v
                                                                                   and isinstance(v[0], dict))}
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append(f"[{prefix}{k}]")
                table(f"{prefix}{k}.", v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}{k}]]")
                    table(f"{prefix}{k}.", item)

    table("", data)
    path.write_text("\n".join(lines) + "\n")
    return path


def write_suite(tmp_path, thresholds, name="tiny", scenes=None):
    write_scene(tmp_path / "sphere.toml", SPHERE)
    write_scene(tmp_path / "plane.toml", PLANE)
    thr = "\n".join(f"{k} = {_toml_value(v)}" for k, v in thresholds.items())
    body = scenes or '[[scenes]]\nscene = "sphere.toml"\n\n[[scenes]]\nscene = "plane.toml"\nlabel = "plane"\n'
    p = tmp_path / f"{name}.toml"
    p.write_text(f'name = "{name}"\n[defaults]\nresolution = [32, 32]\n[thresholds]\n{thr}\n\n{body}')
    return p


def run_gate(tmp_path, suite, *extra):
    out = tmp_path / "gate-report"
    rc = main(["gate", str(suite), "--out", str(out), "--cache-dir", str(tmp_path / "cache"), "-q",
               "--no-annotated", *extra])
    return rc, out


def _measure(tmp_path, capsys):
    """Honest metrics of the tiny suite (a calibration run)."""
    suite = write_suite(tmp_path, {m: (1e9 if m != "image_psnr" else 0.0) for m in GATED})
    rc, out = run_gate(tmp_path, suite, "--calibrate")
    assert rc == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    return {label: s["metrics"] for label, s in summary["scenes"].items()}


def _thresholds_from(measured, margin=2.0):
    thr = {}
    for m in GATED:
        vals = [s[m] for s in measured.values()]
        if m == "image_psnr":
            thr[m] = {"min": min(v for v in vals if v != "inf" and v is not None) - 3.0 if any(
                v not in ("inf", None) for v in vals) else 99.0}
        else:
            thr[m] = {"max": max(max(vals) * margin, 1e-4 if "coverage" in m or "shadow" in m else 1e-6)}
    return thr


def test_gate_passes_the_honest_build_and_catches_a_perturbed_frame(tmp_path, capsys, monkeypatch):
    measured = _measure(tmp_path, capsys)
    suite = write_suite(tmp_path, _thresholds_from(measured))
    rc, out = run_gate(tmp_path, suite)
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "BREACH" not in printed and "pass" in printed
    assert json.loads((out / "summary.json").read_text())["passed"] is True

    honest_idm = harness_engines.RENDERERS["idm"]

    def regressed(scene, **kw):        # a "change" that moves every hit by 0.1 and loses interior pixels
        return perturb(honest_idm(scene, **kw), position=0.1, drop_interior=6, seed=3)

    monkeypatch.setitem(harness_engines.RENDERERS, "idm", regressed)
    rc, out = run_gate(tmp_path, suite)
    printed = capsys.readouterr().out
    assert rc == 1
    lines = [ln for ln in printed.splitlines() if ln.startswith("BREACH")]
    assert any("position_error_texels_p99" in ln for ln in lines), printed
    assert any("coverage_mismatch_interior" in ln for ln in lines), printed
    for ln in lines:                                     # scene, metric, value, threshold on one line
        _, scene, metric, eq, value, op, word, threshold = ln.split()[:8]
        assert scene in ("tiny-sphere", "plane") and eq == "=" and word == "threshold"
        assert (float(value) > float(threshold)) if op == ">" else (op == "<" and metric == "image_psnr"
                                                                    and float(value) < float(threshold))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] is False and summary["n_breaches"] == len(lines)
    junit = ET.parse(out / "junit.xml").getroot()
    suite_el = junit.find("testsuite")
    assert int(suite_el.get("failures")) == len(lines)
    assert int(suite_el.get("tests")) == 2 * len(GATED)
    assert "BREACH" in (out / "index.html").read_text() or "breach" in (out / "index.html").read_text()


def test_ci_gate_catches_idm_heights_off_by_1e7_of_the_scene(tmp_path, capsys, monkeypatch):
    """Against the certified reference the shipped CI thresholds pass the real IDM and catch
    an IDM whose every hit is off the surface by 1e-7 of the scene size (a height error the
    facet reference, off by ~1e-3, could not see)."""
    only = [a for label in ("cone-midpoint4", "plane-shadows") for a in ("--only", label)]
    rc, out = run_gate(tmp_path, CI_SUITE, *only)
    printed = capsys.readouterr().out
    assert rc == 0, printed
    summary = json.loads((out / "summary.json").read_text())
    for s in summary["scenes"].values():
        assert s["metrics"]["reference_certified"] == 1

    honest_idm = harness_engines.RENDERERS["idm"]

    def off_by_1e7(scene, **kw):
        return perturb(honest_idm(scene, **kw), position=1e-7 * scene.length_scale())

    monkeypatch.setitem(harness_engines.RENDERERS, "idm", off_by_1e7)
    rc, out = run_gate(tmp_path, CI_SUITE, *only)
    printed = capsys.readouterr().out
    assert rc == 1, printed
    lines = [ln for ln in printed.splitlines() if ln.startswith("BREACH")]
    assert {ln.split()[1] for ln in lines if "position_error_attributable_texels_p99" in ln} == {
        "cone-midpoint4", "plane-shadows"}, printed


def test_gate_catches_idm_with_a_loosened_tolerance(tmp_path, capsys):
    """The shipped CI thresholds pass the honest build on two of the CI scenes and
    fail when IDM's tolerance is loosened to a sizeable fraction of a texel."""
    suite = load_suite(str(CI_SUITE))
    labels = [s.label for s in suite.scenes if s.scene.objects[0].texture.shape[1] <= 64][:2]
    assert labels
    only = [a for label in labels for a in ("--only", label)]
    rc, out = run_gate(tmp_path, CI_SUITE, *only)
    printed = capsys.readouterr().out
    assert rc == 0, printed
    rc, out = run_gate(tmp_path, CI_SUITE, *only, "--tolerance", "0.05")
    printed = capsys.readouterr().out
    assert rc == 1, printed
    assert "BREACH" in printed


def test_gate_caches_reference_frames_by_content_parameters_and_version(tmp_path, monkeypatch):
    calls = []
    real_ref = harness_engines.RENDERERS["reference"]

    def counting(scene, **kw):
        calls.append(scene.name)
        return real_ref(scene, **kw)

    monkeypatch.setitem(harness_engines.RENDERERS, "reference", counting)
    cache = FrameCache(tmp_path / "cache")
    scene = tiny_scene("sphere", camera={"resolution": [16, 16]})
    idm_stub = {"idm": lambda s, **kw: real_ref(s, subdivisions=1)}
    a = runner.run_scene(scene, cache=cache, bump=False, subdivisions=1, engines=idm_stub)
    b = runner.run_scene(scene, cache=cache, bump=False, subdivisions=1, engines=idm_stub)
    assert len(calls) == 1 and (cache.hits, cache.misses) == (1, 1)
    assert b.cached["reference"] and not a.cached["reference"]
    for field in ("hit", "t", "normal", "uv", "shadow", "image", "flags"):
        np.testing.assert_array_equal(getattr(a.frames["reference"], field), getattr(b.frames["reference"], field))
    assert b.frames["reference"].stats["triangles"] == a.frames["reference"].stats["triangles"]
    # other content, other parameters: other keys
    other = tiny_scene("sphere", camera={"resolution": [16, 12]})
    v = engine_version("reference_mesh")
    keys = {frame_key(scene, "reference_mesh", {"subdivisions": 1}, v),
            frame_key(scene, "reference_mesh", {"subdivisions": 2}, v),
            frame_key(other, "reference_mesh", {"subdivisions": 1}, v),
            frame_key(scene, "reference_mesh", {"subdivisions": 1}, v + "-changed")}
    assert len(keys) == 4
    # a corrupt entry is a miss, not a crash, and is rewritten
    for p in (tmp_path / "cache").glob("*.npz"):
        p.write_bytes(b"not a zip")
    runner.run_scene(scene, cache=cache, bump=False, subdivisions=1, engines=idm_stub)
    assert len(calls) == 2
    # disabled: nothing read or written
    off = FrameCache(tmp_path / "cache-off", enabled=False)
    runner.run_scene(scene, cache=off, bump=False, subdivisions=1, engines=idm_stub)
    assert not (tmp_path / "cache-off").exists()


def test_gate_no_cache_flag_writes_no_cache(tmp_path, capsys):
    suite = write_suite(tmp_path, {"coverage_mismatch": 1.0},
                        scenes='[[scenes]]\nscene = "sphere.toml"\nresolution = [16, 16]\n')
    rc, _ = run_gate(tmp_path, suite, "--no-cache")
    assert rc == 0
    assert not (tmp_path / "cache").exists()
    rc, _ = run_gate(tmp_path, suite)
    assert rc == 0 and any((tmp_path / "cache").glob("*.npz"))


def test_gate_calibrate_writes_suggestions(tmp_path, capsys):
    suite = write_suite(tmp_path, {"coverage_mismatch": 0.0, "image_psnr": 200.0},
                        scenes='[[scenes]]\nscene = "sphere.toml"\nresolution = [16, 16]\n')
    rc, out = run_gate(tmp_path, suite, "--calibrate")
    printed = capsys.readouterr().out
    assert rc == 0 and "suggested" in printed
    text = (out / "calibration.toml").read_text()
    assert "coverage_mismatch" in text and 'margin 3x"' not in text
    assert "(3x measured, 0, is below it)" in text and "capped at 40 dB" in text
    import tomllib
    assert tomllib.loads(text.replace("[scenes.thresholds]", "[t]"))["t"]["image_psnr"]["min"] == 40.0
    # the page: a calibration, not a verdict (the suite's coverage_mismatch = 0 may well breach), the
    # command as typed (with --calibrate), and each suggestion's unit beside it
    index = (out / "index.html").read_text()
    assert "calibration (measured, not judged; exit 0)" in index and "Gate <b>tiny</b>: <span" not in index
    assert "--calibrate</td>" in index and "<th>unit</th>" in index and "<td>fraction</td>" in index


def test_suggest_applies_the_margin_in_the_right_direction():
    assert suggest("position_error_texels_p99", 0.1, "max", 2.0) == pytest.approx(0.2)
    assert suggest("position_error_texels_p99", 0.00204406, "max", 3.0) == pytest.approx(0.0062)   # rounded up
    assert suggest("coverage_mismatch_interior", 0.0, "max", 2.0) == pytest.approx(0.001)          # floor
    assert suggest("image_psnr", 40.0, "min", 2.0) == pytest.approx(36.9)                          # -3.01 dB
    assert suggest("image_psnr", 90.0, "min", 3.0) == pytest.approx(40.0)                          # capped
    assert suggest("image_ssim", 0.99, "min", 2.0) == pytest.approx(0.98)
    assert suggest("image_ssim", 1.0, "min", 3.0) == pytest.approx(0.999)


def test_suggest_keeps_a_yes_no_metric_and_whole_counts_and_floors_every_pixel_fraction():
    """reference_certified (0 / 1) is not divided by the margin (1 / 3 would read as "a third of the
    frame may go unproven"); a count of pixels stays a whole number (a measured 0 stays 0, not 1e-9);
    the reference's uncertain fractions get the pixel floor of the other fractions, the raw position
    error the float64 floor of the attributable one."""
    from harness.gate.calibrate import FRACTION_FLOOR, note

    assert suggest("reference_certified", 1.0, "min", 3.0) == 1.0
    assert note("reference_certified", 1.0, "min", 3.0) == "measured 1; a yes/no metric: the measured value, no margin"
    assert suggest("invalid_hits", 0.0, "max", 3.0) == 0.0 and suggest("invalid_hits", 2.0, "max", 2.5) == 5.0
    assert note("invalid_hits", 0.0, "max", 3.0) == "measured 0; a count: 3x, rounded up to a whole number"
    assert suggest("reference_uncertain", 0.0, "max", 3.0) == FRACTION_FLOOR["coverage_mismatch"]
    assert suggest("reference_uncertain_shadow_share", 0.0, "max", 3.0) == FRACTION_FLOOR["shadow_mismatch"]
    assert suggest("position_error_texels_p99", 1.7e-8, "max", 3.0) == \
        suggest("position_error_attributable_texels_p99", 1.7e-8, "max", 3.0) == pytest.approx(3e-7)


def test_calibration_notes_say_what_the_suggestion_did():
    """A floor is called a floor, a cap a cap; a per-pixel error is never suggested below the float64
    floor that ci.toml states (3e-7 texels), whatever 3x the measured value is."""
    from harness.gate.calibrate import ERROR_FLOOR, note

    assert suggest("position_error_attributable_texels_p99", 9e-9, "max", 3.0) == pytest.approx(3e-7)
    assert note("position_error_attributable_texels_p99", 9e-9, "max", 3.0) == \
        "measured 9e-09; the floor 3e-07 (3x measured, 2.7e-08, is below it)"
    assert note("coverage_mismatch", 0.0, "max", 3.0) == "measured 0; the floor 0.002 (3x measured, 0, is below it)"
    assert note("image_psnr", 195.864, "min", 3.0) == "measured 195.864 dB; capped at 40 dB (measured - 4.8 dB is 191.1)"
    assert note("image_psnr", 40.0, "min", 2.0) == "measured 40 dB; minus 3.0 dB (2x the mean squared error)"
    assert note("position_error_texels_p99", 0.00204406, "max", 3.0) == "measured 0.00204406; 3x, rounded up"
    assert note("image_flip_mean", 0.0, "max", 3.0) == "measured 0; 1e-09, the smallest bound proposed (3x measured is below it)"
    ci = load_suite("ci")
    for entry in ci.scenes:                      # the shipped suite's bounds sit at or above the floors
        for m, thr in entry.thresholds.items():
            if m in ERROR_FLOOR:
                assert thr.value >= ERROR_FLOOR[m], (entry.label, m)


def test_a_misspelt_metric_or_key_gets_a_suggestion(tmp_path):
    p = tmp_path / "s.toml"
    for body, want in (('[thresholds]\nimage_pnsr = 40\n[[scenes]]\nscene = "default"\n', "(did you mean 'image_psnr'?)"),
                       ('[[scenes]]\nscene = "default"\nsubdivision = 2\n', "(did you mean 'subdivisions'?)"),
                       ('[[scenes]]\nscene = "default"\nmethod = "minmx"\n', "(did you mean 'minmax'?)"),
                       ('[[scenes]]\nscene = "fig13-cub"\n', "(did you mean 'fig13-cube'?)")):
        p.write_text(body)
        with pytest.raises((UsageError, ValueError)) as err:
            load_suite(str(p))
        assert str(err.value).endswith(want), str(err.value)
    with pytest.raises(UsageError, match=r"did you mean 'ci'\?\)$"):
        load_suite("cii")


def test_check_treats_nan_as_a_breach():
    assert not Check("s", "position_error_max", math.nan, 1.0, "max").ok
    assert Check("s", "image_psnr", math.inf, 30.0, "min").ok
    assert not Check("s", "image_psnr", 29.0, 30.0, "min").ok


# --------------------------------------------------------------------------- suite validation

@pytest.mark.parametrize("body, message", [
    ('[[scenes]]\nscene = "default"\ncolour = 1\n', "scenes[0].colour: expected one of the keys"),
    ('[thresholds]\nposition_eror_p99 = 1.0\n[[scenes]]\nscene = "default"\n',
     "thresholds.position_eror_p99: expected a metric name"),
    ('[thresholds]\nimage_psnr = "high"\n[[scenes]]\nscene = "default"\n', "thresholds.image_psnr: expected a finite"),
    ('[thresholds]\nimage_psnr = { max = 1, min = 2 }\n[[scenes]]\nscene = "default"\n', "exactly one of max or min"),
    ('name = "x"\n', "scenes: expected a non-empty array"),
    ('[[scenes]]\nscene = "no-such-scene"\n', "scenes[0].scene:"),
    ('[[scenes]]\nscene = "default"\nresolution = [0, 3]\n', "scenes[0].resolution: expected [width, height]"),
    ('[[scenes]]\nscene = "default"\nmethod = "fast"\n', "scenes[0].method: expected one of minmax, paper"),
    ('[[scenes]]\nscene = "default"\n[[scenes]]\nscene = "default"\n', "scenes[1].label: expected a label not used"),
    ('[defaults]\nsubdivisions = 0\n[[scenes]]\nscene = "default"\n', "defaults.subdivisions: expected a positive"),
    ("[[scenes]\n", "TOML syntax"),
])
def test_load_suite_rejects_bad_input_with_file_key_and_expectation(tmp_path, body, message):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    with pytest.raises((UsageError, ValueError)) as err:
        load_suite(str(p))
    assert str(err.value).startswith(str(p)) and message in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


def test_gate_bad_suite_is_one_line_and_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('[[scenes]]\nscene = "default"\nresolution = "big"\n')
    rc = main(["gate", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "resolution" in err
    assert main(["gate", str(tmp_path / "missing.toml")]) == 2
    assert "expected an existing suite file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_gate_only_rejects_unknown_labels(capsys):
    assert main(["gate", "ci", "--only", "nope"]) == 2
    assert "--only" in capsys.readouterr().err


# --------------------------------------------------------------------------- the shipped CI suite

def test_ci_suite_covers_surfaces_reconstructions_methods_and_shadows():
    suite = load_suite("ci")
    surfaces = {o.surface.name for s in suite.scenes for o in s.scene.objects}
    interps = {o.texture.interpolation for s in suite.scenes for o in s.scene.objects}
    assert surfaces == {"sphere", "cylinder", "cone", "plane"}
    assert len(interps) >= 2
    assert {s.method for s in suite.scenes} == {"minmax", "paper"}
    assert all(s.scene.lights for s in suite.scenes)
    assert all("shadow_mismatch" in s.thresholds or "shadow_mismatch_interior" in s.thresholds
               for s in suite.scenes)
    for s in suite.scenes:
        W, H = s.scene.camera.resolution
        assert W * H <= 96 * 96, f"{s.label}: keep CI scenes small"
        for t in s.thresholds.values():
            assert t.note, f"{s.label}: {t.metric}: state the measured value and margin"


def test_suite_keys_choose_the_reference_mesh_tolerance_and_refinement(tmp_path, capsys):
    suite = tmp_path / "ref.toml"
    suite.write_text('name = "ref"\n[defaults]\nresolution = [16, 16]\nmesh_tolerance = 2e-3\n'
                     '[thresholds]\nreference_certified = { min = 1 }\n'
                     '[[scenes]]\nscene = "plane-noise"\n'
                     '[[scenes]]\nscene = "cone-noise"\nrefine = false\n'
                     '[scenes.thresholds]\nreference_certified = { max = 0 }\n')
    loaded = load_suite(str(suite))
    assert [(s.mesh_tolerance, s.refine) for s in loaded.scenes] == [(2e-3, True), (2e-3, False)]
    rc, out = run_gate(tmp_path, suite, "--no-cache")
    assert rc == 0, capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenes"]["plane-noise"]["params"]["mesh_tolerance"] == 2e-3
    bad = tmp_path / "bad.toml"
    bad.write_text('[[scenes]]\nscene = "default"\nrefine = "yes"\n')
    with pytest.raises((UsageError, ValueError)) as err:
        load_suite(str(bad))
    assert "scenes[0].refine" in str(err.value)


def test_gate_resolution_overrides_every_scene_of_the_suite():
    suite = load_suite("ci", resolution=(8, 6))
    assert suite.scenes and all(s.scene.camera.resolution == (8, 6) for s in suite.scenes)
    assert {s.scene.camera.resolution for s in load_suite("ci").scenes} == {(64, 64)}


def test_a_scene_s_own_mesh_density_replaces_the_default_and_two_are_refused(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[defaults]\nsubdivisions = 2\n[[scenes]]\nscene = "default"\ndicing_rate = 1.5\n'
                 '[[scenes]]\nscene = "default"\nlabel = "b"\n')
    a, b = load_suite(str(p)).scenes
    assert (a.subdivisions, a.dicing_rate) == (None, 1.5) and (b.subdivisions, b.dicing_rate) == (2, None)
    p.write_text('[[scenes]]\nscene = "default"\nsubdivisions = 2\nmesh_tolerance = 1e-3\n')
    with pytest.raises(UsageError, match=r"scenes\[0\]\.mesh_tolerance: expected at most one of"):
        load_suite(str(p))
