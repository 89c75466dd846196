"""``idm-harness sweep``: speed against error, and scaling with texture and image size.

* ``grid`` -- the points of a sweep (engine, knob, value, scene variant);
* ``measure`` -- the truth (brute-force oracle on a pixel sample) and one point's
  time, memory and errors;
* ``run`` -- the points as Dask tasks (a local cluster or ``--scheduler``), with a
  per-point cache and the cluster-wide timing lock;
* ``analysis`` -- the Pareto front, the headline sentence, growth exponents;
* ``report`` -- charts, the HTML page, CSV and JSON.
"""

from .analysis import exponents, growth_exponent, headline, pareto_front
from .grid import grid
from .run import PointCache, run_points

__all__ = ["PointCache", "exponents", "grid", "growth_exponent", "headline", "pareto_front", "run_points"]
