"""Shared helpers for the harness tests (compare, report, gate, CLI, browser).

* ``tiny_scene`` — small dict scenes that render in well under a second.
* ``engines_for_tests`` — the engines the harness tests run: the real ones when
  ``idm.render`` exists, else stand-ins (a coarse reference mesh plays IDM, and a
  perturbed copy of it plays bump mapping) so the harness is testable on its own.
* ``session_report`` — one report built per test session (32x32, two scenes),
  shared by test_report*.py and test_browser*.py.
"""

from __future__ import annotations

import atexit
import copy
import functools
import shutil
import tempfile
from pathlib import Path

SPHERE = {
    "name": "tiny-sphere",
    "camera": {"eye": [0.0, -3.6, 0.9], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
               "fov_y_deg": 40.0, "resolution": [32, 32]},
    "objects": [{"surface": "sphere", "radius": 1.0,
                 "displacement": {"texture": "noise", "params": {"size": [24, 12], "seed": 2, "smooth": 1},
                                  "scale": 0.12}}],
    "lights": [{"kind": "point", "position": [3.0, -2.0, 3.0]}],
}

PLANE = {
    "name": "tiny-plane",
    "camera": {"eye": [0.0, -2.6, 1.6], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
               "fov_y_deg": 45.0, "resolution": [32, 32]},
    "objects": [{"surface": "plane", "size": [2.5, 2.5],
                 "displacement": {"texture": "noise", "params": {"size": [16, 16], "seed": 4, "smooth": 1},
                                  "scale": 0.2, "interpolation": "bicubic"}},
                {"surface": "sphere", "radius": 0.3, "translate": [0.2, 0.1, 0.6],
                 "displacement": {"texture": "constant"}}],
    "lights": [{"kind": "point", "position": [-1.5, -1.0, 3.0]}],
}


def tiny_scene(which="sphere", **overrides):
    import idm

    base = copy.deepcopy({"sphere": SPHERE, "plane": PLANE}[which])
    return idm.load_scene(base, overrides=overrides or None)


def have_idm_render():
    try:
        import idm

        idm.render  # noqa: B018
        return True
    except AttributeError:
        return False


def stand_in_engines():
    """Engines that need only reference_mesh: IDM = mesh at k=1, reference at k=2
    (the harness's default reference parameters are then used unchanged)."""
    import reference_mesh

    from harness.synthetic import perturb

    def idm_engine(scene, method="minmax", tolerance=None, shading="idm"):
        frame = reference_mesh.render(scene, subdivisions=1)
        return perturb(frame, normal_deg=4.0, image=0.03) if shading == "bump" else frame

    def bump_engine(scene, method="minmax"):
        return idm_engine(scene, shading="bump")

    def reference_engine(scene, subdivisions=None, dicing_rate=None):
        return reference_mesh.render(scene, subdivisions=subdivisions or 2)

    return {"idm": idm_engine, "bump": bump_engine, "reference": reference_engine}


def engines_for_tests():
    """{} (the real engines) when idm.render exists, else the stand-ins."""
    return {} if have_idm_render() else stand_in_engines()


def install_engines(monkeypatch):
    """Patch harness.runner.ENGINES for a test (so CLI commands use them)."""
    from harness import runner

    for k, v in engines_for_tests().items():
        monkeypatch.setitem(runner.ENGINES, k, v)


@functools.lru_cache(maxsize=None)
def session_report():
    """Build one report (two tiny scenes, 32x32) per test process; returns its folder.

    Built through the ``run`` command's code path so the browser test sees what
    users see.
    """
    from harness import runner
    from harness.report import build_report

    root = Path(tempfile.mkdtemp(prefix="idm-harness-report-test-"))
    atexit.register(shutil.rmtree, root, True)
    engines = engines_for_tests()
    results = [runner.run_scene(tiny_scene("sphere"), engines=engines),
               runner.run_scene(tiny_scene("plane"), engines=engines)]
    out = root / "report"
    build_report(out, results, title="test report", command="pytest")
    return out, results
