"""``idm-harness trace``: one ray, every step, and its texture-space picture."""

import json

import numpy as np
import pytest

import idm
from harness.cli import main


def test_trace_pixel_prints_every_step_and_writes_the_picture(tmp_path, capsys):
    out = tmp_path / "tr"
    assert main(["trace", "fig6-spikes", "--pixel", "128", "100", "--method", "paper", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("piece", "refine", "texel", "HIT", "decision"):
        assert word in text
    assert (out / "trace-object0.png").stat().st_size > 10000
    doc = json.loads((out / "trace.json").read_text())
    sc = idm.load_scene("fig6-spikes")
    d = sc.camera.pixel_directions(np.array([128.0]), np.array([100.0]))
    ref = idm.intersect(sc, sc.camera.eye[None, :], d, method="paper")
    assert doc["result"]["t"] == pytest.approx(float(ref.t[0]), abs=0.0)
    assert doc["objects"][0]["events"][-1]["type"] == "hit"


def test_trace_json_for_a_world_ray_and_the_minmax_method(tmp_path, capsys):
    out = tmp_path / "tr"
    assert main(["trace", "fig13-cube", "--ray", "0", "0", "3", "0.01", "0.02", "-1", "--method", "minmax",
                 "--json", "--no-picture", "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out.split("\ntrace:")[0])
    assert doc["method"] == "minmax" and doc["result"]["hit"]
    events = doc["objects"][0]["events"]
    kinds = [e["type"] for e in events]
    # the minmax kernel's own recording: shell pieces, searched segments/cells, the root
    assert kinds[0] == "piece" and kinds[-1] == "hit" and ("segment" in kinds or "cells" in kinds)
    assert events[-1]["ta"] == doc["result"]["t"]
    assert any("root solve" in e["text"] for e in events)
    assert not list(out.glob("*.png"))


def test_trace_a_ray_that_misses_everything(tmp_path, capsys):
    assert main(["trace", "fig6-spikes", "--ray", "5", "5", "5", "1", "0", "0", "--out", str(tmp_path / "m")]) == 0
    assert "miss" in capsys.readouterr().out


@pytest.mark.parametrize("argv,needle", [
    (["--pixel", "999", "0"], "--pixel"),
    (["--ray", "0", "0", "3", "0", "0", "0"], "non-zero direction"),
    (["--pixel", "1", "1", "--object", "4"], "--object"),
    (["--ray", "0", "0", "3", "0", "0", "-1", "--t-min", "-1"], "--t-min"),
    (["--ray", "0", "0", "3", "0", "0", "-1", "--t-min", "nan"], "--t-min"),
    (["--ray", "0", "0", "3", "0", "0", "-1", "--t-min", "inf"], "--t-min"),
    (["--pixel", "1", "1", "--leaving", "0"], "--leaving"),
    (["--ray", "0", "0", "3", "0", "0", "-1", "--leaving", "1"], "--leaving"),
    (["--ray", "0", "0", "3", "0", "0", "-1", "--leaving", "0", "--t-min", "0.5"], "--leaving"),
])
def test_trace_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    assert main(["trace", "fig6-spikes", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "x").exists()


def test_trace_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    own = tmp_path / "mine"
    own.mkdir()
    (own / "notes.txt").write_text("keep")
    assert main(["trace", "fig6-spikes", "--pixel", "1", "1", "--out", str(own)]) == 2
    assert (own / "notes.txt").read_text() == "keep"


def test_trace_shows_the_reference_and_the_oracle_and_writes_a_page_per_ray(tmp_path, capsys, monkeypatch):
    """Two world rays of one scene land in two folders; each has an HTML page beside trace.json; the
    reference's and the oracle's t stand next to the method's, and the header counts the listed events."""
    import reference_mesh
    from harness import brute_force

    monkeypatch.chdir(tmp_path)
    rays = (["0", "0", "3", "0.01", "0.02", "-1"], ["0", "0", "3", "-0.02", "0.01", "-1"])
    folders = []
    for r in rays:
        assert main(["trace", "fig6-spikes", "--ray", *r, "--no-picture"]) == 0
        text = capsys.readouterr().out
        folders.append(text.strip().splitlines()[-1].removeprefix("trace: "))
        doc = json.loads((tmp_path / folders[-1]).parent.joinpath("trace.json").read_text())
        sc = idm.load_scene("fig6-spikes")
        o, d = np.array([[float(x) for x in r[:3]]]), np.array([[float(x) for x in r[3:]]])
        d /= np.linalg.norm(d)
        ref = reference_mesh.intersect(sc, o, d, refine=True)
        ora = brute_force.intersect(sc, o, d)
        assert doc["truth"]["reference"]["t"] == float(ref.t[0]) and doc["truth"]["oracle"]["t"] == float(ora.t[0])
        assert f"reference (certified mesh, k = {reference_mesh.DEFAULT_SUBDIVISIONS}): hit t = {ref.t[0]:.12g}" in text
        assert f"oracle (brute-force march): hit t = {ora.t[0]:.12g}" in text
        entry = doc["objects"][0]
        assert f"work counter {entry['steps']} (Hits.steps), {len(entry['events'])} events recorded" in text
        assert sum(1 for line in text.splitlines() if line[:6].strip().isdigit()) == len(entry["events"])
        page = (tmp_path / folders[-1]).read_text()
        assert "brute-force oracle" in page and f"{ref.t[0]:.12g}" in page and "decision" in page
    assert folders[0] != folders[1] and all(f.endswith("index.html") for f in folders)
    assert all((tmp_path / f).is_file() for f in folders)            # the second did not replace the first


def test_trace_json_path_writes_the_file_and_prints_the_table(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["trace", "fig6-spikes", "--ray", "0", "0", "3", "0", "0", "-1", "--no-picture", "-q",
                 "--json", str(out), "--out", str(tmp_path / "tr")]) == 0
    text = capsys.readouterr().out
    assert json.loads(out.read_text()) == json.loads((tmp_path / "tr" / "trace.json").read_text())
    assert "method minmax: hit" in text


def test_trace_t_min_starts_the_search_there_and_says_the_reference_is_not_asked(tmp_path, capsys):
    """A ray down the axis of the spike sphere meets its front shell near t = 2.8; from --t-min past
    the sphere's centre (t = 3, inside the solid) the first crossing is the back one: t beyond the
    centre, the oracle (also from t_min) agrees, and the reference, which traces from t = 0, is not
    asked; the page and its replay command carry the start."""
    ray = ["0", "0", "3", "0", "0", "-1"]
    assert main(["trace", "fig6-spikes", "--ray", *ray, "--no-picture", "-q", "--out", str(tmp_path / "a")]) == 0
    first = json.loads((tmp_path / "a" / "trace.json").read_text())["result"]["t"]
    assert 1.5 < first < 2.5
    assert main(["trace", "fig6-spikes", "--ray", *ray, "--t-min", "3", "--no-picture", "-q",
                 "--out", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    doc = json.loads((tmp_path / "b" / "trace.json").read_text())
    t = doc["result"]["t"]
    assert 3.5 < t < 4.5 and doc["ray"]["t_min"] == 3.0
    ora = doc["truth"]["oracle"]
    assert ora["hit"] and ora["t_min"] == 3.0 and abs(ora["t"] - t) <= ora["step"]
    assert not doc["truth"]["reference"]["asked"]
    assert "reference (certified mesh): not asked: reference_mesh.intersect traces whole rays from t = 0" in text
    page = (tmp_path / "b" / "index.html").read_text()
    assert "--method minmax --t-min 3</code>" in page and "the search starts at t = 3" in page
    assert doc["objects"][0]["t_min"] == 3.0 and doc["objects"][0]["pieces"][0][0] >= 3.0
