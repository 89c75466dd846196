"""Every pad, threshold and budget of the IDM path, derived once (see docs/design.md).

The IDM path is float64 throughout; the kernels (``idm.surfaces._kernels``,
``idm.search._kernels_minmax``, ``idm.search._kernels_paper``) and the render
driver read their numbers from here.  numba freezes module globals when it
compiles, so a change here recompiles the kernels (``idm._numba_config`` keeps this
file in the digest of its on-disk cache).

Notation: ``EPS = 2**-52`` is the spacing of float64 at 1 (twice the unit roundoff
``u = 2**-53``); one rounded operation moves a value ``x`` by at most ``u |x|``.
``ell`` is the object's length scale (``Surface.length_scale``: the largest of its
radius, height and extent), the scene's is ``Scene.length_scale``.  "k ulps at
``x``" means ``k EPS |x|``.

Rounding pads
-------------
These widen a bound that is exact in real arithmetic so that it stays a bound in
float64.  Each is a few times the worst-case rounding it covers; a pad that only
saves work (a clipped interval) errs generously, since its only cost is work.

``POINT_ULPS = 4``
    A point's coordinates ``o + t d`` carry at most 2 roundings (a product and a
    sum: ``2 u`` of ``|o| + |t||d|``), and ``atan2``, the lengths (``norm2`` /
    ``norm3``: ``sqrt`` of the sum of squares, within ``2 u`` relative) and the one
    division of ``to_uvh`` (u, v, h) add at most ~2 ulps; 4 ulps (``8 u``) of the
    operands' magnitude covers both.  Used by ``segment_extent`` for the end
    points' u, v and h, with ``2 POINT_ULPS`` for the cone, whose v and h combine
    rho and z in one more product and sum.
``CLIP_PAD_REL = 1e-10`` (4.5e5 ulps at ``ell + |o|``)
    The shell intervals' ends (roots of the offset quadrics, in recentred
    coordinates where ``|o| <~ ell``) carry a relative error of a few dozen ulps of
    ``ell + |o|`` in ``t |d|``, more near tangency where the root's condition
    number grows.  The clip only saves work, so it is widened by ~5e5 ulps: far
    below any feature of a texture (texels are > 1e-6 ell), far above the rounding.
``RATE_PAD_REL = 1e-12`` (4.5e3 ulps)
    The rate intervals (dh/dt, du/dt, dv/dt of a segment) are formed by a few dozen
    operations from the end points, ~50 ulps relative in the worst case; 4.5e3 ulps
    is a margin of ~100 that costs nothing (the rates only order the subdivision).
``PAD_T_REL = 1e-12`` (4.5e3 ulps)
    Every min-max bound of T is padded by ``PAD_T_REL`` times the magnitude of the
    texture and the object (``minmax.prepare``): the Bernstein conversions of a
    bicubic cell (16 products and sums per coefficient) and the height of a point
    (``POINT_ULPS``) round by at most ~40 ulps of that magnitude; 4.5e3 ulps.

(The three relative pads keep the decimal values they were measured with: the
accuracy tables of docs/renderer.md depend on them only through rays that touch the
texture at rounding level, whose answer the rounding decides.)
``T_FLOOR_ULPS = 8``
    minmax's tolerance on t can be no finer than the float spacing of the
    recentred parameter ``s``: 8 ulps of ``max |s|`` over the ray's intervals.
``FAST_TURN_PAD = 2**-40`` (~9.1e-13 turns), ``FAST_RANGE = 2**500``, ``FAST_TINY = 2**-1000``
    minmax splits its segments at points whose (u, v, h) only bound the next
    segments (``point_record_fast``): the angles come from a Taylor polynomial of
    atan on [0, tan 15 deg] (its first omitted term is below 0.268^21 / 21 < 5e-14 rad
    = 8e-15 turns; measured worst case 7.0e-15 turns on 2.1e7 random and edge
    directions); the lengths are ``to_uvh``'s.  The extents add ``FAST_TURN_PAD``, ~100x
    the polynomial's error, to u (twice that to the sphere's v, in half-turns).  Every
    g is still evaluated from ``to_uvh``'s numbers, so the pad moves no answer, only
    (rarely) a segment's fate.  Every length (``norm2`` / ``norm3``) is ``sqrt`` of
    the sum of squares unless that sum is not below ``FAST_RANGE^2`` (a square
    overflowed) or is below ``FAST_TINY`` (subnormal squares): libm's ``hypot`` then.
``AXIS_PLANE_ULPS = 4``
    The paper's case (i), a ray in a plane containing the axis, is taken where the
    sign of ``(o x d)_z = ox dy - oy dx`` is not determined by the arithmetic: the
    difference of two rounded products errs by at most ``2 u (|ox dy| + |oy dx|)``
    = 1 ulp of their sum; 4 ulps of margin.

Thresholds
----------
These are resolutions of a decision, not rounding pads.

``GRAZING_BAND = 1e-3``, ``GRAZING_COS = 1e-3``: **grazing** (the ``GRAZING`` flag
of ``idm.hits``) means that the ray is tangent, or nearly, to a bounding offset
surface of the shell or to the surface where it hits it:

* both methods (``idm.surfaces._kernels.grazes_bound``): the ray's lowest height
  along its line (its closest approach to the inner bound) lies within
  ``GRAZING_BAND (T_max - T_min)`` of ``T_min`` or ``T_max`` (plus ``POINT_ULPS``
  of ``ell + |T|``, so that a shell of zero thickness still has a band of
  rounding); the plane's height is linear along a ray, so it never grazes a bound;
* the render driver (``idm.render``): a hit where ``|cos|`` of the angle between
  the ray and the geometric normal is below ``GRAZING_COS`` (within 0.06 degree of
  tangent).

The harness's classification of rays (``harness.special_cases``) states the same
band independently, from samples.

``AXIS_REL = 1e-12``
    minmax's ``AXIS_PLANE`` flag: the line is within ~1e-12 rad of a plane holding
    the axis (``|(X x d)_z| <= AXIS_REL (|X| + ell) |d|``).  A flag only.
``HALF_TURN_MARGIN = 1e-6``
    A longitude sweep within this many turns of half a turn is taken as a line
    through the axis (both half-turn arcs kept: conservative); the end longitudes
    carry ~1e-16 turns of rounding, so this only costs work for rays within
    ~1e-6 ell of the axis.
``CELL_TOL = 1e-9``
    The paper's final-texel test, in texel units: a point this close to a texel
    edge is on it (belongs to both texels).  ``x = u W - 1/2`` rounds by about
    ``W EPS`` (~1e-12 for W <= 4096), so this is ~1000 ulps of x: rounding cannot
    make one texel look like two.
``TOLERANCE_REL = 1e-9``
    The default accuracy on t, relative to the scene's length scale
    (``idm.default_tolerance``; minmax's ``trace_ray`` uses the object's).

Budgets
-------
``MAX_DEPTH = 60``: levels of the paper's HM/MD recursion (each halves the height
range: 60 halvings take any float64 range below its spacing).
``DEFAULT_MAX_NODES = 8192``: the paper's nodes per ray.  ``MAX_STEPS = 200000``:
minmax's popped segments plus evaluations per ray.  Exceeding one sets
``BUDGET_EXHAUSTED`` and reports a miss.
"""

from __future__ import annotations

EPS = 2.0 ** -52
"""Spacing of float64 at 1."""

# rounding pads (see above)
POINT_ULPS = 4.0
POINT_PAD = POINT_ULPS * EPS            # exact (a power of two)
CLIP_PAD_REL = 1e-10                    # ~4.5e5 ulps
RATE_PAD_REL = 1e-12                    # ~4.5e3 ulps
PAD_T_REL = 1e-12                       # ~4.5e3 ulps
T_FLOOR_ULPS = 8.0
FAST_TURN_PAD = 2.0 ** -40               # ~9.1e-13 turns
FAST_RANGE = 2.0 ** 500                  # squares of smaller coordinates do not overflow
FAST_TINY = 2.0 ** -1000                 # a sum of squares above it is a normal number
AXIS_PLANE_ULPS = 4.0

# thresholds
GRAZING_BAND = 1e-3
GRAZING_COS = 1e-3
AXIS_REL = 1e-12
HALF_TURN_MARGIN = 1e-6
CELL_TOL = 1e-9
TOLERANCE_REL = 1e-9

# budgets
MAX_DEPTH = 60
DEFAULT_MAX_NODES = 1 << 13
MAX_STEPS = 200_000
