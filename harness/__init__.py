"""harness: comparison, metrics, reports, gates, sweeps, figures and the ``idm-harness`` CLI.

``harness.compare(test, ref, scene=None)`` is the comparison of ``docs/design.md`` (Python API, Metrics); the
implementation lives in ``harness/compare.py`` (import its other names with
``from harness.compare import Comparison``).

Nothing heavy is imported here: ``import harness.cli`` (what the ``idm-harness`` script does first)
must not spend half a second importing numpy and numba before the CLI can catch a Ctrl-C
(``harness.interrupts``).  ``compare`` and ``Comparison`` load on first use.
"""


def __getattr__(name):
    if name in ("compare", "Comparison"):
        import importlib

        module = importlib.import_module("harness.compare")   # callable: harness.compare(test, ref)

        return module if name == "compare" else module.Comparison
    raise AttributeError(f"module 'harness' has no attribute {name!r}")


__all__ = ["Comparison", "compare"]
