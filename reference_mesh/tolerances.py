"""Every error bound and offset of the reference mesh, derived once (``docs/reference-mesh.md``).

Two kinds of numbers live here: the float32 offset that shadow rays need
because Embree works in float32, and the chord (tessellation) error bounds of
the mesh against the surface it samples, which the tests assert and the
benchmark reports against.

float32 at the scene's scale
----------------------------
The mesh is built in float64 world coordinates, recentred on a float64 centre
``c`` (the middle of the bounding box of all vertices) and only then cast to
float32 for Embree.  Let ``E`` be the largest absolute recentred coordinate of
any vertex and ``ulp = np.spacing(np.float32(E))``: every recentred coordinate
of the mesh, and of any point on it, is represented with a spacing of at most
``ulp``.

A shadow ray starts at a hit point ``P`` that lies on the float64 triangle
``T`` (it is rebuilt from barycentrics, so it is on ``T`` to ~1e-16 E).  Embree
sees a perturbed configuration; the distance from the ray origin to the plane
of the triangle Embree tests can be off by at most

1. ``(sqrt(3)/2) ulp``: each vertex of ``T`` rounded to float32 moves by at most
   ``ulp/2`` per coordinate, and the plane near ``P`` (a convex combination of
   the vertices) moves by no more than the vertices do;
2. ``(sqrt(3)/2) ulp``: the ray origin rounded to float32;
3. ``(sqrt(3)/2) ulp``: Embree forms ``v_i - o`` in float32, with rounding of at
   most ``ulp/2`` per coordinate; the products that follow add a relative
   ``~3 eps32`` of ``|v_i - o|``, i.e. of the triangle's size, which is far
   below ``ulp`` of the scene for any mesh worth tracing.

That is ``(3 sqrt(3)/2) ulp ~= 2.6 ulp`` in all.  The shadow-ray origin is moved
``SHADOW_OFFSET_ULPS = 4`` ulps off the facet, along the facet normal, to the
side of the light: more than the budget, so the ray can never start behind its
own triangle and re-hit it, and still ~1e-7 of the scene, far below any
feature the mesh resolves.  The offset is along the facet normal rather than
along the light direction because an offset ``delta`` along ``l`` puts the
origin only ``delta |n . l|`` off the plane, which vanishes at grazing light.
A point light's segment is shortened by the same offset at the light's end
(the segment is open at both ends, ``docs/design.md``, Shadows).

Chord error of the mesh
-----------------------
The vertices are exact samples of P(u, v); inside a triangle the mesh is the
planar interpolant of its three vertices.

* Triangle inscribed in a sphere of radius r (about the origin).  For a point
  ``p`` of the triangle's plane, ``r^2 - |p|^2 = rho^2 - |p - o'|^2`` where
  ``o'`` is the triangle's circumcentre and ``rho`` its circumradius.  Over the
  triangle this is largest at the point nearest ``o'``: ``o'`` itself for a
  non-obtuse triangle (``e = rho^2``), the midpoint of the longest edge ``L``
  for an obtuse one (``e = (L/2)^2``).  The largest radial error is then exactly
  ``r - sqrt(r^2 - e)``.  For the two right triangles of a lat-long cell that
  straddles the equator this is the circle sagitta ``r (1 - cos(delta/2))``,
  ``delta`` the angle the cell's diagonal subtends.
* A circle of radius r cut by a chord of angle ``dphi``: sagitta
  ``r (1 - cos(dphi / 2))``.  This is the whole error of a mesh of a surface of
  revolution whose radius is linear in z between grid lines (a cylinder with T
  linear in v, a cone with constant T): every grid cell is a planar isosceles
  trapezoid.
* A bilinear height ``T = c s t`` over a grid cell of sides ``hu x hv`` (in u, v)
  against its planar triangles: the linear interpolant on either triangle of
  either diagonal differs from ``c s t`` by ``|c| t (hu - s)`` (or the mirror
  image), at most ``|c| hu hv / 4``, at the middle of the diagonal.  On a plane
  this is the whole (vertical) error: the hyperbolic paraboloid's gap.

All three are O(h^2) in the grid spacing h: halving h (doubling
``subdivisions``) divides the error by 4.
"""

from __future__ import annotations

import math

import numpy as np

SHADOW_OFFSET_ULPS = 4.0
"""Shadow-ray offset in float32 ulps at the mesh's recentred extent (budget: 2.6, see above)."""


def float32_ulp(extent):
    """Spacing of float32 numbers at ``extent`` (float), the resolution of Embree's coordinates."""
    # float32 has a 24-bit significand: the spacing at |x| in [2^(e-1), 2^e) is 2^(e-24).  Computed
    # in float64 so it holds at any scale: Embree sees the mesh scaled by a power of two to an
    # extent near 1 (``embree.EmbreeTracer.unit``), where float32 is normal, and the relative
    # rounding is the same at every scale.
    x = abs(float(extent))
    if x == 0.0:
        return float(np.finfo(np.float32).smallest_subnormal)
    return math.ldexp(1.0, math.frexp(x)[1] - 24)


def shadow_offset(extent):
    """Distance a shadow ray's origin is moved off its facet, for a recentred extent (world units)."""
    return SHADOW_OFFSET_ULPS * float32_ulp(extent)


def inscribed_triangle_depth(r, a, b, c):
    """Largest radial error of planar triangles inscribed in a sphere of radius r about the origin.

    Parameters
    ----------
    r : float
        Sphere radius.
    a, b, c : (n, 3) float
        Triangle vertices, on the sphere.

    Returns
    -------
    (n,) float
        ``r - min |p|`` over each triangle (0 for degenerate triangles).
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    la2 = np.sum((b - c) ** 2, axis=-1)
    lb2 = np.sum((c - a) ** 2, axis=-1)
    lc2 = np.sum((a - b) ** 2, axis=-1)
    area2 = np.sum(np.cross(b - a, c - a) ** 2, axis=-1)          # (2 * area)^2
    longest2 = np.maximum(np.maximum(la2, lb2), lc2)
    obtuse = 2 * longest2 > la2 + lb2 + lc2                         # L^2 > sum of the other two
    with np.errstate(divide="ignore", invalid="ignore"):
        rho2 = la2 * lb2 * lc2 / (4.0 * area2)                      # circumradius^2 = (abc / 4A)^2
    e = np.where(obtuse | ~(area2 > 0), 0.25 * longest2, rho2)
    e = np.where(area2 > 0, np.minimum(e, r * r), 0.0)
    return r - np.sqrt(r * r - e)


def sphere_grid_depth_bound(r, u_lines, v_lines):
    """Largest radial error of a lat-long grid mesh of a sphere of radius r, either diagonal split.

    Parameters
    ----------
    r : float
        Radius of the (constant-height) displaced sphere.
    u_lines, v_lines : (nu,), (nv,) float
        Grid lines in u and v (``phi = 2 pi u``, ``theta = pi (v - 1/2)``).

    Returns
    -------
    float
        The maximum over all cells and both triangulations of ``inscribed_triangle_depth``.
    """
    phi = 2 * np.pi * np.asarray(u_lines, dtype=np.float64)
    th = np.pi * (np.asarray(v_lines, dtype=np.float64) - 0.5)
    # every cell of one latitude band is congruent: use the widest u step
    dphi = float(np.max(np.diff(phi)))
    ph = np.array([0.0, dphi])

    def point(p, t):
        return r * np.stack([np.cos(t) * np.cos(p), np.cos(t) * np.sin(p), np.sin(t)], axis=-1)

    t0, t1 = th[:-1], th[1:]
    p00, p10 = point(ph[0], t0), point(ph[1], t0)
    p01, p11 = point(ph[0], t1), point(ph[1], t1)
    depth = np.concatenate([inscribed_triangle_depth(r, p00, p10, p11),
                            inscribed_triangle_depth(r, p00, p11, p01),
                            inscribed_triangle_depth(r, p00, p10, p01),
                            inscribed_triangle_depth(r, p10, p11, p01)])
    return float(np.max(depth))


def circle_sagitta(r, dphi):
    """Sagitta ``r (1 - cos(dphi / 2))`` of a chord of angle ``dphi`` on a circle of radius r."""
    return r * (1.0 - np.cos(0.5 * np.asarray(dphi, dtype=np.float64)))


def bilinear_triangle_gap(twist, hu, hv):
    """Largest gap ``|twist| hu hv / 4`` between ``T = twist u v`` and its planar triangles on a
    grid cell of sides ``hu x hv`` (in u, v), in units of T."""
    return 0.25 * abs(float(twist)) * float(hu) * float(hv)
