"""Shared helpers for the harness tests (compare, report, gate, CLI, browser).

* ``tiny_scene`` — small dict scenes that render in well under a second.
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


def empty_frame(scene):
    """A Frame of the scene's camera in which no pixel hit anything (a failed reference)."""
    import numpy as np

    from idm.hits import Frame, Hits

    W, H = scene.camera.resolution
    return Frame.from_hits(Hits.empty(W * H), (W, H), np.zeros((W * H, max(1, len(scene.lights))), bool),
                           np.zeros((W * H, 3)))


def tiny_scene(which="sphere", **overrides):
    import idm

    base = copy.deepcopy({"sphere": SPHERE, "plane": PLANE}[which])
    return idm.load_scene(base, overrides=overrides or None)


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
    results = [runner.run_scene(tiny_scene("sphere")), runner.run_scene(tiny_scene("plane"))]
    out = root / "report"
    build_report(out, results, title="test report", command="pytest")
    return out, results
