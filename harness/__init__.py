"""harness: comparison, metrics, reports, gates, sweeps, figures and the ``idm-harness`` CLI.

``harness.compare(test, ref, scene=None)`` is the comparison of ``docs/design.md`` (Python API, Metrics); the
implementation lives in ``harness/compare.py`` (import its other names with
``from harness.compare import Comparison``).

Nothing heavy is imported here: ``import harness.cli`` (what the ``idm-harness`` script does first)
must not spend half a second importing numpy and numba before the CLI can catch a Ctrl-C
(``harness.interrupts``).  ``compare`` and ``Comparison`` load on first use.
"""

import importlib
import sys
import types


class _Harness(types.ModuleType):
    """The package, with ``compare`` always the function: Python binds the attribute to the
    submodule when ``harness.compare`` is first imported; the setter keeps the function."""

    @property
    def compare(self):
        return importlib.import_module("harness.compare").compare

    @compare.setter
    def compare(self, value):
        pass

    @property
    def Comparison(self):
        return importlib.import_module("harness.compare").Comparison


sys.modules[__name__].__class__ = _Harness

__all__ = ["Comparison", "compare"]
