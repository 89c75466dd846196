"""One check of what an engine returns, for engines the harness does not vouch for.

Every ``Hits`` an engine's ``first_hits`` returns and every ``Frame`` the harness is handed
(a render, a cached reference frame, a frame read from a file) is checked here, field by
field, before anything uses it (``docs/engines.md``):

* every field is there, with the dtype kind and the shape of the contract
  (``docs/design.md``, Hits and Frame): (n,) + trailing for Hits, (H, W) + trailing for
  a Frame of the scene's resolution, (H, W, n_lights) for ``shadow``;
* at rays (pixels) that hit: t, position, normal, shading normal, uv and height are finite,
  t >= 0, the object id names an object of the scene, and both normals are of unit length
  to within ``UNIT_ULPS`` units in the last place of the dtype they came in (a float32
  normal, normalised in float32, is held to float32's precision; the same values widened
  to float64 are not: return float32 arrays if you compute in float32);
* at misses: t is inf and the object id -1; everywhere: a finite image.

``check_hits`` and ``check_frame`` return '' or the first problem as one line naming the
field.  ``CheckedEngine`` wraps an outside engine (an entry point or ``MODULE:ATTR``,
``idm.engine``): any exception it raises, and any problem the checks find, becomes an
``EngineError`` naming the engine, the call and the field; ``render_checked`` renders one
through the project's driver and checks the frame too.
"""

from __future__ import annotations

import numpy as np

UNIT_ULPS = 8
"""|1 - |n|| allowed for a unit normal, in units of the dtype's machine epsilon.  Normalising
v / |v| rounds |v| (the sum of three squares and a square root: at most 3 eps) and each
quotient (eps); the check's own norm adds at most 3 eps: 7 eps, rounded up to 8."""

_KINDS = {"hit": "b", "t": "f", "position": "f", "normal": "f", "shading_normal": "f", "uv": "f",
          "height": "f", "object_id": "iu", "flags": "iu", "steps": "iu", "shadow": "b", "image": "f"}
_TRAILING = {"position": (3,), "normal": (3,), "shading_normal": (3,), "uv": (2,), "image": (3,)}
HITS_FIELDS = ("hit", "t", "position", "normal", "shading_normal", "uv", "height", "object_id", "flags", "steps")
FRAME_FIELDS = HITS_FIELDS + ("shadow", "image")
_FINITE_AT_HITS = ("t", "position", "normal", "shading_normal", "uv", "height")


class EngineError(RuntimeError):
    """An engine raised, or returned something that breaks the protocol: one line naming the
    engine and the field (exit 1 from ``run``, a breach in ``gate``)."""


def _where(index, lead):
    """'ray 17' for Hits, 'pixel (x 3, y 4)' for a Frame."""
    if len(lead) == 1:
        return f"ray {int(index[0])}"
    return f"pixel (x {int(index[1])}, y {int(index[0])})"


def check_fields(arrays, lead, n_objects=None, n_lights=None, fields=FRAME_FIELDS):
    """'' if ``arrays`` (field -> array) hold ``fields`` of the contract with leading shape
    ``lead`` ((n,) or (H, W)), else the first problem, naming the field.

    n_objects : the scene's object count (object ids are checked against it), or None
    n_lights : the scene's light count (``shadow``'s last axis), or None (any)
    """
    for name in fields:
        a = arrays.get(name)
        if a is None:
            return f"{name} is missing"
        if not isinstance(a, np.ndarray):
            return f"{name} is a {type(a).__name__}, expected a numpy array"
        if a.dtype.kind not in _KINDS[name]:
            return f"{name} has dtype {a.dtype}, expected {'bool' if _KINDS[name] == 'b' else 'integers' if _KINDS[name] == 'iu' else 'floats'}"
        want = tuple(lead) + _TRAILING.get(name, ())
        if name == "shadow":
            want = tuple(lead) + ((n_lights,) if n_lights is not None else a.shape[len(lead):][:1] or (-1,))
        if a.shape != want:
            return f"{name} has shape {a.shape}, expected {want}"
    h = np.asarray(arrays["hit"], bool)
    with np.errstate(invalid="ignore", over="ignore"):
        if "image" in fields and not np.all(np.isfinite(arrays["image"])):
            return "image holds NaN or inf"
        for name in _FINITE_AT_HITS:
            if name not in fields:
                continue
            a = arrays[name]
            bad = ~np.isfinite(a[h]) if a.ndim == len(lead) else ~np.all(np.isfinite(a[h]), axis=-1)
            if np.any(bad):
                at = np.argwhere(h)[np.flatnonzero(bad)[0]]
                return f"{name} holds NaN or inf at {int(bad.sum())} hit {'rays' if len(lead) == 1 else 'pixels'} " \
                       f"(first at {_where(at, lead)})"
        t = arrays["t"]
        if np.any(t[h] < 0):
            return "t is negative at a hit"
        if np.any(np.isfinite(t[~h])) or np.any(np.isnan(t[~h])):
            return "t is not inf at a miss"
        for name in ("normal", "shading_normal"):
            if name not in fields:
                continue
            n = arrays[name]
            length = np.sqrt(np.sum(np.square(n[h], dtype=n.dtype), axis=-1, dtype=n.dtype))
            off = np.abs(length.astype(np.float64) - 1.0) > UNIT_ULPS * np.finfo(n.dtype).eps
            if np.any(off):
                k = np.flatnonzero(off)[0]
                at = np.argwhere(h)[k]
                return (f"{name} is not of unit length at {int(off.sum())} hit "
                        f"{'rays' if len(lead) == 1 else 'pixels'} (|{name}| = {float(length[k]):.17g} at "
                        f"{_where(at, lead)}; allowed: 1 +- {UNIT_ULPS} eps of {n.dtype})")
        ids = arrays["object_id"]
        limit = np.inf if n_objects is None else n_objects
        if np.any(ids[h] < 0) or np.any(ids[h] >= limit):
            return f"object_id is out of range at a hit (expected 0 .. {limit - 1 if n_objects else 'n - 1'})"
        if np.any(ids[~h] != -1):
            return "object_id is not -1 at a miss"
    return ""


def check_hits(hits, n, scene=None):
    """'' if ``hits`` (a ``Hits`` or anything with its fields) is a valid answer for n rays."""
    arrays = {name: getattr(hits, name, None) for name in HITS_FIELDS}
    return check_fields(arrays, (n,), None if scene is None else len(scene.objects), fields=HITS_FIELDS)


def check_frame(arrays, scene=None):
    """'' if ``arrays`` (Frame field -> array, or a Frame) can be a Frame of ``scene``, else the
    first problem.  Without a scene only the fields' consistency is checked."""
    if not isinstance(arrays, dict):
        arrays = {name: getattr(arrays, name, None) for name in FRAME_FIELDS}
    hit = arrays.get("hit")
    if not isinstance(hit, np.ndarray) or hit.ndim != 2:
        return "hit is not a 2-D array"
    H, W = hit.shape
    if scene is not None and (W, H) != tuple(scene.camera.resolution):
        return f"resolution {W} x {H} is not the scene's {scene.camera.resolution}"
    return check_fields(arrays, (H, W), None if scene is None else len(scene.objects),
                        None if scene is None else len(scene.lights))


def _canonical_hits(hits, n):
    """A ``Hits`` of the contract's dtypes (float64, int64, uint32) from a checked answer."""
    from idm.hits import Hits

    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)       # noqa: E731
    bound = getattr(hits, "bound", None)
    uncertain = getattr(hits, "uncertain", None)
    return Hits(hit=np.ascontiguousarray(hits.hit, dtype=bool), t=f64(hits.t), position=f64(hits.position),
                normal=f64(hits.normal), shading_normal=f64(hits.shading_normal), uv=f64(hits.uv),
                height=f64(hits.height), object_id=np.ascontiguousarray(hits.object_id, dtype=np.int64),
                flags=np.ascontiguousarray(hits.flags, dtype=np.uint32),
                steps=np.ascontiguousarray(hits.steps, dtype=np.int64),
                bound=None if bound is None or np.shape(bound) != (n,) else f64(bound),
                uncertain=None if uncertain is None or np.shape(uncertain) != (n,)
                else np.ascontiguousarray(uncertain, dtype=bool))


class CheckedEngine:
    """An outside engine behind the protocol's checks (see the module docstring).

    Made like any engine, ``CheckedEngine(name, scene, **options)``; the render driver
    (``idm.engine.render_frame``) then sees only checked ``Hits`` and ``Occlusion``.
    """

    def __init__(self, name, scene, **options):
        from idm.engine import EngineLookupError, make_engine

        self.name = name
        self.scene = scene
        self.last_phases = {}
        try:
            self.inner = make_engine(name, scene, **options)
        except EngineLookupError:
            raise
        except Exception as exc:               # outside code: anything it raises is its failure
            raise self._error(f"making it for scene {scene.name!r} (options {options}) raised", exc) from None
        self.label = str(getattr(self.inner, "label", "") or name)
        timings = getattr(self.inner, "prepare_timings", {})
        self.prepare_timings = {str(k): float(v) for k, v in timings.items()
                                if isinstance(v, (int, float)) and not isinstance(v, bool)} \
            if isinstance(timings, dict) else {}

    def _error(self, what, exc=None):
        detail = f" {type(exc).__name__}: {' '.join(str(exc).split())}" if exc is not None else ""
        return EngineError(f"engine {self.name}: {what}{detail}")

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        n = len(origins)
        try:
            hits = self.inner.first_hits(origins.copy(), directions.copy(), np.copy(t_min), np.copy(t_max))
        except Exception as exc:
            raise self._error("first_hits raised", exc) from None
        problem = check_hits(hits, n, self.scene)
        if problem:
            raise self._error(f"first_hits: {problem}")
        phases = getattr(self.inner, "last_phases", {})
        self.last_phases = {str(k): float(v) for k, v in phases.items()} if isinstance(phases, dict) else {}
        return _canonical_hits(hits, n)

    def occluded(self, hits, light):
        from idm.engine import Occlusion

        m = len(hits)
        try:
            occ = self.inner.occluded(hits, light)
        except Exception as exc:
            raise self._error("occluded raised", exc) from None
        blocked = getattr(occ, "blocked", None)
        if not isinstance(blocked, np.ndarray) or blocked.dtype.kind != "b" or blocked.shape != (m,):
            got = (f"dtype {blocked.dtype}, shape {blocked.shape}" if isinstance(blocked, np.ndarray)
                   else type(blocked).__name__)
            raise self._error(f"occluded: blocked is {got}, expected a ({m},) bool array")
        rays, steps = getattr(occ, "rays", m), getattr(occ, "steps", 0)
        for key, value in (("rays", rays), ("steps", steps)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise self._error(f"occluded: {key} is {value!r}, expected a count (an integer >= 0)")
        uncertain = getattr(occ, "uncertain", None)
        if uncertain is not None and (not isinstance(uncertain, np.ndarray) or uncertain.dtype.kind != "b"
                                      or uncertain.shape != (m,)):
            raise self._error(f"occluded: uncertain is not a ({m},) bool array")
        return Occlusion(blocked.copy(), int(rays), int(steps), None if uncertain is None else uncertain.copy())

    def leaving_hits(self, origins, directions, object_id, sense):
        """Rays that start on object ``object_id``'s surface and leave it (the stress suite's
        on-surface cases): the engine's own ``leaving_hits`` where it has one, else its
        ``first_hits`` over t > 0."""
        n = len(origins)
        own = getattr(self.inner, "leaving_hits", None)
        if not callable(own):
            return self.first_hits(origins, directions, np.zeros(n), np.full(n, np.inf))
        try:
            hits = own(origins.copy(), directions.copy(), np.copy(object_id), np.copy(sense))
        except Exception as exc:
            raise self._error("leaving_hits raised", exc) from None
        problem = check_hits(hits, n, self.scene)
        if problem:
            raise self._error(f"leaving_hits: {problem}")
        return _canonical_hits(hits, n)

    def stats(self):
        stats = getattr(self.inner, "stats", None)
        if not callable(stats):
            return {}
        try:
            out = stats()
        except Exception as exc:
            raise self._error("stats raised", exc) from None
        if not isinstance(out, dict) or not all(isinstance(k, str) for k in out):
            raise self._error(f"stats: returned a {type(out).__name__}, expected a dict with str keys")
        reserved = {"engine", "engine_name", "timings", "rays_cast", "primary_rays", "shadow_rays"}
        return {k: v for k, v in out.items() if k not in reserved}


def outside_code_digest(name):
    """A digest of the source of the outside engine ``name``: every .py file of the package its
    factory's module belongs to (or that module's file), so results cached under it are those of
    this code."""
    import hashlib
    import sys
    from pathlib import Path

    from idm.engine import get_engine

    module = sys.modules.get(getattr(get_engine(name), "__module__", ""), None)
    path = Path(getattr(module, "__file__", "") or "")
    files = sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path] if path.is_file() else []
    h = hashlib.sha256(name.encode())
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:20]


def render_checked(name, scene, rays=None, **options):
    """Render ``scene`` with the outside engine ``name`` through the project's driver, every
    answer checked; raises ``EngineError`` (one line) on any misbehaviour."""
    import time

    from idm.engine import render_frame

    start = time.perf_counter()
    engine = CheckedEngine(name, scene, **options)
    try:
        frame = render_frame(engine, start, rays=rays)
    except EngineError:
        raise
    except Exception as exc:                 # the driver's own shading of checked answers cannot fail
        raise engine._error("rendering raised", exc) from None
    problem = check_frame(frame, scene)
    if problem:
        raise engine._error(f"frame: {problem}")
    frame.stats["engine_outside"] = True
    return frame


def render_under_test(scene, engine=None, engine_options=None, method=None, tolerance=None):
    """The frame of the engine under test (role "idm"): the project's own IDM engine
    (``method``, ``tolerance``) when ``engine`` is None or a built-in name, else the outside
    engine ``engine`` with ``engine_options``, checked (``render_checked``)."""
    from idm.engine import is_builtin, render
    from idm.search import DEFAULT_METHOD

    options = dict(engine_options or {})
    if engine is None or is_builtin(engine):
        name = engine or method or DEFAULT_METHOD
        if name in ("minmax", "paper", "bump") and tolerance is not None:
            options.setdefault("tolerance", tolerance)
        return render(name, scene, **options)
    return render_checked(engine, scene, **options)


def empty_frame(scene):
    """A Frame of ``scene`` with no hit (the background everywhere): what a page shows in place
    of an engine that failed (with the failure beside it)."""
    from idm.hits import Frame, Hits

    W, H = scene.camera.resolution
    n = W * H
    image = np.broadcast_to(np.asarray(scene.background, np.float64), (n, 3)).copy()
    return Frame.from_hits(Hits.empty(n), (W, H), np.zeros((n, len(scene.lights)), bool), image,
                           {"engine": "failed", "engine_name": "failed"})


def parse_engine_options(items, what="--engine-option"):
    """``["KEY=VALUE", ...]`` as a dict, each VALUE a TOML scalar (a number, true/false, a quoted
    string; a bare word is taken as a string).  ValueError naming the bad item."""
    import tomllib

    out = {}
    for item in items or ():
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"{what}: expected KEY=VALUE with KEY a Python identifier, got {item!r}")
        text = text.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            if not text or any(c in text for c in "\"'[]{}=#\n"):
                raise ValueError(f"{what}: {key}: expected a TOML scalar (1e-6, 42, true, \"text\"), "
                                 f"got {text!r}") from None
            value = text
        if isinstance(value, (dict, list)):
            raise ValueError(f"{what}: {key}: expected a scalar (number, boolean, string), got {text!r}")
        out[key] = value
    return out


__all__ = ["CheckedEngine", "EngineError", "empty_frame", "outside_code_digest", "FRAME_FIELDS", "HITS_FIELDS", "UNIT_ULPS", "check_fields",
           "check_frame", "check_hits", "parse_engine_options", "render_checked", "render_under_test"]
