"""harness: comparison, metrics, reports, gates, sweeps, figures and the ``idm-harness`` CLI.

``harness.compare(test, ref, scene=None)`` is the comparison of ``docs/design.md`` (Python API, Metrics); the
implementation lives in ``harness/compare.py`` (import its other names with
``from harness.compare import Comparison``).
"""

from .compare import Comparison, compare

__all__ = ["Comparison", "compare"]
