"""The run command and bad input: `idm-harness run` works with no arguments, writes
only its output folder, and every bad input is one clear line with exit 2."""

import json
import os
import subprocess
import sys

import pytest

from harness.cli import main
from harness.report import MARKER



def test_run_without_arguments_renders_the_default_scene(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "-q", "--no-annotated"]) == 0
    out = tmp_path / "reports" / "default"
    assert (out / "index.html").is_file() and (out / "default.html").is_file() and (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reports"]           # nothing else touched
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["default"]
    printed = capsys.readouterr().out
    assert "default: coverage mismatch" in printed and "report: reports/default/index.html" in printed
    m = json.loads((out / "default" / "metrics.json").read_text())
    assert m["params"]["resolution"] == [256, 256]


def test_run_several_scenes_with_overrides(tmp_path, capsys):
    out = tmp_path / "two"
    assert main(["run", "fig6-spikes", "cone-noise", "--resolution", "24x16", "--out", str(out), "-q",
                 "--no-annotated", "--no-bump", "--interpolation", "bicubic", "--subdivisions", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["scenes"]) == {"fig6-spikes", "cone-noise"}
    for s in summary["scenes"].values():
        assert s["params"]["resolution"] == [24, 16] and s["params"]["interpolation"] == ["bicubic"]
        assert s["params"]["subdivisions"] == 2 and s["bump_vs_reference"] is None


def test_run_judges_against_a_tolerance_mesh_or_the_bare_facets(tmp_path, capsys):
    out = tmp_path / "tol"
    assert main(["run", "plane-noise", "--resolution", "16x16", "--out", str(out), "-q", "--no-annotated",
                 "--no-bump", "--mesh-tolerance", "2e-3"]) == 0
    s = json.loads((out / "summary.json").read_text())["scenes"]["plane-noise"]
    assert s["params"]["mesh_tolerance"] == 2e-3 and s["params"]["tolerance"] is None
    assert s["idm_vs_reference"]["metrics"]["reference_certified"] == 1
    facet = tmp_path / "facet"
    assert main(["run", "plane-noise", "--resolution", "16x16", "--out", str(facet), "-q", "--no-annotated",
                 "--no-bump", "--facet-reference"]) == 0
    s = json.loads((facet / "summary.json").read_text())["scenes"]["plane-noise"]
    assert s["params"]["refine"] is False and s["idm_vs_reference"]["metrics"]["reference_certified"] == 0
    assert "certifies nothing" in (facet / "index.html").read_text()


def test_run_replaces_its_own_report(tmp_path):
    out = tmp_path / "rep"
    args = ["run", "fig6-spikes", "--resolution", "16x16", "--out", str(out), "-q", "--no-annotated", "--no-bump"]
    assert main(args) == 0
    first = (out / MARKER).read_text()
    assert main(args) == 0
    assert (out / MARKER).is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert json.loads((out / MARKER).read_text())["tool"] == json.loads(first)["tool"]


@pytest.mark.parametrize("argv, needle", [
    (["run", "no-such-scene"], "no-such-scene: file: expected an existing scene file"),
    (["run", "default", "--resolution", "big"], "--resolution: expected WIDTHxHEIGHT"),
    (["run", "default", "--subdivisions", "0"], "--subdivisions: expected a positive integer"),
    (["run", "default", "--tolerance", "-1"], "--tolerance: expected a positive finite number"),
    (["gate", "no-such-suite"], "expected an existing suite file"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_bad_scene_file_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[camera]\neye = [0, 0, 3]\nlook_at = [0, 0, 0]\nresolution = [8, "x"]\n'
                   '[[objects]]\nsurface = "sphere"\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: camera.resolution: expected" in err and len(err.strip().splitlines()) == 1


def test_run_refuses_an_output_folder_that_is_not_a_report(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["run", "default", "--out", str(out)]) == 2
    assert "not an idm-harness report" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "keep me" and sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_run_refuses_an_unwritable_output(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert main(["run", "default", "--out", str(a_file)]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["run", "default", "--out", str(a_file / "sub")]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and len(err.strip().splitlines()) == 1
    assert a_file.read_text() == "x"


def test_command_line_entry_point_reports_bad_input_without_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "harness.cli", "run", "no-such-scene"], cwd=tmp_path,
                       capture_output=True, text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert p.returncode == 2
    assert p.stderr.strip().startswith("idm-harness run: error: no-such-scene:")
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_progress_prints_plain_lines_unless_the_stream_is_a_terminal():
    import io

    from harness.progress import Progress

    plain = io.StringIO()
    with Progress(3, stream=plain) as p:
        p.step("scene: rendering IDM")
        p.step("scene: rendering IDM")                     # the same step again: no second line
        p.step("scene: rendering the reference mesh")
        p.advance()
        p.step("other: rendering IDM")
    lines = plain.getvalue().splitlines()
    assert "\r" not in plain.getvalue() and len(lines) == 3
    assert lines[0] == "[1/3 0:00] scene: rendering IDM" and lines[2] == "[2/3 0:00] other: rendering IDM"
    quiet = io.StringIO()
    with Progress(3, stream=quiet, enabled=False) as p:
        p.step("rendering")
    assert quiet.getvalue() == ""

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    with Progress(3, stream=tty) as p:
        p.step("scene: rendering the reference mesh")
    text = tty.getvalue()
    assert "[1/3 0:00] scene: rendering the reference mesh" in text and text.endswith("\r")


def test_run_prints_progress_lines_when_stderr_is_not_a_terminal_and_none_with_q(tmp_path):
    argv = [sys.executable, "-m", "harness.cli", "run", "fig6-spikes", "--resolution", "16x16", "--no-bump",
            "--no-annotated"]
    p = subprocess.run([*argv, "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) >= 2 and all(line.startswith("[") for line in lines) and "\r" not in p.stderr
    assert any("fig6-spikes: " in line for line in lines)
    q = subprocess.run([*argv, "--out", str(tmp_path / "q"), "-q"], capture_output=True, text=True, timeout=600)
    assert q.returncode == 0 and q.stderr == ""


@pytest.mark.parametrize("where, spelling", [("run", "--dicing-rate"), ("suite", "scenes[0].dicing_rate")])
def test_the_comparison_knobs_are_checked_one_way_everywhere(where, spelling, tmp_path, capsys):
    """The same bad value gets the same message from the command line and from a suite."""
    from harness.cli import main as cli

    if where == "run":
        rc = cli(["run", "default", "--dicing-rate", "-1", "--out", str(tmp_path / "o")])
    else:
        suite = tmp_path / "s.toml"
        suite.write_text('[[scenes]]\nscene = "default"\ndicing_rate = -1\n')
        rc = cli(["gate", str(suite), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert f"{spelling}: expected a positive finite number, got -1" in err[0]
