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
they are imported: ``idm`` registers one engine per search method of
``idm.search.METHODS`` and ``bump``; ``reference_mesh`` registers
``reference_mesh``; ``harness.brute_force`` registers ``brute_force``.
``harness.engines`` imports all of them, so command-line choices, suites, stress
cases and special-case tables all take names from here.
"""

from __future__ import annotations

import resource
import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from .hits import Frame
from .shading import shade

_REGISTRY = {}


def register_engine(cls):
    """Class decorator: register an ``Engine`` subclass under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}: an engine needs a name")
    _REGISTRY[cls.name] = cls
    return cls


def engine_names(role=None):
    """Registered engine names (those of one ``role`` if given: "idm", "baseline", "reference", "oracle")."""
    return tuple(n for n, c in _REGISTRY.items() if role is None or c.role == role)


def get_engine(name):
    """The engine class registered under ``name`` (ValueError naming the choices)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"engine: expected one of {', '.join(_REGISTRY)}, got {name!r}") from None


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


def render_frame(engine, start=None):
    """Render the engine's scene from its camera: the one render driver.

    Parameters
    ----------
    engine : Engine, already prepared.
    start : perf_counter() value when its preparation began (``timings.total``
        then includes it); default now.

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
    origins, directions = scene.camera.rays()
    n = len(origins)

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
        "engine": engine.label,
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
    stats.update(engine.stats())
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
    engine = get_engine(name)(scene, **options)
    return render_frame(engine, start)


__all__ = ["Engine", "Occlusion", "engine_names", "get_engine", "register_engine", "render", "render_frame"]
