"""Every engine of the project in one registry (``idm.engine``), and the renderer of each role.

Importing this module imports every package that registers engines: ``idm.search.render`` (one
engine per search method, ``minmax`` and ``paper``, and ``bump``), ``reference_mesh``
(``reference_mesh``) and ``harness.brute_force`` (``brute_force``).  Command-line choices,
suites, stress cases and special-case tables take their engine and method names from here.

``RENDERERS`` maps each role (``harness.roles``) to the callable ``(scene, engine=NAME,
**options) -> Frame`` that ``harness.service.render`` calls for it; tests replace an entry to
inject a perturbed frame and prove a gate catches it.
"""

from __future__ import annotations

import functools
import time

import idm.search.render  # noqa: F401  (registers "minmax", "paper", "bump")
import reference_mesh  # noqa: F401  (registers "reference_mesh")
from idm.engine import engine_names, get_engine, render, render_frame
from idm.search import DEFAULT_METHOD

from . import brute_force  # noqa: F401  (registers "brute_force")
from .roles import BASELINE, ORACLE, REFERENCE, ROLE_ENGINES, ROLE_TITLES


def method_names():
    """The IDM search methods ("minmax", "paper"), in registry order."""
    return engine_names("idm")


def render_engine(scene, engine, **options):
    """Make the engine registered as ``engine`` for ``scene`` and render its camera view (an engine
    that is not one of the project's own through ``harness.engine_check.render_checked``)."""
    from idm.engine import is_builtin

    if not is_builtin(engine):
        from .engine_check import render_checked

        return render_checked(engine, scene, **options)
    start = time.perf_counter()
    return render_frame(get_engine(engine)(scene, **options), start)


RENDERERS = {role: functools.partial(render_engine, engine=name) for role, name in ROLE_ENGINES.items()}
"""role -> callable(scene, engine=NAME, **options) -> Frame (what ``harness.service.render`` calls;
``engine`` defaults to the role's own)."""

__all__ = ["BASELINE", "DEFAULT_METHOD", "ORACLE", "REFERENCE", "RENDERERS", "ROLE_ENGINES", "ROLE_TITLES",
           "engine_names", "get_engine", "method_names", "render", "render_engine"]
