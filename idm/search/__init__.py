"""The IDM engine under test: its texture-space search methods and the driver that uses them.

``idm.search.render`` is the engine's front (``idm.intersect``, ``idm.render``, the
``minmax``/``paper``/``bump`` engines of the registry); ``idm.search._kernels_render`` its own
hit-attribute kernels.  This module is the method registry: the front looks a method up by name in
``METHODS`` and drive it object by object, in each object's **local frame**.  A
method is a module (imported lazily) that provides exactly two functions:

``prepare(obj) -> prepared``
    Per-object precomputation (e.g. a min-max pyramid over the texture's cells).
    ``obj`` is an ``idm.SceneObject``.  ``prepared`` is opaque to the caller; it
    is reused for every ray batch of one render (primary and shadow rays) and must
    expose ``nbytes`` (int): the extra memory it holds, for the benchmark.

``trace(obj, prepared, o_local, d_local, t_min, t_max, tolerance, threads, sense, any_hit=False)
        -> (t, u, v, flags, steps)``
    First root of ``g(t) = h(X(t)) - T(u(X(t)), v(X(t)))`` on the ray
    ``X(t) = o_local + t d_local`` with ``t_min < t < t_max``.

    o_local, d_local : (n, 3) float64, C-contiguous.  ``d_local`` is the world unit
        direction mapped by the inverse linear part (NOT renormalised), so ``t``
        keeps its world meaning.
    t_min, t_max : (n,) float64 (t_max may be inf).
    tolerance : float, the target accuracy on ``t`` (world units).
    threads : int or None (None: numba's current setting).  Results must not
        depend on it.
    sense : (n,) int8.  0: any sign change of g counts (primary rays).
        +1: only a crossing from g > 0 to g < 0 counts (the ray enters the solid
        from outside); -1: only g < 0 to g > 0.  Shadow rays start *on* the surface
        they leave: ``idm/search/render.py`` passes the sense opposite to the leaving one
        (from the geometric normal), so the originating root is excluded without
        any epsilon.  Other objects get 0.

    any_hit : bool.  True (shadow rays): only whether a root exists is asked; a
        method may then stop at the first proven root without locating it, and
        return for such a ray any finite t in (t_min, t_max) and unspecified u, v,
        flags (the ``paper`` method ignores it; ``minmax`` stops at the bracket and
        returns only the shell's flags, on every ray).

    Returns t (n,) float64 (inf on a miss), u, v (n,) float64 (NaN on a miss),
    flags (n,) uint32 (bits of ``idm.hits``; set on misses too), steps (n,) int64.

Optional, for ``idm-harness trace``: ``trace_ray(obj, o_local, d_local, t_min=0.0,
t_max=inf, sense=0, prepared=None, max_events=20000) -> dict`` with ``t, u, v, flags,
steps``, ``events`` (a list of dicts; minmax events carry a ready ``text``) and
``truncated``.

Shared numba building blocks (read-only for every method; keep them stable):

* ``idm.surfaces._kernels`` -- per-surface math in numba: surface kind codes and the
  packed parameter vector (``surface_code``, ``pack_surface``), ``to_uvh``,
  ray vs offset surface ``{h(X) = c}`` (quadrics; planes for the plane), the ray's
  shell/domain intervals, exact conservative (u, v) extents and height ranges of
  a ray segment, and rates du/dt, dv/dt, dh/dt.
* ``idm.texture._kernels`` -- numba versions of ``idm.texture.reconstruction``
  (value and partials for bilinear / midpoint4 / bicubic), tested against it.
* ``idm._numba_config`` -- the numba flags (``JIT``, ``JIT_PARALLEL``).
"""

from __future__ import annotations

import importlib

METHODS = {
    "minmax": "idm.search.minmax",
    "paper": "idm.search.paper",
}
"""name -> module path of a method (see the module docstring for the interface)."""

DEFAULT_METHOD = "minmax"


def get_method(name):
    """The method module registered under ``name`` (ValueError naming the choices)."""
    try:
        path = METHODS[name]
    except KeyError:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {name!r}") from None
    return importlib.import_module(path)


__all__ = ["DEFAULT_METHOD", "METHODS", "get_method"]
