"""One CLI style: bad input is one line and exit 2 on every command (bench included), ``-q``
and ``--resolution WxH`` mean the same everywhere, ``trace`` defaults to the method ``run``
renders with, ``bench`` reports the threads it used and exits 1 on a target it did not meet."""

import json
import subprocess
import sys

import numpy as np
import pytest

import idm
import argparse

from harness.cli import RENDERING, build_parser, main
from harness.commands import bench
from harness.commands.options import ListAction
from idm.search import DEFAULT_METHOD, METHODS


def _subcommands():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices


def test_every_command_takes_quiet():
    for name, p in _subcommands().items():
        opts = {s for a in p._actions for s in a.option_strings}
        assert {"-q", "--quiet"} <= opts, f"{name} has no -q/--quiet"


def test_resolution_is_one_WxH_operand_everywhere():
    seen = set()
    for name, p in _subcommands().items():
        for a in p._actions:
            if "--resolution" in a.option_strings:
                seen.add(name)
                assert a.nargs is None and a.metavar == "WxH", f"{name} --resolution"
    assert seen == set(RENDERING)                     # every command that renders frames takes it


def _form(a):
    """What a user writes for an option: its spellings, a switch or a value, the value's type and choices
    (the metavar may name what the value refers to: ``figures --only FIG``, ``gate --only LABEL``)."""
    kind = ("switch" if a.nargs == 0 else "optional value" if a.nargs == "?" else
            "list" if isinstance(a, ListAction) else f"nargs {a.nargs}")
    choices = getattr(a, "item_choices", None) or a.choices
    return {"spellings": tuple(a.option_strings), "value": "switch" if kind == "switch" else "value",
            "type": getattr(a, "item_type", None) or a.type,
            "choices": tuple(choices) if choices else None, "const": a.const if a.nargs == "?" else None}


def _parsers():
    from harness.measure.accuracy import build_parser as accuracy_parser

    return {**{f"idm-harness {n}": p for n, p in _subcommands().items()},
            "python -m harness.measure.accuracy": accuracy_parser()}


def test_the_same_option_has_the_same_spelling_and_form_on_every_command():
    forms = {}                                        # dest -> {command: form}
    for cmd, p in _parsers().items():
        for a in p._actions:
            if a.option_strings and a.dest not in ("help", "worker"):
                forms.setdefault(a.dest, {})[cmd] = _form(a)
    shared = {d: f for d, f in forms.items() if len(f) > 1}
    assert {"method", "subdivisions", "interpolation", "resolution", "only", "cache", "json", "quiet", "out",
            "scheduler"} <= set(shared), sorted(shared)
    for dest, by_cmd in shared.items():
        first_cmd, first = next(iter(by_cmd.items()))
        for cmd, f in by_cmd.items():
            assert f == first, f"{dest}: {cmd} {f} but {first_cmd} {first}"
    # one list form: several values space- or comma-separated or repeated, wherever an option takes several
    for cmd, p in _parsers().items():
        for a in p._actions:
            assert a.nargs not in ("*", "+") or not a.option_strings or isinstance(a, ListAction), (cmd, a.dest)
            assert not isinstance(a, argparse._AppendAction), (cmd, a.dest)


@pytest.mark.parametrize("argv, dest, value", [
    (["bench", "--k", "1", "--k", "4"], "subdivisions", [1, 4]),                 # the old spelling
    (["bench", "-k", "1,4"], "subdivisions", [1, 4]),
    (["bench", "--subdivisions", "1", "4"], "subdivisions", [1, 4]),
    (["run", "-k", "2"], "subdivisions", 2),
    (["stress", "--methods", "paper"], "method", ["paper"]),                     # the old spelling
    (["stress", "--fast"], "quick", True),                                        # the old spelling
    (["stress", "--quick"], "quick", True),
    (["sweep", "--quick"], "quick", True),
    (["stress", "--method", "minmax,paper"], "method", ["minmax", "paper"]),
    (["stress"], "method", list(METHODS)),
    (["figures", "--only", "13", "14a"], "only", ["13", "14a"]),                   # the old form
    (["gate", "--only", "a,b", "--only", "c"], "only", ["a", "b", "c"]),
    (["gate", "--no-cache"], "cache", False),
    (["gate"], "cache", True),
    (["run", "--cache"], "cache", True),
    (["run", "--no-cache"], "cache", False),
    (["run"], "cache", False),
    (["trace", "s", "--pixel", "1", "1", "--json"], "json", "-"),                 # the old switch
    (["trace", "s", "--pixel", "1", "1", "--json", "t.json"], "json", "t.json"),
    (["bench", "--json", "b.json"], "json", "b.json"),
    (["gate", "--resolution", "8x8"], "resolution", "8x8"),
    (["sweep", "--resolution", "8x8"], "resolution", "8x8"),
])
def test_every_spelling_parses_to_the_same_value(argv, dest, value):
    assert getattr(build_parser().parse_args(argv), dest) == value


def test_accuracy_keeps_interp_as_an_alias():
    from harness.measure.accuracy import build_parser as accuracy_parser

    a = accuracy_parser().parse_args(["--interp", "bilinear", "--interpolation", "bicubic,midpoint4"])
    assert a.interpolation == ["bilinear", "bicubic", "midpoint4"]


def test_version(capsys):
    import tomllib
    from pathlib import Path

    want = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())["project"]["version"]
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"idm-harness {want}"


@pytest.mark.parametrize("argv, prog", [
    (["gate", "--bogus"], "idm-harness gate"),
    (["run", "default", "--frobnicate", "1"], "idm-harness run"),
    (["figures", "--only"], "idm-harness figures"),
    (["stress", "--method", "nope"], "idm-harness stress"),
    (["bench", "-k", "x"], "idm-harness bench"),
])
def test_a_refused_option_names_the_subcommand(argv, prog, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{prog}: error: "), err


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--k", "0", "--repeats", "1", "--resolution", "8x8", "--engines", "mesh"],
     "--subdivisions: expected a positive"),
    (["bench", "--resolution", "8", "8"], "--resolution: expected WIDTHxHEIGHT"),
    (["bench", "--repeats", "0"], "--repeats: expected a positive integer"),
    (["bench", "--threads", "0"], "--threads: expected a positive integer"),
    (["bench", "--engines", "gpu"], "--engines: expected a subset"),
    (["bench", "no-such-scene"], "no-such-scene: file: expected"),
    (["run", "default", "--resolution", "8"], "--resolution: expected WIDTHxHEIGHT"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in captured.err
    assert captured.out == "" and list(tmp_path.iterdir()) == []         # refused before any work


def test_python_dash_m_entry_point_catches_the_commands_usage_errors(tmp_path):
    """``python -m harness.cli`` runs the module as __main__: the commands' UsageError must still be caught."""
    for argv in (["bench", "--k", "0"], ["run", "default", "--subdivisions", "0"]):
        p = subprocess.run([sys.executable, "-m", "harness.cli", *argv], cwd=tmp_path, capture_output=True,
                           text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [
    ["harness.measure.accuracy", "--method", "nope"],
    ["harness.measure.accuracy", "--rays", "0"],
    ["harness.measure.mesh_bench", "--bogus"],
])
def test_measurement_entry_points_reject_bad_input_in_one_line(argv):
    p = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and p.stderr.startswith(f"python -m {argv[0]}: error:")


def test_judge_targets_on_both_sides_of_each_bound():
    targets = {"a": (">=", 1.0), "b": ("<=", 4.0)}
    got = {n: met for n, _, _, _, met in bench.judge_targets({"a": 1.0, "b": 4.5, "c": 9.0}, targets)}
    assert got == {"a": True, "b": False}                # c has no target: informational
    got = {n: met for n, _, _, _, met in bench.judge_targets({"a": 0.99, "b": 4.0}, targets)}
    assert got == {"a": False, "b": True}


def test_bench_clamps_threads_shows_its_plan_and_exits_1_on_a_missed_target(tmp_path, capsys, monkeypatch):
    # the pyramid-over-texture ratio does not depend on timing: a bound below it is certainly missed
    monkeypatch.setitem(bench.TARGETS, "idm_structure_over_texture", ("<=", 0.5))
    out = tmp_path / "bench.json"
    rc = main(["bench", "fig6-spikes", "--engines", "idm", "--resolution", "8x8", "--repeats", "2",
               "--threads", "99", "--json", str(out)])
    text = capsys.readouterr().out
    cores = bench.available_threads()
    assert f"threads {cores} (asked for 99, clamped to the {cores} cores)" in text
    assert text.index("plan: IDM (minmax)") < text.index("ran idm")          # the plan comes first
    assert "repeat 1/2" in text and "repeat 2/2" in text                     # progress
    assert "idm_structure_over_texture" in text and "NOT met" in text
    assert rc == 1
    doc = json.loads(out.read_text())
    assert doc["threads"] == cores and doc["threads_asked"] == 99
    assert doc["results"]["idm"]["threads"] == cores
    assert doc["targets"]["idm_structure_over_texture"]["met"] is False


def test_bench_quiet_prints_no_progress_lines(tmp_path, capsys):
    rc = main(["bench", "fig6-spikes", "--engines", "bump", "--resolution", "8x8", "--repeats", "2", "-q"])
    text = capsys.readouterr().out
    assert rc == 0 and "ran bump" in text and "repeat 1/2" not in text


def test_trace_defaults_to_the_method_run_renders_with(tmp_path, capsys):
    """A pixel seen in a report (run: minmax) traces to the very same hit without --method."""
    scene = idm.load_scene("fig6-spikes").with_resolution(32, 32)
    frame = idm.render(scene)                                 # what `run` shows in the report
    x, y = 16, 14
    assert frame.hit[y, x]
    assert main(["trace", "fig6-spikes", "--resolution", "32x32", "--pixel", str(x), str(y), "--no-picture",
                 "--out", str(tmp_path / "t"), "-q"]) == 0
    text = capsys.readouterr().out
    doc = json.loads((tmp_path / "t" / "trace.json").read_text())
    assert doc["method"] == DEFAULT_METHOD
    assert doc["result"]["t"] == float(frame.t[y, x])
    assert f"pixel ({x}, {y}): origin" in text
    assert "decision" not in text                             # -q: the result, not the step table


def test_trace_world_ray_wording(tmp_path, capsys):
    assert main(["trace", "fig6-spikes", "--ray", "0", "0", "4", "0", "0", "-1", "--no-picture", "-q",
                 "--out", str(tmp_path / "t")]) == 0
    text = capsys.readouterr().out
    assert "world ray: origin [0.0, 0.0, 4.0], direction [0.0, 0.0, -1.0]" in text and "ray ray" not in text


def test_gate_duration_format():
    from harness.gate import duration

    assert duration(1.84) == "1.8 s" and duration(18.4) == "18.4 s" and duration(125.2) == "2 min 05 s"


def test_scene_repr_summarises_instead_of_dumping_arrays():
    scene = idm.load_scene("fig13-cube")                      # an 800x400 texture
    text = repr(scene)
    assert len(text) < 800 and "array(" not in text and "\n" not in text
    assert "800x400 samples" in text and "sphere(radius=1)" in text
    obj = scene.objects[0]
    assert repr(obj).startswith("SceneObject('sphere-0'") and len(repr(obj.texture)) < 200
    assert str(scene) == text
    h = obj.texture.heights
    assert f"[{float(np.min(h)):.6g}, {float(np.max(h)):.6g}]" in repr(obj.texture)
