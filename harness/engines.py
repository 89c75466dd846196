"""Every engine of the project in one registry (``idm.engine``), and the roles the
harness gives them.

Importing this module imports every package that registers engines: ``idm`` (one
engine per search method, ``minmax`` and ``paper``, and ``bump``),
``reference_mesh`` (``reference_mesh``) and ``harness.brute_force``
(``brute_force``).  Command-line choices, suites, stress cases and special-case
tables take their engine and method names from here.

Roles: a ``run`` or ``gate`` compares the engine under test (role "idm", one of
``method_names()``) and the baseline ("bump") against the reference ("reference").
``RENDERERS`` maps each role to a callable ``(scene, **options) -> Frame``; tests
replace an entry to inject a perturbed frame and prove a gate catches it.
"""

from __future__ import annotations

import idm.search.render  # noqa: F401  (registers "minmax", "paper", "bump")
import reference_mesh  # noqa: F401  (registers "reference_mesh")
from idm.engine import engine_names, get_engine, render
from idm.search import DEFAULT_METHOD

from . import brute_force  # noqa: F401  (registers "brute_force")

REFERENCE = "reference_mesh"
BASELINE = "bump"
ORACLE = "brute_force"


def method_names():
    """The IDM search methods ("minmax", "paper"), in registry order."""
    return engine_names("idm")


def _render_idm(scene, method=DEFAULT_METHOD, tolerance=None):
    return render(method, scene, tolerance=tolerance)


def _render_reference(scene, subdivisions=None, dicing_rate=None, refine=True, tolerance=None):
    """The reference as the harness uses it: hits refined on the exact surface and certified
    (per-pixel ``bound``/``uncertain``, proven shadows) unless ``refine=False``."""
    return render(REFERENCE, scene, subdivisions=subdivisions, dicing_rate=dicing_rate, refine=refine,
                  tolerance=tolerance)


def _render_bump(scene):
    return render(BASELINE, scene)


RENDERERS = {"idm": _render_idm, "reference": _render_reference, "bump": _render_bump}
"""role -> callable(scene, **options) -> Frame."""

ROLE_TITLES = {"idm": "IDM (inverse displacement mapping)", "reference": "Reference (Embree mesh)",
               "bump": "Bump mapping (baseline)"}

__all__ = ["BASELINE", "DEFAULT_METHOD", "ORACLE", "REFERENCE", "RENDERERS", "ROLE_TITLES", "engine_names",
           "get_engine", "method_names", "render"]
