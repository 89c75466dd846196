"""One protocol for every engine, one registry of engines, and the one render driver.

Every way this project finds hits -- IDM's ``minmax`` and ``paper`` methods, bump
mapping, the reference mesh (``reference_mesh``) and the brute-force oracle
(``harness.brute_force``) -- is an ``Engine``: bound to one scene when it is made
(its per-scene preparation: a min-max pyramid, a tessellated mesh and its BVH, or
nothing), it answers two questions (pbrt's ``Intersect`` / ``IntersectP`` pair):

``first_hits(origins, directions, t_min, t_max) -> Hits``
    The first hit of each world ray, with every ``Hits`` field filled.
``occluded(hits, light) -> Occlusion``
    For hit points (a ``Hits`` of rows that hit), is the open segment toward the
    light blocked?  Each engine handles the self-intersection of rays leaving its
    own surface its own way (IDM: the sense of the crossing; the mesh: a derived
    float32 offset; the oracle: a marching step), which is why this is a method of
    the engine and not of the driver.

``render_frame(engine)`` is the one driver from camera rays to a ``Frame``:
camera rays -> first hits -> shadow rays per light -> shading -> stats with the
same keys for every engine (see ``render_frame``).  ``render(name, scene, ...)``
makes an engine from the registry and renders with it.

The registry maps a name to an engine class.  Packages register their engines when
they are imported: ``idm.search.render`` registers one engine per search method of
``idm.search.METHODS`` and ``bump``; ``reference_mesh`` registers
``reference_mesh``; ``harness.brute_force`` registers ``brute_force``.  Those
built-in packages are imported on the first lookup of a name not yet registered,
so ``render("minmax", scene)`` works with nothing imported first.

Engines from outside the project (``docs/engines.md``), found by ``get_engine``:

* an entry point of the group ``ENTRY_POINT_GROUP`` (``idm_harness.engines``) in any
  installed distribution's metadata (``importlib.metadata``): its name is the engine's;
* ``MODULE:ATTR``, a module importable from ``sys.path`` and an attribute of it.

The object found is an ``Engine`` subclass, or any callable ``(scene, **options)``
returning an object with ``first_hits`` and ``occluded`` (and optionally ``stats``,
``prepare_timings``, ``last_phases``, ``label``).  An engine may declare
``api_version``; the protocol this module drives is ``API_VERSION``, and an engine
declaring another is refused.  Failures to find or load an engine are
``EngineLookupError`` (a ``ValueError``: bad input, exit 2 from the command line).
"""

from __future__ import annotations

import resource
import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from .hits import Frame
from .shading import shade

API_VERSION = 1
"""The version of the engine protocol (``first_hits``, ``occluded``, ``Hits``, ``Occlusion``,
``stats``) described in ``docs/engines.md``.  Incremented on any change an outside engine
would have to follow."""

ENTRY_POINT_GROUP = "idm_harness.engines"
"""The entry-point group of outside engines (``[project.entry-points."idm_harness.engines"]``)."""

_BUILTIN_MODULES = ("idm.search.render", "reference_mesh", "harness.brute_force")
"""The project's packages that register engines when imported (in this order)."""

_REGISTRY = {}
_OUTSIDE = {}          # name -> (factory, origin text) of engines found by entry point or MODULE:ATTR
_builtins_loaded = False


class EngineLookupError(ValueError):
    """An engine name that names nothing, or an outside engine that cannot be loaded (exit 2)."""


def register_engine(cls):
    """Class decorator: register an ``Engine`` subclass under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}: an engine needs a name")
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtins():
    """Import the project's engine packages (once), which registers their engines."""
    global _builtins_loaded
    if not _builtins_loaded:
        import importlib

        for module in _BUILTIN_MODULES:
            importlib.import_module(module)
        _builtins_loaded = True


def engine_names(role=None):
    """Registered engine names (those of one ``role`` if given: "idm", "baseline", "reference", "oracle").

    The project's own engines are always among them (imported on first use); outside engines
    are listed by ``outside_engine_names``."""
    _load_builtins()
    return tuple(n for n, c in _REGISTRY.items() if role is None or getattr(c, "role", "") == role)


def _entry_points():
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def outside_engine_names():
    """Names of the engines installed under the entry-point group ``ENTRY_POINT_GROUP``."""
    return tuple(sorted(_entry_points()))


def is_builtin(name):
    """True when ``name`` is one of the project's own engines (not an entry point or MODULE:ATTR).
    An engine registered already is answered without importing anything (the reference, asking
    about itself, never loads the IDM engine)."""
    if name in _REGISTRY:
        return True
    if name not in _OUTSIDE:
        get_engine(name)                   # the built-ins on first use, else an outside engine (or the error)
    return name in _REGISTRY


def _load_outside(name, target, origin):
    """The engine factory named by ``target`` ("module:attr"), checked to be usable."""
    import importlib

    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise EngineLookupError(f"engine {name!r}: expected MODULE:ATTR, got {target!r}")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:               # outside code: any failure to import is bad input
        raise EngineLookupError(f"engine {name!r} ({origin}): module {module_name!r} cannot be imported "
                                f"({type(exc).__name__}: {exc})") from None
    obj = module
    try:
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise EngineLookupError(f"engine {name!r} ({origin}): module {module_name!r} has no attribute "
                                f"{attr!r}") from None
    if not callable(obj):
        raise EngineLookupError(f"engine {name!r} ({origin}): {target} is a {type(obj).__name__}, expected an "
                                f"Engine class or a callable (scene, **options) -> engine")
    if isinstance(obj, type):
        missing = [m for m in ("first_hits", "occluded") if not callable(getattr(obj, m, None))]
        if missing:
            raise EngineLookupError(f"engine {name!r} ({origin}): {target} has no method "
                                    f"{' and '.join(missing)} (the engine protocol, docs/engines.md)")
    version = getattr(obj, "api_version", API_VERSION)
    if version != API_VERSION:
        raise EngineLookupError(f"engine {name!r} ({origin}): api_version {version!r}, expected {API_VERSION} "
                                f"(this harness's engine protocol, docs/engines.md)")
    return obj


def get_engine(name):
    """The engine class (or factory) for ``name``: a registered engine (the project's own are
    imported on first use), an entry point of ``ENTRY_POINT_GROUP``, or ``MODULE:ATTR``.

    Raises ``EngineLookupError`` (a ValueError) naming the known engines when nothing matches,
    or what went wrong when an outside engine cannot be loaded.
    """
    if not isinstance(name, str) or not name:
        raise EngineLookupError(f"engine: expected a non-empty engine name, got {name!r}")
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in _OUTSIDE:
        return _OUTSIDE[name][0]
    _load_builtins()
    if name in _REGISTRY:
        return _REGISTRY[name]
    eps = _entry_points()
    if name in eps:
        ep = eps[name]
        origin = f"entry point {ENTRY_POINT_GROUP}:{name} of {getattr(ep.dist, 'name', '?')}"
        factory = _load_outside(name, ep.value.replace(" ", ""), origin)
    elif ":" in name:
        factory = _load_outside(name, name, "MODULE:ATTR")
    else:
        known = ", ".join(_REGISTRY)
        extra = f"; installed: {', '.join(sorted(eps))}" if eps else ""
        raise EngineLookupError(f"engine: expected one of {known}{extra}, or MODULE:ATTR, got {name!r}")
    _OUTSIDE[name] = (factory, origin if name in eps else "MODULE:ATTR")
    return factory


def make_engine(name, scene, **options):
    """An engine ``name`` made for ``scene`` (``get_engine(name)(scene, **options)``), with the
    attributes the driver reads filled in where an outside engine has none."""
    engine = get_engine(name)(scene, **options)
    if not is_builtin(name):
        for attr, default in (("scene", scene), ("prepare_timings", {}), ("last_phases", {})):
            if not isinstance(getattr(engine, attr, None), type(default)):
                try:
                    setattr(engine, attr, default)
                except AttributeError:
                    pass
        if not getattr(engine, "name", ""):
            try:
                engine.name = name
            except AttributeError:
                pass
    return engine


@dataclass
class Occlusion:
    """Result of ``Engine.occluded`` for m hit points and one light."""

    blocked: np.ndarray      # (m,) bool: the segment toward the light is blocked
    rays: int                # shadow rays actually cast (an engine may skip empty segments)
    steps: int = 0           # the engine's work counter, summed over the rays
    uncertain: np.ndarray = None   # (m,) bool from a certifying engine: blocked not proven


class Engine:
    """Base class of the engine protocol (see the module docstring).

    Subclasses set ``name`` (registry key), ``role`` and ``label`` (the ``stats``
    "engine" value), do their per-scene preparation in ``__init__`` and record its
    phases in ``prepare_timings`` (seconds), and implement ``first_hits``,
    ``occluded`` and ``stats``.  An engine that splits its first-hit work into
    phases (search, then attributes) reports the later ones in ``last_phases``,
    which the driver subtracts from its "trace" time and reports apart.
    """

    name = ""
    role = ""
    label = ""
    api_version = API_VERSION

    def __init__(self, scene):
        self.scene = scene
        self.prepare_timings = {}
        self.last_phases = {}

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        raise NotImplementedError

    def occluded(self, hits, light):
        raise NotImplementedError

    def stats(self):
        """Engine-specific ``Frame.stats`` entries (parameters, structure sizes)."""
        return {}


def render_frame(engine, start=None, rays=None):
    """Render the engine's scene from its camera: the one render driver.

    Parameters
    ----------
    engine : Engine, already prepared.
    start : perf_counter() value when its preparation began (``timings.total``
        then includes it); default now.
    rays : (origins, directions), (H*W, 3) each, row-major from the top-left pixel: the
        primary rays to trace instead of the camera's pixel centres (an outside
        renderer's own rays, ``harness.frame_files``); default ``scene.camera.rays()``.

    Returns
    -------
    Frame whose ``stats`` hold, for every engine: ``engine`` (its label),
    ``engine_name`` (registry name), ``timings`` (seconds: the engine's preparation
    phases, ``trace`` (primary rays), any phases the engine reports apart (IDM:
    ``attributes``), ``shadow``, ``shade``, ``total``), ``rays_cast`` (primary +
    shadow), ``primary_rays``, ``shadow_rays``, ``rays_per_s`` (rays cast over
    trace + attributes + shadow time), ``steps_mean`` (per primary ray),
    ``shadow_steps_mean``, ``peak_rss_bytes`` (the process's high-water mark), when
    tracemalloc is tracing ``peak_traced_bytes``, and the engine's own ``stats()``.
    """
    scene = engine.scene
    start = time.perf_counter() if start is None else start
    timings = dict(engine.prepare_timings)
    origins, directions = scene.camera.rays() if rays is None else rays
    n = len(origins)
    W, H = scene.camera.resolution
    if origins.shape != (W * H, 3) or directions.shape != (W * H, 3):
        raise ValueError(f"rays: expected ({W * H}, 3) origins and directions, got {origins.shape} and "
                         f"{directions.shape}")

    t0 = time.perf_counter()
    engine.last_phases = {}
    hits = engine.first_hits(origins, directions, np.zeros(n), np.full(n, np.inf))
    elapsed = time.perf_counter() - t0
    phases = dict(engine.last_phases)
    timings["trace"] = elapsed - sum(phases.values())
    timings.update(phases)

    t0 = time.perf_counter()
    shadow = np.zeros((n, len(scene.lights)), bool)
    shadow_uncertain = np.zeros_like(shadow)
    rows = np.flatnonzero(hits.hit)
    shadow_rays = shadow_steps = 0
    if rows.size:
        sub = hits.rows(rows)            # the fields the engine reads, gathered when it reads them
        for k, light in enumerate(scene.lights):
            occ = engine.occluded(sub, light)
            shadow[rows, k] = occ.blocked
            if occ.uncertain is not None:
                shadow_uncertain[rows, k] = occ.uncertain
            shadow_rays += int(occ.rays)
            shadow_steps += int(occ.steps)
    timings["shadow"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    image = shade(scene, hits, directions, shadow)
    timings["shade"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - start

    ray_time = timings["trace"] + sum(phases.values()) + timings["shadow"]
    stats = {
        "engine": getattr(engine, "label", "") or engine.name,
        "engine_name": engine.name,
        "timings": timings,
        "rays_cast": int(n + shadow_rays),
        "primary_rays": int(n),
        "shadow_rays": int(shadow_rays),
        "rays_per_s": (n + shadow_rays) / ray_time if ray_time > 0 else float("inf"),
        "steps_mean": float(np.mean(hits.steps)) if n else 0.0,
        "shadow_steps_mean": shadow_steps / shadow_rays if shadow_rays else 0.0,
        "texture_bytes": int(sum(o.texture.nbytes for o in scene.objects)),
    }
    stats.update(engine.stats() if callable(getattr(engine, "stats", None)) else {})
    stats["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    if tracemalloc.is_tracing():
        stats["peak_traced_bytes"] = tracemalloc.get_traced_memory()[1]
    if np.any(shadow_uncertain):
        stats["uncertain_shadows"] = int(np.count_nonzero(shadow_uncertain))
    if np.any(hits.uncertain):
        stats["uncertain_pixels"] = int(np.count_nonzero(hits.uncertain))
    frame = Frame.from_hits(hits, scene.camera.resolution, shadow, image, stats)
    frame.shadow_uncertain = shadow_uncertain.reshape(frame.shadow.shape)
    return frame


def render(name, scene, **options):
    """Make the engine registered under ``name`` for ``scene`` and render its camera view."""
    start = time.perf_counter()
    return render_frame(make_engine(name, scene, **options), start)


__all__ = ["API_VERSION", "ENTRY_POINT_GROUP", "Engine", "EngineLookupError", "Occlusion", "engine_names",
           "get_engine", "is_builtin", "make_engine", "outside_engine_names", "register_engine", "render",
           "render_frame"]
