"""Render one scene with every role's engine and compare: the work shared by ``run`` and ``gate``.

``run_scene`` renders IDM (the system under test), the reference mesh (the
truth) and, optionally, bump mapping (the baseline) through the render service
(``harness.service``), compares IDM and bump mapping against the reference and
returns a ``SceneResult`` that the report builder turns into a page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .compare import compare
from .engine_check import EngineError, empty_frame
from .report.outdir import slugify
from .roles import DEFAULT_ENGINE as DEFAULT_METHOD
from .roles import REFERENCE


def command_line(command, operands):
    """The command line as typed (``harness.cli.main``'s arguments, however it was started: the
    ``idm-harness`` script, ``python -m harness.cli`` or ``main([...])``), else rebuilt from the operands."""
    import shlex

    from .cli import running_argv

    argv = running_argv()
    if argv and argv[0] == command:
        return "idm-harness " + " ".join(shlex.quote(a) for a in argv)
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
    engine_error: str = ""            # the engine under test failed (harness.engine_check.EngineError)
    checks: list = field(default_factory=list)          # gate checks (harness.gate.Check)
    extra_sections: list = field(default_factory=list)  # harness.report.Section, appended to the page
    view3d: object = None             # harness.view3d.View3D, made after the renders (run_scene)

    @property
    def slug(self):
        return slugify(self.label)

    @property
    def breaches(self):
        return [c for c in self.checks if not c.ok]


SHADOW_METRICS = ("shadow_mismatch", "shadow_mismatch_pixels", "shadow_mismatch_near_boundary",
                  "shadow_mismatch_interior")
"""The metrics a frame file without a ``shadow`` field cannot be judged on (NaN)."""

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


def _under_test(scene, overrides, method, tolerance, engine, engine_options, frame):
    """How ``run_scene`` gets the frame under test (role "idm"): {"engine", "options", "renderer"
    (None: the service's engine), "reference" (a renderer of the reference along a frame file's
    own rays, or None), "title", "params"}."""
    if frame is not None:
        from idm.engine import make_engine, render_frame

        rays = frame[2]
        along = None if rays is None else (
            lambda sc, **opts: render_frame(make_engine(REFERENCE, sc, **opts), rays=rays))
        return {"engine": "frame", "options": {}, "renderer": lambda sc, **opts: frame[0], "reference": along,
                "title": f"the frame file {frame[1].path}", "params": {"frame_file": frame[1].to_dict()}}
    if engine is None or "idm" in overrides:
        options = {"tolerance": tolerance}
        if "idm" in overrides:
            options["method"] = method
        return {"engine": method, "options": options, "renderer": None, "reference": None,
                "title": f"IDM ({method})", "params": {}}
    from idm.engine import is_builtin

    options = dict(engine_options or {})
    if is_builtin(engine) and tolerance is not None:
        options.setdefault("tolerance", tolerance)
    return {"engine": engine, "options": options, "renderer": None, "reference": None,
            "title": f"the engine {engine}", "params": {"engine": engine, "engine_options": dict(engine_options or {})}}


def _sections(engine_error, frame):
    """The page's sections on the engine's failure and on a frame file's route."""
    from .report import Section
    from .report.html import esc

    out = []
    if engine_error:
        out.append(Section("The engine under test failed",
                           f'<p class="bad"><b>{esc(engine_error)}</b>. Nothing of it is compared: the frame '
                           f'shown in its place is empty.</p>'))
    if frame is not None:
        out.append(Section("Frame file", f"<p>{esc(frame[1].describe())}.</p>"))
    return out


def run_scene(scene, label=None, *, method=DEFAULT_METHOD, tolerance=None, subdivisions=None, dicing_rate=None,
              bump=True, cache=None, progress=None, engines=None, mesh_tolerance=None, refine=True, view=True,
              engine=None, engine_options=None, frame=None):
    """Render ``scene`` with IDM, the reference and (``bump``) bump mapping; compare.

    Every frame comes from ``harness.service.render``.  The caller checks the scene against the
    memory budget first (``harness.service.check_memory``: the commands do, for every scene,
    before any heavy work).

    Parameters
    ----------
    scene : idm.Scene
    label : the page's name (default the scene's name)
    method, tolerance : the engine under test (an IDM method by default) and its tolerance
    subdivisions, dicing_rate, mesh_tolerance : the reference mesh's (``tolerance``)
    refine : the reference's certified refinement (default on)
    cache : harness.cache.FrameCache for reference frames, or None
    progress : harness.progress.Progress, or None
    engines : role -> callable(scene, **options) -> Frame standing in for that role's engine (tests)
    view : make the 3D view of the reference mesh coloured by the error (``harness.view3d``)
    engine, engine_options : the engine under test by name instead of ``method`` (an outside
        engine: entry point or MODULE:ATTR, checked by ``harness.engine_check``) and its options
    frame : (Frame, FrameInfo, rays) of ``harness.frame_files.read_frame``: a frame from a file as
        the frame under test; with rays, the reference is traced along them (not cached)
    """
    from . import service

    overrides = engines or {}
    label = label or scene.name
    ref_params = service.reference_options(subdivisions, dicing_rate, refine, mesh_tolerance)
    done = {}

    def step(text):
        if progress is not None:
            progress.step(f"{label}: {text}")

    under = _under_test(scene, overrides, method, tolerance, engine, engine_options, frame)
    step("the reference mesh (from the cache if there, else rendering it)" if cache is not None and cache.enabled
         else "rendering the reference mesh")
    done["reference"] = service.render("reference", scene, options=ref_params, cache=cache,
                                       renderer=overrides.get("reference", under["reference"]))
    step(f"rendering {under['title']}")
    engine_error = ""
    try:
        done["idm"] = service.render("idm", scene, engine=under["engine"], options=under["options"],
                                     renderer=overrides.get("idm", under["renderer"]))
    except EngineError as exc:               # shown on the page and as a breach, never hidden
        engine_error = str(exc)
        done["idm"] = service.Rendered("idm", under["engine"], under["options"], empty_frame(scene), 0.0)
    if bump:
        step("rendering bump mapping")
        done["bump"] = service.render("bump", scene, renderer=overrides.get("bump"))
    frames = {role: r.frame for role, r in done.items()}

    step("checking the reference against the oracle")
    reference_error = "" if "reference" in overrides else check_reference(scene, frames["reference"])

    step("comparing")
    cmp = compare(frames["idm"], frames["reference"], scene)
    if frame is not None and not frame[1].shadow_given:      # a frame file without shadows: not measured
        for name in SHADOW_METRICS:
            cmp.metrics[name] = math.nan
    bcmp = compare(frames["bump"], frames["reference"], scene) if bump else None
    idm_stats = done["idm"].stats
    ref_stats = done["reference"].stats
    params = {"method": under["engine"], "tolerance": tolerance, **under["params"],
              **{("mesh_tolerance" if k == "tolerance" else k): v for k, v in ref_params.items()},
              # the values the engines used (the defaults filled in): what the report shows
              "tolerance_used": idm_stats.get("tolerance"),
              "subdivisions_used": ref_stats.get("subdivisions_per_object", ref_stats.get("subdivisions")),
              "resolution": list(scene.camera.resolution),
              "interpolation": sorted({o.texture.interpolation for o in scene.objects}),
              "surfaces": [o.surface.name for o in scene.objects]}
    result = SceneResult(label=label, scene=scene, params=params, frames=frames,
                         wall={role: r.wall for role, r in done.items()},
                         comparison=cmp, bump_comparison=bcmp,
                         cached={role: r.cached for role, r in done.items() if role == "reference"},
                         memory={role: r.memory for role, r in done.items() if not r.cached},
                         reference_error=reference_error, engine_error=engine_error,
                         extra_sections=_sections(engine_error, frame))
    if view:
        from .view3d import make_view

        step("drawing the 3D view")
        result.view3d = make_view(result)
    return result
