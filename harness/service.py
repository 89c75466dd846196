"""The one way the harness renders: an engine in a role, measured.

``render(role, scene, engine=..., options=...)`` makes the engine that plays ``role``
(``harness.roles``: the engine under test, the reference, the baseline, the oracle) render the
scene's camera view and returns a ``Rendered``: the ``Frame``, the wall-clock time of the render
(and of every repeat), the memory it added, and whether it came from the cache.  ``run``,
``gate``, ``figures``, ``bench``, ``sweep``, ``stress`` and the special-cases page all render
through it, so a frame is made, timed, cached and checked one way.

* **Options** are checked once, here (``check_options``): a role's known options, and for the
  reference its defaults filled in the same way everywhere (``reference_options``).
* **Memory**: ``check_memory(scene, ...)`` is the one budget check of a scene (its per-pixel
  arrays and the reference mesh), made by the commands before any heavy work.
* **Cache**: reference frames are looked up and stored in a ``harness.cache.FrameCache`` under a
  key made of the scene's content, the options and the code version of the engine (a digest of
  every source file it imports, ``harness.code_version``).
* **Warm-up**: ``warm_up=True`` renders a 4 x 4 copy first, so a first call's compile time is
  not counted (``first_call_s`` holds it).
* The engine is called through ``harness.engines.RENDERERS[role]``; a test may replace that entry,
  or hand its own ``renderer`` (a callable ``(scene, **options) -> Frame``, never cached), to stand
  in for an engine and prove that a gate catches a wrong frame.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

from .roles import REFERENCE, ROLE_ENGINES

REFERENCE_OPTIONS = ("subdivisions", "dicing_rate", "refine", "tolerance")


@dataclass
class Rendered:
    """One engine's frame of one scene, and what it cost."""

    role: str
    engine: str
    options: dict
    frame: object
    wall: float                                    # seconds of the (median) render
    memory: dict = field(default_factory=dict)     # harness.memory.measure figures
    cached: bool = False
    times: list = field(default_factory=list)      # seconds of every repeat
    phases: list = field(default_factory=list)     # every repeat's Frame.stats["timings"] (engine phases)
    first_call_s: float | None = None              # the warm-up render (compile included)

    @property
    def stats(self):
        return getattr(self.frame, "stats", None) or {}


def engine_for(role, engine=None):
    """The registry name of the engine that plays ``role`` (``engine`` if given)."""
    if role not in ROLE_ENGINES:
        raise ValueError(f"role: expected one of {', '.join(ROLE_ENGINES)}, got {role!r}")
    return engine or ROLE_ENGINES[role]


def reference_options(subdivisions=None, dicing_rate=None, refine=True, tolerance=None):
    """The reference's options as passed to its engine (and keyed in the cache): hits refined on the
    exact surface and certified unless ``refine=False`` (facet hits); the mesh's knobs only where set."""
    out = {k: v for k, v in (("subdivisions", subdivisions), ("dicing_rate", dicing_rate),
                             ("tolerance", tolerance)) if v is not None}
    out["refine"] = bool(refine)
    return out


def check_options(role, options):
    """The options as a dict, or ValueError naming an option the role's engine does not take."""
    options = dict(options or {})
    if role == "reference":
        unknown = sorted(set(options) - set(REFERENCE_OPTIONS))
        if unknown:
            raise ValueError(f"reference options: expected some of {', '.join(REFERENCE_OPTIONS)}, "
                             f"got {', '.join(unknown)}")
    return options


RUN_OPTIONS = ("tolerance", "subdivisions", "dicing_rate", "mesh_tolerance")
"""The knobs of a comparison: the engine under test's tolerance and the reference mesh's density
(``subdivisions`` k, or a ``dicing_rate`` in pixels, or a ``mesh_tolerance`` in world units)."""


def check_run_options(options, spell=str):
    """The one check of a comparison's knobs (``RUN_OPTIONS``; None: the default), for the command
    line, suites and the Python API alike.  ``spell(key)`` names a key in the error as its user
    wrote it (``--dicing-rate``, ``scenes[2].dicing_rate``).  Raises ValueError; returns the dict."""
    import math

    for key in ("tolerance", "dicing_rate", "mesh_tolerance"):
        v = options.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not (math.isfinite(v) and v > 0)):
            raise ValueError(f"{spell(key)}: expected a positive finite number, got {v!r}")
    k = options.get("subdivisions")
    if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
        raise ValueError(f"{spell('subdivisions')}: expected a positive integer, got {k!r}")
    density = [key for key in ("subdivisions", "dicing_rate", "mesh_tolerance") if options.get(key) is not None]
    if len(density) > 1:
        raise ValueError(f"{spell(density[1])}: expected one of {', '.join(spell(x) for x in density)} "
                         f"(one way to set the reference mesh's density), got {len(density)}")
    return options


def check_memory(scene, subdivisions=None, knob="a smaller --subdivisions"):
    """Raise ``idm.limits.MemoryLimitError`` (exit 2) when a run of ``scene`` would not fit the
    memory budget: its per-pixel arrays, and the reference mesh at ``subdivisions`` (a dicing
    rate's or a tolerance's k is known only after measuring the view; ``reference_mesh.build``
    checks it then, before tessellating)."""
    from idm import limits
    from reference_mesh.meshset import DEFAULT_SUBDIVISIONS, check_mesh_memory

    W, H = scene.camera.resolution
    limits.check(limits.pixel_bytes(W, H), f"{scene.name}: the frames at {W} x {H} pixels",
                 "a smaller --resolution")
    k = DEFAULT_SUBDIVISIONS if subdivisions is None else subdivisions
    check_mesh_memory(scene, [k] * len(scene.objects), knob)


def cache_key(scene, engine, options):
    """The cache key of ``engine``'s frame of ``scene`` with ``options`` (see the module docstring)."""
    from .cache import frame_key
    from .code_version import engine_version

    from . import engines  # noqa: F401

    return frame_key(scene, engine, options, f"{engine} {engine_version(engine)}")


def render(role, scene, *, engine=None, options=None, cache=None, renderer=None, measure_memory=True,
           warm_up=False, repeats=1):
    """Render ``scene`` with the engine that plays ``role``; returns a ``Rendered``.

    engine : registry name (default: the role's, ``harness.roles.ROLE_ENGINES``)
    options : the engine's options (checked by ``check_options``)
    cache : harness.cache.FrameCache used for the reference role (None: no cache)
    renderer : a callable ``(scene, **options) -> Frame`` standing in for the engine (tests)
    measure_memory : measure the memory the render added (``harness.memory.measure``)
    warm_up : render a 4 x 4 copy first (compile time out of the timing), or a scene to warm up on
    repeats : render this many times; ``wall`` is the median, ``times`` every one, the frame the last
    """
    from . import memory

    name = engine_for(role, engine)
    options = check_options(role, options)
    key = None
    if cache is not None and cache.enabled and role == "reference" and renderer is None:
        key = cache_key(scene, name, options)
        t0 = time.perf_counter()
        frame = cache.load(key, scene)
        if frame is not None:
            wall = time.perf_counter() - t0
            return Rendered(role, name, options, frame, wall, cached=True, times=[wall])
    if renderer is None:
        from . import engines

        fn = (lambda sc, **opts: engines.RENDERERS[role](sc, engine=name, **opts))
    else:
        fn = renderer
    first = None
    if warm_up:
        small = warm_up if warm_up is not True else scene.with_resolution(4, 4)
        t0 = time.perf_counter()
        fn(small, **options)
        first = time.perf_counter() - t0
    times, phases, mem, frame = [], [], {}, None
    for i in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        if measure_memory and i == 0:
            frame, mem = memory.measure(lambda: fn(scene, **options))
        else:
            frame = fn(scene, **options)
        times.append(time.perf_counter() - t0)
        phases.append(dict((getattr(frame, "stats", None) or {}).get("timings", {})))
    if key is not None:
        cache.store(key, frame)
    return Rendered(role, name, options, frame, statistics.median(times), memory=mem, times=times,
                    phases=phases, first_call_s=first)


def cast(role, scene, origins, directions, *, engine=None, options=None, t_min=0.0, leaving=None):
    """First hits of the rays ``origins + t directions`` with the engine that plays ``role``, timed.

    t_min : number or (n,) array; leaving : None, or (object_id, sense) arrays of rays that start on
    an object's surface and leave it (the engine's ``leaving_hits``: shadow-ray semantics).
    Returns (Hits, seconds).
    """
    import numpy as np

    from idm.engine import get_engine

    from . import engines  # noqa: F401  (registers the project's engines)

    name = engine_for(role, engine)
    options = check_options(role, options)
    origins = np.ascontiguousarray(origins, np.float64)
    directions = np.ascontiguousarray(directions, np.float64)
    n = len(origins)
    t0 = time.perf_counter()
    from idm.engine import is_builtin

    if is_builtin(name):
        eng = get_engine(name)(scene, **options)
    else:                                    # an outside engine: every answer checked (harness.engine_check)
        from .engine_check import CheckedEngine

        eng = CheckedEngine(name, scene, **options)
    if leaving is not None:
        hits = eng.leaving_hits(origins, directions, *leaving)
    else:
        lo = np.broadcast_to(np.asarray(t_min, np.float64), (n,)).copy()
        hits = eng.first_hits(origins, directions, lo, np.full(n, np.inf))
    return hits, time.perf_counter() - t0


__all__ = ["RUN_OPTIONS", "cast", "check_run_options", "REFERENCE", "REFERENCE_OPTIONS", "Rendered", "cache_key", "check_memory", "check_options",
           "engine_for", "reference_options", "render"]
