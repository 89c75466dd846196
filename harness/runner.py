"""Render one scene with every role's engine and compare: the work shared by ``run`` and ``gate``.

``run_scene`` renders IDM (the system under test), the reference mesh (the
truth) and, optionally, bump mapping (the baseline), compares IDM and bump
mapping against the reference and returns a ``SceneResult`` that the report
builder turns into a page.  Engines come from ``harness.engines`` (its
``RENDERERS`` map a role to a renderer; a test may override one with
``engines=``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from .compare import compare
from .engines import DEFAULT_METHOD, RENDERERS
from .memory import measure
from .report.outdir import slugify


def command_line(command, operands):
    """The command line as typed when run as ``idm-harness``, else rebuilt from the operands."""
    import shlex
    import sys

    if len(sys.argv) > 1 and sys.argv[0].endswith("idm-harness") and sys.argv[1] == command:
        return "idm-harness " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    return f"idm-harness {command} " + " ".join(shlex.quote(str(a)) for a in operands)


@dataclass
class SceneResult:
    """Everything a report page shows about one scene."""

    label: str
    scene: object
    params: dict
    frames: dict                      # "idm", "reference", optionally "bump" -> Frame
    wall: dict                        # seconds per engine, measured here
    comparison: object                # IDM vs reference
    bump_comparison: object = None    # bump mapping vs reference
    cached: dict = field(default_factory=dict)
    memory: dict = field(default_factory=dict)         # engine -> harness.memory.measure figures
    reference_error: str = ""         # the reference frame failed its oracle check (check_reference)
    checks: list = field(default_factory=list)          # gate checks (harness.gate.Check)
    extra_sections: list = field(default_factory=list)  # harness.report.Section, appended to the page

    @property
    def slug(self):
        return slugify(self.label)

    @property
    def breaches(self):
        return [c for c in self.checks if not c.ok]


REFERENCE_SAMPLE = 16
"""The oracle check of a reference frame casts rays through a REFERENCE_SAMPLE^2 grid of pixels."""


def check_reference(scene, frame, sample=REFERENCE_SAMPLE):
    """'' if the reference frame is plausible, else a one-line reason (the report shows it as an
    error of the reference, not of IDM).

    The brute-force oracle (``harness.brute_force``, no code shared with either engine) traces
    the rays through a stratified ``sample`` x ``sample`` grid of pixels.  The frame fails when it
    has no hit at all where the oracle hits one of those rays, or when it misses more than half of
    the (at least 8) sampled rays the oracle hits: silhouettes explain a few pixels, never half.
    A scene the oracle cannot march (``ValueError``: a shell far larger than its texels) is not
    judged.
    """
    import numpy as np

    from . import brute_force

    W, H = scene.camera.resolution
    xs = np.unique(((np.arange(sample) + 0.5) * W / sample).astype(np.int64))
    ys = np.unique(((np.arange(sample) + 0.5) * H / sample).astype(np.int64))
    x, y = (a.ravel() for a in np.meshgrid(xs, ys))
    d = scene.camera.pixel_directions(x, y)
    o = np.broadcast_to(scene.camera.eye, d.shape)
    try:
        oracle = brute_force.intersect(scene, o, d).hit
    except ValueError:
        return ""
    ref = np.asarray(frame.hit)[y, x]
    n_oracle = int(oracle.sum())
    missed = int((oracle & ~ref).sum())
    if n_oracle and not np.any(frame.hit):
        return (f"the reference frame has no hits, but the brute-force oracle hits {n_oracle} of {len(x)} "
                f"sampled pixels: the reference failed (IDM is not compared against it)")
    if n_oracle >= 8 and missed > n_oracle / 2:
        return (f"the reference misses {missed} of the {n_oracle} sampled pixels the brute-force oracle "
                f"hits: the reference failed (its coverage is not a measure of IDM)")
    return ""


def check_memory(scene, subdivisions=None, knob="a smaller --subdivisions"):
    """Raise ``idm.limits.MemoryLimitError`` (exit 2) when a run of ``scene`` would not fit the
    memory budget: its per-pixel arrays, and the reference mesh at ``subdivisions`` (a dicing
    rate's k is known only after measuring the view; ``reference_mesh.build`` checks it then,
    before tessellating)."""
    from idm import limits

    W, H = scene.camera.resolution
    limits.check(limits.pixel_bytes(W, H), f"{scene.name}: the frames at {W} x {H} pixels",
                 "a smaller --resolution")
    try:
        from reference_mesh.meshset import DEFAULT_SUBDIVISIONS, check_mesh_memory
    except ImportError:
        return
    k = DEFAULT_SUBDIVISIONS if subdivisions is None else subdivisions
    check_mesh_memory(scene, [k] * len(scene.objects), knob)


def reference_params(subdivisions=None, dicing_rate=None, refine=True, tolerance=None):
    """The reference's options as passed to its renderer (and keyed in the cache).  Hits are
    refined on the exact surface and certified by default; ``refine=False`` (facet hits) is
    passed on only when asked for, so renderers without the option still work."""
    out = {k: v for k, v in (("subdivisions", subdivisions), ("dicing_rate", dicing_rate),
                             ("tolerance", tolerance)) if v is not None}
    if not refine:
        out["refine"] = False
    return out


def run_scene(scene, label=None, *, method=DEFAULT_METHOD, tolerance=None, subdivisions=None, dicing_rate=None,
              bump=True, cache=None, progress=None, engines=None, mesh_tolerance=None, refine=True):
    """Render ``scene`` with IDM, the reference and (``bump``) bump mapping; compare.

    Parameters
    ----------
    scene : idm.Scene
    label : the page's name (default the scene's name)
    method, tolerance : passed to idm.render
    subdivisions, dicing_rate, mesh_tolerance : passed to reference_mesh.render (``tolerance``)
    refine : the reference's certified refinement (default on)
    cache : harness.cache.FrameCache for reference frames, or None
    progress : harness.progress.Progress, or None
    engines : mapping overriding ``harness.engines.RENDERERS`` entries (tests)
    """
    eng = dict(RENDERERS, **(engines or {}))
    label = label or scene.name
    check_memory(scene, subdivisions if dicing_rate is None and mesh_tolerance is None else 1)
    ref_params = reference_params(subdivisions, dicing_rate, refine, mesh_tolerance)
    frames, wall, cached, memory = {}, {}, {}, {}

    def step(text):
        if progress is not None:
            progress.step(f"{label}: {text}")

    key = None
    if cache is not None and cache.enabled and "reference" not in (engines or {}):
        from .cache import frame_key, reference_version

        key = frame_key(scene, "reference_mesh", ref_params, reference_version())
        step("reference (cache lookup)")
        t0 = time.perf_counter()
        frame = cache.load(key, scene)
        if frame is not None:
            frames["reference"], wall["reference"], cached["reference"] = frame, time.perf_counter() - t0, True
    if "reference" not in frames:
        step("rendering the reference mesh")
        t0 = time.perf_counter()
        frames["reference"], memory["reference"] = measure(lambda: eng["reference"](scene, **ref_params))
        wall["reference"] = time.perf_counter() - t0
        cached["reference"] = False
        if key is not None:
            cache.store(key, frames["reference"])

    step(f"rendering IDM ({method})")
    t0 = time.perf_counter()
    frames["idm"], memory["idm"] = measure(lambda: eng["idm"](scene, method=method, tolerance=tolerance))
    wall["idm"] = time.perf_counter() - t0
    if bump:
        step("rendering bump mapping")
        t0 = time.perf_counter()
        frames["bump"], memory["bump"] = measure(lambda: eng["bump"](scene))
        wall["bump"] = time.perf_counter() - t0

    step("checking the reference against the oracle")
    reference_error = "" if "reference" in (engines or {}) else check_reference(scene, frames["reference"])

    step("comparing")
    cmp = compare(frames["idm"], frames["reference"], scene)
    bcmp = compare(frames["bump"], frames["reference"], scene) if bump else None
    idm_stats = getattr(frames["idm"], "stats", None) or {}
    ref_stats = getattr(frames["reference"], "stats", None) or {}
    params = {"method": method, "tolerance": tolerance,
              **{("mesh_tolerance" if k == "tolerance" else k): v for k, v in ref_params.items()},
              # the values the engines used (the defaults filled in): what the report shows
              "tolerance_used": idm_stats.get("tolerance"),
              "subdivisions_used": ref_stats.get("subdivisions_per_object", ref_stats.get("subdivisions")),
              "resolution": list(scene.camera.resolution),
              "interpolation": sorted({o.texture.interpolation for o in scene.objects}),
              "surfaces": [o.surface.name for o in scene.objects]}
    return SceneResult(label=label, scene=scene, params=params, frames=frames, wall=wall,
                       comparison=cmp, bump_comparison=bcmp, cached=cached, memory=memory,
                       reference_error=reference_error)
