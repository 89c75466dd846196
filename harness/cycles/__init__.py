"""Blender Cycles' true displacement as an outside engine, ``cycles`` (needs the
``[blender]`` extra: ``bpy``).

Cycles renders whole frames, not arbitrary rays, so the engine answers only its scene's
own camera rays, and what it returns is the hit of the ray *Cycles* traced at each pixel
(its Position pass), which sits up to 0.005 px off the pixel centre (the Box filter of
Cycles' smallest width, 0.01 px).  ``traced_directions`` keeps those rays; ``compare``
traces the certified reference along them, so the comparison judges Cycles' geometry
along Cycles' rays.

Blender runs in a child process (``_blender_job.py``, ``sys.executable`` with ``bpy``
importable): Blender is one global state per process, prints to the terminal and loads
its own libraries; a child keeps all of it out of the harness, and a crash or a hang of
Blender is an error with its last line, not a dead harness.

Conventions (each tested in ``tests/test_cycles.py``; ``docs/engines.md``, "Blender
Cycles"):

* camera: Blender's camera matrix has the contract's right, true-up and backward axes as
  columns, the vertical field of view with ``sensor_fit = VERTICAL``;
* one ray per pixel: 1 sample, Box filter of width 0.01 px, fixed seed, no denoising;
* the Depth pass is planar depth (along the view axis): t is ``|Position - eye|``;
* the height image: Non-Color float data, rows bottom-up (Blender's first row is v = 0 as
  in the contract), Linear lookup texel-centred as the contract's bilinear; one extension
  mode for both axes, so periodic textures get one wrapped column on each side and Extend
  (clamp), which clamps v as the contract does;
* Cubic (a B-spline) and midpoint4 (no equivalent) are refused (``export.check_scene``);
* shadows: Cycles exposes no per-light shadow state, so the engine renders its scene with
  the lights dropped (ambient shading only) and ``compare`` does the same to the reference.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import fields

import numpy as np

from idm.engine import Engine, render_frame
from idm.hits import Hits

from ..frame_files import read_frame
from .export import (DEFAULT_BASE_RESOLUTION, DEFAULT_DICING_RATE, CyclesUnsupported, check_scene,
                     parse_base_resolution, scene_job)

__all__ = ["CyclesEngine", "CyclesError", "CyclesUnsupported", "blender_available", "compare",
           "reference_along", "render", "without_lights"]

JOB_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_blender_job.py")


class CyclesError(RuntimeError):
    """Blender could not render (its last message on one line)."""


def blender_available():
    """Whether ``bpy`` can be imported by this Python (the ``[blender]`` extra)."""
    return importlib.util.find_spec("bpy") is not None


def without_lights(scene):
    """A copy of ``scene`` with no lights (shading from ``ambient`` only)."""
    s = copy.copy(scene)
    s.lights = []
    s.raw = copy.deepcopy(scene.raw)
    s.raw.pop("lights", None)
    return s


class CyclesEngine(Engine):
    """Blender Cycles with true displacement (adaptive subdivision) of a base mesh.

    Options: ``dicing_rate`` (pixels, the micro-polygon size Cycles dices to, default 0.5),
    ``base_resolution`` ("NUxNV" faces of the base mesh over the (u, v) domain, default
    256x128), ``threads`` (Cycles' render threads, default 2; one ray per pixel, so the
    frame does not depend on it), ``timeout`` (seconds for Blender, default 1800).
    """

    name = "cycles"
    role = "outside"
    label = "cycles"

    def __init__(self, scene, dicing_rate=DEFAULT_DICING_RATE, base_resolution=DEFAULT_BASE_RESOLUTION,
                 threads=2, timeout=1800.0):
        super().__init__(without_lights(scene))
        self.dicing_rate = dicing_rate
        self.base_resolution = parse_base_resolution(base_resolution)
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads: expected a positive integer, got {threads!r}")
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
            raise ValueError(f"timeout: expected a positive number of seconds, got {timeout!r}")
        self.threads = threads
        self.timeout = float(timeout)
        t0 = time.perf_counter()
        self.settings, self.arrays = scene_job(self.scene, self.base_resolution, dicing_rate)
        self.prepare_timings = {"export": time.perf_counter() - t0}
        self.traced_directions = None
        self.cycles_image = None
        self.frame_info = None
        self.blender_seconds = None

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        o, d = self.scene.camera.rays()
        if (np.shape(origins) != o.shape or not np.array_equal(origins, o) or not np.array_equal(directions, d)
                or np.any(np.asarray(t_min) != 0) or np.any(np.asarray(t_max) != np.inf)):
            raise ValueError("cycles: Blender renders whole frames; the engine traces only its scene's "
                             "camera rays (render_frame), not arbitrary rays")
        with tempfile.TemporaryDirectory(prefix="idm-cycles-") as tmp:
            path = self.render_exr(os.path.join(tmp, "passes.exr"))
            frame, self.frame_info, rays = read_frame(path, self.scene)
        W, H = self.scene.camera.resolution
        self.traced_directions = d if rays is None else rays[1]
        self.cycles_image = frame.image
        hits = Hits(**{f.name: getattr(frame, f.name).reshape((W * H,) + getattr(frame, f.name).shape[2:])
                       for f in fields(Hits)})
        hits.steps[:] = 1
        return hits

    def occluded(self, hits, light):
        raise CyclesUnsupported("cycles: Cycles exposes no per-light shadow state; the engine renders "
                                "its scene without lights")

    def render_exr(self, path):
        """Run Blender on the exported scene and write its passes (multilayer EXR) to ``path``,
        complete or not at all (Blender writes into a private folder beside it; the file is
        moved into place in one rename)."""
        if not blender_available():
            raise CyclesError("cycles: bpy is not installed (pip install -e '.[blender]')")
        path = os.path.abspath(path)
        ext = max(self.scene.world_extent(), 1e-9)
        dist = float(np.linalg.norm(self.scene.camera.eye)) + ext
        with tempfile.TemporaryDirectory(prefix=".idm-cycles-", dir=os.path.dirname(path)) as tmp:
            job = dict(self.settings, arrays=os.path.join(tmp, "arrays.npz"), output=os.path.join(tmp, "passes.exr"),
                       threads=self.threads, clip_start=1e-6 * ext, clip_end=4 * dist,
                       emission=[list(map(float, o.albedo * self.scene.ambient)) for o in self.scene.objects])
            np.savez(job["arrays"], **self.arrays)
            job_path = os.path.join(tmp, "job.json")
            with open(job_path, "w") as f:
                json.dump(job, f)
            t0 = time.perf_counter()
            try:
                proc = subprocess.run([sys.executable, JOB_SCRIPT, job_path], capture_output=True, text=True,
                                      timeout=self.timeout)
            except subprocess.TimeoutExpired:
                raise CyclesError(f"cycles: Blender did not finish within {self.timeout:g} s") from None
            finally:
                self.blender_seconds = time.perf_counter() - t0
            if proc.returncode != 0 or not os.path.exists(job["output"]):
                lines = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
                last = lines[-1].strip() if lines else f"exit status {proc.returncode}"
                raise CyclesError(f"cycles: Blender failed (exit {proc.returncode}): {last}")
            os.replace(job["output"], path)
        return path

    def stats(self):
        nu, nv = self.base_resolution
        return {"dicing_rate": float(self.dicing_rate), "base_resolution": f"{nu}x{nv}",
                "threads": self.threads, "blender_seconds": self.blender_seconds}


def render(scene, **options):
    """The Cycles frame of ``scene`` (lights dropped) and the engine (its ``traced_directions``).
    The frame's image is Cycles' own Combined pass (an emission of albedo * ambient: the
    contract's shading without lights), composited over the background."""
    start = time.perf_counter()
    engine = CyclesEngine(scene, **options)
    frame = render_frame(engine, start)
    frame.image = engine.cycles_image
    return frame, engine


def reference_along(scene, directions, **options):
    """The certified reference frame of ``scene`` along the camera rays ``directions``
    ((H W, 3) unit vectors from the eye, row-major from the top-left pixel), as ``compare``
    of a frame file traces it: the one render driver with the reference's engine, its options
    as the harness gives them (``harness.service.reference_options``: ``subdivisions``,
    ``dicing_rate``, ``tolerance``, ``refine=True``), along those rays."""
    from idm.engine import make_engine

    from ..service import engine_for, reference_options

    origins = np.broadcast_to(scene.camera.eye, directions.shape).copy()
    engine = make_engine(engine_for("reference"), scene, **reference_options(**options))
    return render_frame(engine, rays=(origins, directions))


def compare(scene, dicing_rate=DEFAULT_DICING_RATE, base_resolution=DEFAULT_BASE_RESOLUTION, threads=2,
            reference=None):
    """Render ``scene`` with Cycles and compare it against the certified reference traced
    along the rays Cycles traced.  Returns (Comparison, cycles frame, reference frame)."""
    import harness

    frame, engine = render(scene, dicing_rate=dicing_rate, base_resolution=base_resolution, threads=threads)
    ref = reference_along(engine.scene, engine.traced_directions, **(reference or {}))
    return harness.compare(frame, ref, engine.scene), frame, ref
