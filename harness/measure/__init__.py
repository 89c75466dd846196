"""Measurements that print figures (not tests): they sit above every engine, so they may
use them all.

* ``scenes`` -- the one scene and ray factory shared by the measurements and the tests;
* ``accuracy`` -- an IDM method against the brute-force oracle per surface and
  reconstruction (``python -m harness.measure.accuracy``);
* ``mesh_bench`` -- the reference mesh's convergence and cost
  (``python -m harness.measure.mesh_bench``).
"""
