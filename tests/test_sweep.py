"""``idm-harness sweep``: the analysis on tables with known answers, a real Dask cluster
(scheduler and workers as separate processes on 127.0.0.1, one of them killed mid-run),
the per-point cache, the CLI's input errors, and the report in a real browser."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.sweep import PointCache, exponents, growth_exponent, headline, pareto_front, run_points
from harness.sweep.grid import _point

TINY = """
name = "sweep-tiny"
[camera]
eye = [0.0, -3.2, 0.9]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
fov_y_deg = 40.0
resolution = [24, 24]
[[objects]]
surface = "sphere"
radius = 1.0
[objects.displacement]
texture = "noise"
params = { size = [16, 8], seed = 3, smooth = 1 }
scale = 0.1
[[lights]]
kind = "point"
position = [3.0, -2.0, 3.0]
"""


def _row(series, engine, t, e, mem=1.0, kind="knob", value=1.0):
    return {"series": series, "engine": engine, "time_s": t, "error_p99": e, "peak_bytes": mem, "kind": kind,
            "value": value, "knob": "k"}


def test_pareto_front_keeps_exactly_the_undominated_points():
    rows = [_row("a", "minmax", 1.0, 1e-3), _row("a", "minmax", 2.0, 1e-9), _row("b", "reference_mesh", 1.5, 1e-2),
            _row("b", "reference_mesh", 3.0, 1e-9), _row("c", "bump", 0.5, 0.1), _row("d", "paper", 2.0, 1e-3),
            _row("e", "paper", 4.0, math.nan)]
    # (0.5, 0.1) (1, 1e-3) (2, 1e-9) are undominated; (1.5, 1e-2), (3, 1e-9), (2, 1e-3) are not; NaN is skipped
    assert pareto_front(rows) == [4, 0, 1]


def test_headline_compares_idm_and_mesh_at_the_mesh_best_error():
    rows = [_row("minmax tolerance", "minmax", 0.2, 1e-4, mem=10.0), _row("minmax tolerance", "minmax", 0.4, 1e-9, mem=10.0),
            _row("mesh k", "reference_mesh", 1.0, 1e-2, mem=100.0), _row("mesh k", "reference_mesh", 4.0, 1e-3, mem=400.0),
            _row("bump", "bump", 0.1, 0.05)]
    sentence, fig = headline(rows)
    # the mesh's best is 1e-3 at 4 s / 400; IDM's fastest within it is 0.2 s / 10
    assert fig["error_level"] == 1e-3 and fig["speedup"] == pytest.approx(20.0) and fig["memory_ratio"] == 40.0
    assert "20.0x faster" in sentence and "40.0x less memory" in sentence and "0.001" in sentence
    sentence, fig = headline([_row("mesh k", "reference_mesh", 1.0, 1e-6), _row("paper", "paper", 1.0, 1e-3)])
    assert fig is None and "No IDM point reaches" in sentence


def test_growth_exponent_of_a_power_law():
    n = np.array([64, 128, 256, 512])
    assert growth_exponent(n ** 2, 3.0 * (n ** 2) ** 1.5) == pytest.approx(1.5)
    rows = [dict(_row("s", "minmax", 1.0, 0.0, kind="texture", value=int(v)), primary_time_per_ray_s=1e-6,
                 structure_bytes=float(v) ** 2, peak_bytes=float(v) ** 2) for v in n]
    ex = exponents(rows, "texture")
    assert ex["s"]["structure_bytes"] == pytest.approx(1.0) and ex["s"]["primary_time_per_ray_s"] == pytest.approx(0.0)


def _points(scene_file):
    res, rep = (24, 24), 2
    return [_point(scene_file, "minmax tolerance", "minmax", {"tolerance": 1e-3}, "tolerance", 1e-3, "knob", res, rep),
            _point(scene_file, "minmax tolerance", "minmax", {"tolerance": 1e-9}, "tolerance", 1e-9, "knob", res, rep),
            _point(scene_file, "paper", "paper", {}, "method", "paper", "knob", res, rep),
            _point(scene_file, "mesh k", "reference_mesh", {"subdivisions": 1}, "subdivisions", 1, "knob", res, rep),
            _point(scene_file, "bump", "bump", {}, "method", "bump", "knob", res, rep),
            _point(scene_file, "minmax texture", "minmax", {}, "texture_size", 32, "texture", res, rep, 32)]


DETERMINISTIC = ("error_p50", "error_p99", "error_max", "normal_deg_p99", "coverage_mismatch", "shadow_mismatch",
                 "pixels_compared", "primary_rays", "structure_bytes")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A real Dask scheduler and two workers (no nanny: a worker's PID is the worker) on 127.0.0.1.
    Module-scoped: the gate test uses it first, the sweep test last (it kills a worker)."""
    sched_file = tmp_path_factory.mktemp("dask") / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sched_file.is_file() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for name in ("w1", "w2"):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0", "--name", name],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_gate_runs_its_scenes_on_a_real_cluster(tmp_path, cluster, capsys):
    address, _ = cluster
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(TINY)
    suite = tmp_path / "suite.toml"
    suite.write_text('name = "remote"\n[defaults]\nsubdivisions = 1\n'
                     '[thresholds]\ncoverage_mismatch = 0.5\n'
                     '[[scenes]]\nscene = "tiny.toml"\n[[scenes]]\nscene = "tiny.toml"\nlabel = "again"\n'
                     'interpolation = "bicubic"\n')
    out = tmp_path / "gate"
    rc = main(["gate", str(suite), "--scheduler", address, "--out", str(out), "--no-cache", "-q", "--no-annotated"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] and set(summary["scenes"]) == {"sweep-tiny", "again"}
    assert (out / "sweep-tiny.html").is_file() and (out / "again.html").is_file()
    # the unreachable-scheduler case is one line and exit 2
    assert main(["gate", str(suite), "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "g2"), "-q"]) == 2
    assert "--scheduler: expected a reachable Dask scheduler" in capsys.readouterr().err


def test_sweep_on_a_real_cluster_equals_a_local_run_and_survives_a_killed_worker(tmp_path, cluster):
    address, procs = cluster
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(TINY)
    points = _points(str(scene_file))
    local, info_local = run_points(points, workers=1)
    assert info_local["computed"] == len(points) and info_local["scheduler"] == "local"

    # through --scheduler, with a worker killed once the first point is in
    cache = PointCache(tmp_path / "cache")
    box = {}
    t = threading.Thread(target=lambda: box.update(zip(("rows", "info"),
                                                       run_points(points, scheduler=address, cache=cache))))
    t.start()
    deadline = time.monotonic() + 240
    while not list((tmp_path / "cache").glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list((tmp_path / "cache").glob("*.json")), "no point finished"
    # kill the worker that times the points (the one timing slot of this single host)
    from distributed import Client

    from harness.sweep.run import timing_slots

    with Client(address, timeout="30s") as c:
        slot = timing_slots(c)[0]
        pid = c.run(os.getpid, workers=[slot])[slot]
    victim = next(p for p in procs[1:] if p.pid == pid)
    os.kill(victim.pid, signal.SIGKILL)
    t.join(timeout=300)
    assert not t.is_alive() and "rows" in box, "the sweep did not complete after a worker died"
    assert victim.poll() is not None
    remote, info = box["rows"], box["info"]
    assert len(remote) == len(points) and info["workers"] == 2 and all(r is not None for r in remote)
    for a, b in zip(local, remote):
        assert (a["series"], a["value"]) == (b["series"], b["value"])
        for k in DETERMINISTIC:
            assert a[k] == pytest.approx(b[k], rel=1e-12, nan_ok=True), (a["series"], a["value"], k)
    # every point is cached: a rerun computes nothing
    again, info2 = run_points(points, scheduler=address, cache=cache)
    assert info2["computed"] == 0 and info2["cached"] == len(points)
    assert [r["error_p99"] for r in again] == pytest.approx([r["error_p99"] for r in remote], nan_ok=True)


def test_sweep_figures_are_plausible(tmp_path):
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(TINY)
    rows, _ = run_points(_points(str(scene_file))[:5], workers=1)
    by = {(r["series"], r["value"]): r for r in rows}
    tight, loose = by[("minmax tolerance", 1e-9)], by[("minmax tolerance", 1e-3)]
    # minmax at 1e-9 of the size agrees with the oracle far below a texel; the mesh and bump do not
    assert tight["error_p99"] < 1e-7 and tight["coverage_mismatch"] <= 0.01
    assert loose["error_p99"] >= tight["error_p99"]
    assert by[("mesh k", 1)]["error_p99"] > 100 * tight["error_p99"]
    assert by[("bump", "bump")]["error_p99"] > by[("mesh k", 1)]["error_p99"]
    for r in rows:
        assert r["time_s"] > 0 and r["first_call_s"] > 0 and r["peak_bytes"] > 0 and r["pixels_compared"] > 50


def test_point_cache_rejects_foreign_entries(tmp_path):
    cache = PointCache(tmp_path)
    assert cache.store("abc", {"p": 1}, {"time_s": 1.0})
    assert cache.load("abc") == {"time_s": 1.0}
    (tmp_path / "abd.json").write_text(json.dumps({"key": "other", "result": {"time_s": 2.0}}))
    (tmp_path / "abe.json").write_text("{not json")
    assert cache.load("abd") is None and cache.load("abe") is None and cache.load("missing") is None


@pytest.mark.parametrize("argv, message", [
    (["sweep", "--repeats", "0"], "--repeats: expected a positive integer"),
    (["sweep", "no-such-scene"], "no-such-scene"),
    (["sweep", "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "at most one"),
])
def test_sweep_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not (tmp_path / "o").exists()


def test_sweep_list_prints_the_quick_grid(capsys):
    assert main(["sweep", "--quick", "--list"]) == 0
    out = capsys.readouterr().out
    assert "minmax tolerance" in out and "mesh k" in out and "bump" in out and out.strip().endswith("points")


CHROMIUM = "/usr/bin/chromium"


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is missing (.ci/run installs it)")
def test_sweep_report_charts_render_in_chromium(tmp_path):
    from harness.sweep.report import build

    sync_api = pytest.importorskip("playwright.sync_api")
    rows = []
    for i, (series, engine) in enumerate((("minmax tolerance", "minmax"), ("mesh k", "reference_mesh"),
                                          ("bump", "bump"), ("minmax texture", "minmax"))):
        kind = "texture" if "texture" in series else "knob"
        for j, v in enumerate((1, 2, 4)):
            rows.append({"scene": "synthetic", "series": series, "engine": engine, "knob": "k", "value": v * 64,
                         "kind": kind, "texture_size": v * 64 if kind == "texture" else None,
                         "resolution": [64, 64], "time_s": 0.1 * (i + 1) * v, "first_call_s": 1.0,
                         "rays_per_s": 1e6, "primary_time_per_ray_s": 1e-6 * (1 + j), "error_p50": 1e-6,
                         "error_p99": 10.0 ** -(2 + 3 * j - i), "error_max": 1e-2, "error_texels_p99": 0.1,
                         "normal_deg_p50": 0.1, "normal_deg_p99": 1.0, "coverage_mismatch": 0.0,
                         "shadow_mismatch": 0.0, "structure_bytes": 2**20 * v, "peak_bytes": 2**21 * v,
                         "triangles": None, "steps_mean": 1.0, "pixels_compared": 100, "cached": False,
                         "host": "h", "options": {}})
    info = {"computed": len(rows), "cached": 0, "scheduler": "local", "workers": 1, "version": "v"}
    out = tmp_path / "rep"
    index = build(out, rows, info, command="idm-harness sweep synthetic")
    assert (out / "sweep" / "pareto-synthetic.png").stat().st_size > 5000
    assert (out / "sweep" / "points.csv").read_text().count("\n") == len(rows) + 1
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = b.new_page(viewport={"width": 1400, "height": 1000})
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto((out / "sweep.html").resolve().as_uri())
        page.wait_for_load_state("load")
        imgs = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth, "
                             "i.getBoundingClientRect().width, i.closest('a') && i.closest('a').getAttribute('href')])")
        assert len(imgs) >= 2 and all(w > 300 for _, w, _, _ in imgs), imgs
        # shown at full width (not a thumbnail) and each a link to its own PNG
        assert all(shown >= min(w, 900) - 2 and href == src for src, w, shown, href in imgs), imgs
        last = page.evaluate("Array.from(document.querySelectorAll('table')).pop().rows[0].lastElementChild.textContent")
        assert last.strip() == "from"                                  # no empty last column
        cells = page.evaluate("Array.from(document.querySelectorAll('table')).pop().rows[1].lastElementChild.textContent")
        assert cells.strip() in ("computed", "cache")
        assert "tessellation and the BVH build included" in page.inner_text("body")
        assert "Mesh settings tried: k 64, 128, 256." in page.inner_text("body")      # the knob as named
        assert "faster than the mesh" in page.inner_text("body")
        shot = page.screenshot(full_page=True)
        assert len(shot) > 20000
        (tmp_path / "sweep.png").write_bytes(shot)
        b.close()
    assert not errors, errors
    assert index.name == "index.html"


def test_the_grid_has_the_certified_reference_as_a_series_of_its_own():
    from harness.sweep.analysis import headline
    from harness.sweep.grid import grid

    pts = grid("fig13-cube", quick=True)
    certified = [p for p in pts if p["series"] == "certified reference"]
    raw = [p for p in pts if p["engine"] == "reference_mesh" and p["series"] != "certified reference"]
    assert certified and all(p["options"]["refine"] is True for p in certified)
    assert raw and all(p["options"]["refine"] is False for p in raw)
    # the headline compares IDM with the mesh route and reports exactness's cost beside it
    rows = [{"series": "minmax tolerance", "engine": "minmax", "value": 1e-9, "knob": "tolerance",
             "time_s": 0.1, "error_p99": 1e-10, "peak_bytes": 1},
            {"series": "mesh k", "engine": "reference_mesh", "value": 2, "knob": "subdivisions",
             "time_s": 0.5, "error_p99": 1e-4, "peak_bytes": 4},
            {"series": "certified reference", "engine": "reference_mesh", "value": 1, "knob": "subdivisions",
             "time_s": 0.8, "error_p99": 1e-15, "peak_bytes": 4}]
    sentence, figures = headline(rows)
    assert figures["error_level"] == 1e-4 and figures["speedup"] == 5.0
    assert figures["certified_over_idm"] == 8.0 and "certified reference" in sentence
    # each point named once, by its engine and setting (the progress lines, the headline)
    assert "IDM (minmax, tolerance 1e-09 of the scene size) is 5.0x faster than the mesh (k = 2)" in sentence
    assert "the certified reference (k = 1, p99 error 1e-15)" in sentence
    from harness.sweep.analysis import point_label

    labels = [point_label(p) for p in pts]
    assert len(set(labels)) == len(labels)                              # every point told apart
    assert {"paper", "bump", "mesh, k = 2", "certified reference, k = 1", "mesh k = 1, texture 256²"} <= set(labels)
