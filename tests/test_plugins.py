"""Outside engines and frames from files (docs/engines.md).

The outside engine is docs/examples/numpy_idm, a march-and-bisect IDM in plain numpy that
shares no code with idm.search; it is found both as MODULE:ATTR and through an installed
distribution's entry point (a dist-info with entry_points.txt on sys.path: standard packaging
metadata).  Judged by ``gate`` against the certified reference, it passes; the same engine with
its heights off by 1e-6 of the scene size breaches.  Misbehaving engines get one line naming
the engine and the field.  A frame file written from IDM's own Frame gives ``compare`` the
metrics of ``run`` to the last digit; a frame of jittered rays is judged along those rays.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import idm
from harness import cli
from harness.cache import FrameCache
from harness.engine_check import EngineError, render_checked
from harness.frame_files import FrameFileError, read_frame, write_frame
from harness.runner import run_scene

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "numpy_idm"
RES = (16, 16)


@pytest.fixture(scope="module")
def scene():
    return idm.load_scene("fig13-cube").with_resolution(*RES)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """The example installed as a distribution: its package and a dist-info on sys.path."""
    site = tmp_path / "site"
    info = site / "numpy_idm_example-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: numpy-idm-example\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[idm_harness.engines]\nnumpy_idm = numpy_idm:NumpyIDM\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.syspath_prepend(str(EXAMPLE))
    return site


def test_builtin_engines_are_found_with_nothing_imported_first():
    code = "import idm.engine as e; print(e.get_engine('minmax').__name__, e.get_engine('reference_mesh').__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["IDMEngine_minmax", "MeshEngine"]


def test_unknown_engine_lists_the_known_ones(installed):
    from idm.engine import EngineLookupError, get_engine, outside_engine_names

    assert "numpy_idm" in outside_engine_names()
    with pytest.raises(EngineLookupError) as err:
        get_engine("no_such_engine")
    assert all(n in str(err.value) for n in ("minmax", "reference_mesh", "numpy_idm", "MODULE:ATTR"))
    assert get_engine("numpy_idm").__name__ == "NumpyIDM"          # through the entry point
    with pytest.raises(EngineLookupError, match="cannot be imported"):
        get_engine("no_such_module_xyz:Engine")


def _suite(tmp_path, engine, options=""):
    p = tmp_path / "suite.toml"
    p.write_text(textwrap.dedent(f"""
        name = "outside"
        [defaults]
        resolution = [{RES[0]}, {RES[1]}]
        subdivisions = 2
        [thresholds]
        coverage_mismatch_interior = 0.0
        position_error_texels_p99 = 1e-6
        [[scenes]]
        scene = "fig13-cube"
        engine = "{engine}"
        {options}
        """))
    return p


def test_gate_judges_an_installed_engine_and_catches_one_off_by_1e_6(installed, tmp_path, cache_dir, capsys):
    size = idm.load_scene("fig13-cube").length_scale()
    ok = cli.main(["gate", str(_suite(tmp_path, "numpy_idm")), "--out", str(tmp_path / "ok"),
                   "--cache-dir", str(cache_dir), "-q"])
    out = capsys.readouterr().out
    assert ok == 0, out
    summary = json.loads((tmp_path / "ok" / "summary.json").read_text())
    assert summary["scenes"]["fig13-cube"]["params"]["engine"] == "numpy_idm"
    (tmp_path / "bad").mkdir()
    bad = cli.main(["gate", str(_suite(tmp_path / "bad", "numpy_idm:NumpyIDM",
                                       f"engine_options = {{ height_offset = {1e-6 * size!r} }}")),
                    "--out", str(tmp_path / "bad" / "out"), "--cache-dir", str(cache_dir), "-q"])
    out = capsys.readouterr().out
    assert bad == 1
    assert "BREACH fig13-cube position_error_texels_p99" in out


class _Base:
    """A well-behaved outside engine: the example, with one thing broken per subclass."""

    def __init__(self, scene, **options):
        sys.path.insert(0, str(EXAMPLE))
        from numpy_idm import NumpyIDM

        self.inner = NumpyIDM(scene, **options)

    def first_hits(self, o, d, t_min=0.0, t_max=np.inf):
        return self.break_(self.inner.first_hits(o, d, t_min, t_max))

    def break_(self, hits):
        return hits

    def occluded(self, hits, light):
        return self.inner.occluded(hits, light)


class Raises(_Base):
    def break_(self, hits):
        raise ZeroDivisionError("the engine's own bug")


class WrongShape(_Base):
    def break_(self, hits):
        hits.t = hits.t[:-1]
        return hits


class NanAtHit(_Base):
    def break_(self, hits):
        hits.position[np.flatnonzero(hits.hit)[0]] = np.nan
        return hits


class LongNormals(_Base):
    def break_(self, hits):
        hits.normal *= 1.0 + 1e-9
        return hits


class BadOcclusion(_Base):
    def occluded(self, hits, light):
        occ = self.inner.occluded(hits, light)
        occ.blocked = occ.blocked.astype(np.float64)
        return occ


@pytest.mark.parametrize("cls, field", [("Raises", "first_hits raised ZeroDivisionError"),
                                        ("WrongShape", "t has shape"),
                                        ("NanAtHit", "position holds NaN"),
                                        ("LongNormals", "normal is not of unit length"),
                                        ("BadOcclusion", "occluded: blocked")])
def test_misbehaving_engines_get_one_line_naming_engine_and_field(scene, cls, field):
    name = f"{__name__}:{cls}"
    with pytest.raises(EngineError) as err:
        render_checked(name, scene)
    text = str(err.value)
    assert text.startswith(f"engine {name}: ") and field in text and "\n" not in text


def test_run_of_a_failing_engine_exits_1_with_one_line(scene, tmp_path, cache_dir, capsys):
    code = cli.main(["run", "fig13-cube", "--resolution", f"{RES[0]}x{RES[1]}", "-k", "2", "--no-bump",
                     "--engine", f"{__name__}:NanAtHit", "--cache-dir", str(cache_dir), "--out",
                     str(tmp_path / "r"), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and f"engine {__name__}:NanAtHit" in err[0] and "position" in err[0]
    page = (tmp_path / "r" / "fig13-cube.html").read_text()
    assert "The engine under test failed" in page


def test_compare_of_idms_own_frame_reports_runs_metrics_to_the_last_digit(scene, tmp_path, cache_dir):
    cache = FrameCache(cache_dir)
    ran = run_scene(scene, subdivisions=2, cache=cache, bump=False, view=False)
    path = tmp_path / "idm.npz"
    write_frame(ran.frames["idm"], path)
    frame_file = read_frame(path, scene)
    assert frame_file[1].rays == "centre" and frame_file[2] is None
    judged = run_scene(scene, subdivisions=2, cache=cache, bump=False, view=False, frame=frame_file)
    a, b = ran.comparison.to_dict(), judged.comparison.to_dict()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_a_frame_of_jittered_rays_is_judged_along_its_own_rays(scene, tmp_path, cache_dir):
    W, H = scene.camera.resolution
    y, x = np.mgrid[0:H, 0:W]
    rng = np.random.default_rng(7)
    jx, jy = x + rng.uniform(-0.45, 0.45, x.shape), y + rng.uniform(-0.45, 0.45, y.shape)
    d = scene.camera.pixel_directions(jx.ravel(), jy.ravel())
    o = np.broadcast_to(scene.camera.eye, d.shape)
    hits = idm.intersect(scene, o, d)
    f = {k: getattr(hits, k).reshape((H, W) + getattr(hits, k).shape[1:]) for k in ("hit", "t", "position", "normal")}
    path = tmp_path / "jitter.npz"
    np.savez(path, **f)
    frame_file = read_frame(path, scene)
    assert frame_file[1].rays == "own" and frame_file[1].off_centre_pixels > 0
    assert not frame_file[1].shadow_given
    r = run_scene(scene, subdivisions=2, cache=FrameCache(cache_dir), bump=False, view=False, frame=frame_file)
    m = r.comparison.metrics
    # a miss gives no ray: it is judged along its pixel's centre, so only silhouettes may differ
    assert m["coverage_mismatch_interior"] == 0.0
    assert m["position_error_texels_p99"] < 1e-6           # IDM's hits, judged along IDM's own rays
    assert math.isnan(m["shadow_mismatch"])                  # no shadow in the file: not measured


def test_blender_multilayer_exr_round_trip(scene, tmp_path):
    frame = idm.render(scene)
    path = tmp_path / "cycles.exr"
    write_frame(frame, path, layout="blender", scene=scene)
    back, info, rays = read_frame(path, scene)
    assert info.layout == "blender" and rays is None
    assert np.array_equal(back.hit, frame.hit)
    h = frame.hit
    assert np.max(np.abs(back.position[h] - frame.position[h])) <= 4 * np.finfo(np.float32).eps * 4
    assert np.allclose(back.image, frame.image, atol=1e-6)


def _npz(tmp_path, **arrays):
    p = tmp_path / "f.npz"
    np.savez(p, **arrays)
    return p


@pytest.mark.parametrize("case, message", [
    ("size", "hit: expected the scene's 16 x 16 pixels"),
    ("missing", "normal: expected this field"),
    ("nan", "position: expected finite hit points"),
    ("pickle", "object arrays are code"),
    ("camera", "not a frame of this scene's camera"),
])
def test_bad_frame_files_get_one_line(scene, tmp_path, case, message):
    frame = idm.render(scene)
    f = {k: getattr(frame, k) for k in ("hit", "t", "position", "normal")}
    if case == "size":
        f = {k: v[:-1] for k, v in f.items()}
    elif case == "missing":
        del f["normal"]
    elif case == "nan":
        f["position"] = f["position"].copy()
        f["position"][np.nonzero(frame.hit)[0][0], np.nonzero(frame.hit)[1][0]] = np.nan
    elif case == "pickle":
        f["image"] = np.array([{"x": 1}], dtype=object)
    elif case == "camera":
        f = {k: np.roll(v, 3, axis=1) for k, v in f.items()}       # every hit 3 pixels off its own pixel
    p = _npz(tmp_path, **f)
    with pytest.raises(FrameFileError) as err:
        read_frame(p, scene)
    assert message in str(err.value) and str(p) in str(err.value) and "\n" not in str(err.value)


def test_rays_file_holds_the_cameras_exact_rays(scene, tmp_path, capsys):
    path = tmp_path / "rays.npz"
    assert cli.main(["rays", "fig13-cube", "--resolution", f"{RES[0]}x{RES[1]}", "--out", str(path), "-q"]) == 0
    o, d = scene.camera.rays()
    with np.load(path, allow_pickle=False) as z:
        assert np.array_equal(z["origin"].reshape(-1, 3), o) and np.array_equal(z["direction"].reshape(-1, 3), d)
        assert list(z["light_kind"]) == [lt.kind for lt in scene.lights]
        assert "no offset" in str(z["shadow_convention"])
    assert cli.main(["rays", "fig13-cube", "--out", str(path), "-q"]) == 0          # its own file: replaced
    mine = tmp_path / "mine.npz"
    mine.write_bytes(b"a user's file")
    assert cli.main(["rays", "fig13-cube", "--out", str(mine), "-q"]) == 2
    assert mine.read_bytes() == b"a user's file"
    assert "expected a new file" in capsys.readouterr().err


def test_a_suite_may_name_a_frame_file(scene, tmp_path, cache_dir, capsys):
    write_frame(idm.render(scene), tmp_path / "frames" / "idm.npz")
    suite = tmp_path / "suite.toml"
    suite.write_text(_suite(tmp_path, "x").read_text().replace('engine = "x"', 'frame = "frames/idm.npz"'))
    assert cli.main(["gate", str(suite), "--out", str(tmp_path / "g"), "--cache-dir", str(cache_dir), "-q"]) == 0
    summary = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert summary["scenes"]["fig13-cube"]["params"]["frame_file"]["rays"] == "centre"
    bad = tmp_path / "bad.toml"
    bad.write_text(suite.read_text().replace("frames/idm.npz", "frames/none.npz"))
    assert cli.main(["gate", str(bad), "--out", str(tmp_path / "b"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "scenes[0].frame" in err and "expected an existing frame file" in err and "\n" not in err


def test_the_stress_route_checks_an_outside_engine(scene):
    from harness import service

    o, d = scene.camera.rays()
    hits, _ = service.cast("idm", scene, o[:8], d[:8], engine=f"{__name__}:_Base")
    assert hits.hit.dtype == bool and hits.t.shape == (8,)
    with pytest.raises(EngineError, match="normal is not of unit length"):
        service.cast("idm", scene, o, d, engine=f"{__name__}:LongNormals")


def test_a_sweep_point_of_an_outside_engine_is_keyed_by_its_source(installed):
    from harness.commands.sweep import engine_point
    from harness.sweep import grid

    point = engine_point(grid("fig13-cube", quick=True)[0], "numpy_idm", {"step_texels": 0.5})
    assert point["engine"] == "numpy_idm" and point["options"] == {"step_texels": 0.5}
    assert len(point["engine_code"]) == 20


def test_compare_command_judges_a_blender_multilayer_exr(scene, tmp_path, cache_dir, capsys):
    path = tmp_path / "cycles.exr"
    write_frame(idm.render(scene), path, layout="blender", scene=scene)
    out = tmp_path / "report"
    code = cli.main(["compare", "fig13-cube", str(path), "--resolution", f"{RES[0]}x{RES[1]}", "-k", "2",
                     "--no-bump", "--cache-dir", str(cache_dir), "--out", str(out), "-q"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    metrics = json.loads((out / "fig13-cube" / "metrics.json").read_text())
    assert metrics["params"]["frame_file"]["layout"] == "blender"
    assert metrics["idm_vs_reference"]["metrics"]["shadow_mismatch"] is None        # not in the file: NaN
    assert metrics["idm_vs_reference"]["metrics"]["coverage_mismatch"] == 0.0
    assert "camera's pixel-centre rays" in printed                                  # float32 rounding only


def test_frame_headers_are_checked_against_the_memory_limit_before_reading(scene, tmp_path):
    from idm.limits import set_memory_limit

    path = tmp_path / "f.exr"
    write_frame(idm.render(scene), path)
    set_memory_limit(64 * 1024)
    try:
        with pytest.raises(FrameFileError, match="more than the limit"):
            read_frame(path, scene)
        with pytest.raises(FrameFileError, match="more than the limit"):
            read_frame(_npz(tmp_path, hit=np.zeros((300, 300), bool)), scene)
    finally:
        set_memory_limit(None)
