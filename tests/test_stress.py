"""``idm-harness stress``: the hard-case suite runs (fast subset) in CI, its policy is
explicit, and it writes its table, JSON and pages only into its output folder."""

import html
import json
import math
import re

import numpy as np

from harness import stress as S
from harness.cli import main
from idm import hits as H


def test_stress_fast_subset_passes_for_minmax(capsys):
    # the CI gate: every fast case, both methods; exit 0 unless minmax fails a check
    # (the paper method's failures are reported, not fatal: --fail-on minmax)
    rc = main(["stress", "--quick", "--no-report", "-q"])
    out = capsys.readouterr().out
    assert "sphere-pole-hit" in out and "plane-grazing-edges" in out and "policy:" in out
    assert rc == 0, out[-3000:]


def test_stress_policy_flag_decides_which_failures_are_fatal(capsys):
    # the paper's chord in the final texel puts its hits off by up to half a texel on
    # this case: reported always, fatal only when asked for
    args = ["stress", "--quick", "--no-report", "-q", "--case", "sphere-equator", "--methods", "paper"]
    assert main(args + ["--fail-on", "none"]) == 0
    assert main(args + ["--fail-on", "paper"]) == 1
    assert "FAILED: paper" in capsys.readouterr().out


def test_stress_writes_json_text_and_pages(tmp_path, capsys):
    out = tmp_path / "st"
    assert main(["stress", "--quick", "-q", "--case", "pole", "--scenes", "fig6-spikes", "--resolution", "16x16",
                 "--fail-on", "none", "--out", str(out)]) == 0
    doc = json.loads((out / "stress.json").read_text())
    assert {c["case"] for c in doc["cases"]} == {"sphere-pole-hit", "sphere-pole-near"}
    for c in doc["cases"]:
        for m in ("paper", "minmax"):
            r = c["methods"][m]
            assert r["finite"] and r["repeat"] and r["n"] == c["rays"]
    assert doc["scenes"][0]["label"] == "fig6-spikes"
    assert {"all rays", "silhouette"} <= {r["case"] for r in doc["scenes"][0]["rows"]}
    for name in ("index.html", "stress.html", "special-cases.html", "stress.txt"):
        assert (out / name).is_file()
    assert (out / "special-cases" / "0-paper-flags.png").is_file()
    assert "special cases of fig6-spikes" in capsys.readouterr().out


def test_stress_lists_cases_and_rejects_bad_input(capsys):
    assert main(["stress", "--list", "--fast"]) == 0
    listed = capsys.readouterr().out
    assert "sphere-axis-along" in listed and "cone-apex-ends" in listed
    assert main(["stress", "--methods", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--methods: expected one of minmax, paper, got 'nope'" in err[0]


def test_stress_cases_exercise_what_they_claim():
    # every case's rays meet the special case it is named for (geometric classification)
    for c in S.build_cases(fast=True):
        if c.expect == 0:
            continue
        r = S.run_case(c, methods=("minmax",))
        met = sum(r.geometric.get(name, 0) for bit, name in H.FLAG_NAMES.items() if c.expect & bit)
        assert met > 0, (c.name, r.geometric)


def test_stress_repeat_check_catches_nondeterminism(monkeypatch):
    # a method whose second run differs must fail the repeat check
    c = S.build_cases(fast=True, only=["sphere-seam"])[0]
    real = S._method_hits
    calls = {"n": 0}

    def flaky(case, method, threads=None):
        h, seconds = real(case, method, threads)
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            h.t = np.where(h.hit, np.nextafter(h.t, np.inf), h.t)
        return h, seconds

    monkeypatch.setattr(S, "_method_hits", flaky)
    r = S.run_case(c, methods=("minmax",))
    assert not r.methods["minmax"].repeat and r.methods["minmax"].failures >= 1


def test_every_printed_worst_ray_replays_with_its_trace_command(tmp_path, capsys, monkeypatch):
    """The stress report writes each case's scene next to it and prints full trace commands: run
    them and the traced hit is the one the stress run recorded for that ray and method, rays that
    start on the surface (``--leaving 0``) included."""
    import shlex

    monkeypatch.chdir(tmp_path)
    assert main(["stress", "--quick", "--method", "paper", "--fail-on", "none", "--case", "sphere-pole-hit",
                 "--case", "sphere-on-surface", "--case", "scale-1000", "--out", "st"]) == 0
    text = capsys.readouterr().out
    doc = json.loads((tmp_path / "st" / "stress.json").read_text())
    recorded = {(c["case"], m, w[0]): w[2] for c in doc["cases"] for m, r in c["methods"].items() for w in r["worst"]}
    oracle_t = {(c["case"], m, w[0]): w[3] for c in doc["cases"] for m, r in c["methods"].items() for w in r["worst"]}
    # stdout: the worst ray of each case and method; the page: every worst ray, each with its command
    printed = [line.strip() for line in text.splitlines() if " ray " in line and ": idm-harness trace " in line]
    assert [line.split(" ")[0] for line in printed] == ["sphere-pole-hit", "sphere-on-surface", "scale-1000"]
    page = (tmp_path / "st" / "stress.html").read_text()
    rows = re.findall(r"<tr><td>([^<]+)</td><td>([^<]+)</td><td class=\"num\">(\d+)</td>.*?<code>(.*?)</code>",
                      page.split("Worst rays", 1)[1])
    lines = [f"{case} {m} ray {i}: " + html.unescape(re.sub("<[^>]+>", "", code)) for case, m, i, code in rows]
    assert len(lines) == sum(min(5, len(r["worst"])) for c in doc["cases"] for r in c["methods"].values()) > len(printed)
    assert {line.split(" (")[0] + ":" + line.split("):", 1)[1] for line in printed} <= set(lines)
    assert all(line.endswith(" --leaving 0") == line.startswith("sphere-on-surface ") for line in lines)
    assert "scenes/sphere-pole-hit.toml" in page
    assert "<b>" in (tmp_path / "st" / "index.html").read_text().split("Summary", 1)[1][:400]   # the verdict
    for k, line in enumerate(lines):
        head, cmd = line.split(": idm-harness trace ", 1)
        case, method, _, i = head.split(" ")
        argv = ["trace", *shlex.split(cmd), "--no-picture", "-q", "--out", f"tr{k}"]
        assert main(argv) == 0
        out = capsys.readouterr().out
        traced = json.loads((tmp_path / f"tr{k}" / "trace.json").read_text())
        t, want = traced["result"]["t"], recorded[(case, method, int(i))]
        # the same ray searched the same way, bit for bit (a transformed object too: the transforms
        # map one row as they map a batch)
        assert t == want or (math.isinf(t) and math.isinf(want)), (line, t, want)
        if case == "sphere-on-surface":
            assert traced["ray"]["leaving"] == 0 and not traced["truth"]["reference"]["asked"]
            assert "reference (certified mesh): not asked: the ray starts on object 0's surface" in out
            # the oracle as the suite's: its step, one step past the origin, the same t
            assert traced["truth"]["oracle"]["t_min"] == traced["truth"]["oracle"]["step"] > 0
            assert traced["truth"]["oracle"]["t"] == oracle_t[(case, method, int(i))]
            assert traced["objects"][0]["sense"] == 1
