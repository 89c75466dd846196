"""Interrupts, kills and concurrent runs (issue 14): Ctrl-C during the imports is "interrupted"
(exit 130, no traceback); a Ctrl-C swallowed in a weakref callback still fails the gate; folders
left by SIGKILL are removed by the next run; two processes writing one --out take turns."""

import gc
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
import weakref
from pathlib import Path

import pytest

from harness import engines as harness_engines
from harness.cli import main
from harness.report.outdir import MARKER, is_report_folder, remove_stale_siblings, report_folder

from test_gate import write_suite

ROOT = Path(__file__).resolve().parents[1]


# (a SIGINT within the first ~50 ms lands in the interpreter's own start-up, site.py, before any code of
# ours runs; the delays start after it, in the imports of numpy, numba and the engines)
@pytest.mark.parametrize("delay", [0.25, 0.5, 0.8, 1.2])
def test_sigint_during_startup_imports_is_an_interrupt_not_a_traceback(tmp_path, delay):
    p = subprocess.Popen([sys.executable, "-m", "harness.cli", "run", "default", "-q", "--out", str(tmp_path / "r")],
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert p.returncode in (130, -signal.SIGINT), (p.returncode, err)
    if p.returncode == 130:
        assert err.strip().endswith("interrupted")
    assert not (tmp_path / "r").exists()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed one
def test_sigint_swallowed_in_a_weakref_callback_does_not_pass_the_gate(tmp_path, capsys, monkeypatch):
    class Thing:
        pass

    real_bump = harness_engines.RENDERERS["idm"]

    def idm_that_is_interrupted(scene, **kw):
        frame = real_bump(scene, **kw)
        t = Thing()
        # the KeyboardInterrupt raised by the handler inside this callback is swallowed by Python
        ref = weakref.ref(t, lambda r: os.kill(os.getpid(), signal.SIGINT))
        del t
        gc.collect()
        assert ref() is None
        return frame

    monkeypatch.setitem(harness_engines.RENDERERS, "idm", idm_that_is_interrupted)
    suite = write_suite(tmp_path, {"coverage_mismatch": 1.0}, name="s",
                        scenes='[[scenes]]\nscene = "sphere.toml"\nresolution = [12, 12]\n')
    rc = main(["gate", str(suite), "--out", str(tmp_path / "g"), "--no-cache", "-q", "--no-annotated"])
    printed = capsys.readouterr()
    assert rc == 130
    assert "pass" not in printed.out and "interrupted" in printed.err
    assert not (tmp_path / "g").exists()                      # nothing published


def _killed_midway(out):
    with report_folder(out) as tmp:
        (tmp / "half.txt").write_text("half")
        os.kill(os.getpid(), signal.SIGKILL)


def test_folders_left_by_sigkill_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "rep"
    ctx = multiprocessing.get_context("fork")
    seen = set()
    for _ in range(2):
        p = ctx.Process(target=_killed_midway, args=(out,))
        p.start()
        p.join(30)
        assert p.exitcode == -signal.SIGKILL
        left = {q.name for q in tmp_path.iterdir() if q.name.startswith(".rep.tmp-")}
        assert len(left) == 1 and not left & seen         # each run removed the one before it
        seen |= left
    with report_folder(out) as tmp:
        (tmp / "index.html").write_text("ok")
    assert sorted(q.name for q in tmp_path.iterdir()) == ["rep"]
    assert is_report_folder(out) and remove_stale_siblings(out) == []


def _writer(out, tag, n, errors):
    for k in range(n):
        try:
            with report_folder(out, meta={"writer": tag}) as tmp:
                for j in range(20):
                    (tmp / f"f{j}.txt").write_text(f"{tag}-{k}")
        except Exception as exc:                      # noqa: BLE001 - the test counts every failure
            errors.put(f"{tag}: {type(exc).__name__}: {exc}")


def test_two_processes_writing_one_out_take_turns(tmp_path):
    out = tmp_path / "shared"
    ctx = multiprocessing.get_context("fork")
    errors = ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(out, t, 400, errors)) for t in ("a", "b")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    failures = []
    while not errors.empty():
        failures.append(errors.get())
    assert not failures, failures[:5]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["shared"]      # no leftovers
    marker = json.loads((out / MARKER).read_text())
    texts = {(out / f"f{j}.txt").read_text() for j in range(20)}
    assert len(texts) == 1 and texts.pop().startswith(marker["writer"])    # one writer's whole report
