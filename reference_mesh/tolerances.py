"""Every error bound and offset of the reference mesh, derived once (``docs/reference-mesh.md``).

Three kinds of numbers live here: the float32 offset that shadow rays need
because Embree works in float32, the chord (tessellation) error bounds of
the mesh against the surface it samples in closed form (sagittas, the bilinear
gap), which the tests assert and the benchmark reports against, and the
certified two-sided bound of every triangle the dicer emits
(``triangle_bounds``, derived below), which the refinement and the dicing to a
tolerance rely on.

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


# --------------------------------------------------------------------------- certified triangle bounds
#
# Two-sided distance of a mesh triangle to the exact displaced surface
# --------------------------------------------------------------------
# A mesh triangle has vertices ``P(x_i)``, ``x_i = (u_i, v_i)``, exact samples of
# the displaced surface ``P = S + T N``; its point of barycentrics ``w`` is
# ``I(w) = sum_i w_i P(x_i)`` and the exact surface point at the same parameters
# is ``P(x)``, ``x = sum_i w_i x_i``.  Inside one texel cell (no crease inside a
# triangle: the grid lines hold every crease, ``tessellate``) P is C^2, and
# Taylor's formula with integral remainder around x gives, per vertex,
# ``P(x_i) = P(x) + DP(x) (x_i - x) + R_i`` with
#
#     |R_i| <= (A du_i^2 + 2 B |du_i dv_i| + C dv_i^2) / 2,
#
# ``A, B, C`` bounds of ``|P_uu|, |P_uv|, |P_vv|`` (Euclidean norms) over the
# triangle.  The linear terms cancel in ``sum_i w_i`` (``sum w_i (x_i - x) = 0``),
# so ``|I(w) - P(x)| <= sum_i w_i |R_i|``.  ``sum_i w_i du_i^2`` is the variance of
# the vertices' u under the weights w, at most ``hu^2 / 4`` for vertices spread
# over ``hu`` in u; likewise ``hv^2 / 4``, and by Cauchy-Schwarz
# ``sum w_i |du_i dv_i| <= hu hv / 4``.  Hence
#
#     |I(w) - P(x)| <= e = (A hu^2 + 2 B hu hv + C hv^2) / 8.
#
# Every point of the triangle is within e of the exact surface (of the point at
# the same parameters) and every exact point of the patch is within e of the
# triangle: the bound is two-sided.  It holds for any triangle inside one cell:
# both diagonal splits and the midpoint4 fans.  World units: times the largest
# |scale| of the object's transform (``M = R diag(s)``), plus the vertices' own
# float64 rounding (``VERTEX_ROUNDING_ULPS`` of the largest coordinate).
#
# Second derivatives of P = S + T N (per surface, phi = 2 pi u):
#
#     P_uu = S_uu + T N_uu + T_uu N + 2 T_u N_u
#     P_uv = S_uv + T N_uv + T_uv N + T_u N_v + T_v N_u
#     P_vv = S_vv + T N_vv + T_vv N + 2 T_v N_v
#
# * sphere (theta = pi (v - 1/2), S = R N): |N_u| = 2 pi cos(theta), |N_v| = pi,
#   N_uu = -(2 pi)^2 cos(theta) (cos phi, sin phi, 0), |N_uv| = 2 pi^2 |sin theta|,
#   N_vv = -pi^2 N, so
#   A <= 4 pi^2 (R + |T|) c + |T_uu| + 4 pi c |T_u|,
#   B <= 2 pi^2 (R + |T|) s + |T_uv| + pi |T_u| + 2 pi c |T_v|,
#   C <= pi^2 (R + |T|) + |T_vv| + 2 pi |T_v|,
#   with c, s the largest |cos theta|, |sin theta| over the triangle's v range.
# * cylinder (N_v = 0, S_uv = S_vv = 0): A <= 4 pi^2 (R + |T|) + |T_uu| + 4 pi |T_u|,
#   B <= |T_uv| + 2 pi |T_v|, C <= |T_vv|.
# * cone (half angle a, S = z (tan a cos phi, tan a sin phi, 1), z = z_min + v L):
#   |S_uu + T N_uu| = 4 pi^2 |z tan a + T cos a|, |N_u| = 2 pi cos a, |S_uv| = 2 pi L tan a,
#   N_v = 0, S_vv = 0: A <= 4 pi^2 (z tan a + |T| cos a) + |T_uu| + 4 pi cos a |T_u|,
#   B <= 2 pi L tan a + |T_uv| + 2 pi cos a |T_v|, C <= |T_vv|, z the largest over the triangle.
# * plane: A = |T_uu|, B = |T_uv|, C = |T_vv|.
#
# Derivative bounds of the reconstruction over one cell (``texture_derivative_bounds``):
# * bilinear: T_u = W ((1 - g) (a10 - a00) + g (a11 - a01)) is linear in g, so
#   |T_u| <= W max(|a10 - a00|, |a11 - a01|) (likewise T_v), T_uv = W H (a11 - a10 - a01 + a00),
#   T_uu = T_vv = 0;
# * midpoint4: linear on each of the four triangles, |T_u| is the largest of the
#   four pieces' slopes, all second derivatives 0 inside a piece (a mesh triangle
#   lies in one piece);
# * bicubic: the Catmull-Rom patch is a tensor Bezier patch with control net
#   c_pq (``idm.reconstruction.cell_bounds``); its derivatives are Bezier patches
#   with control points 3 (c_p,q+1 - c_pq) (T_u / W), 6 (second differences)
#   and 9 (mixed differences), bounded by their largest magnitude (convex hull).

VERTEX_ROUNDING_ULPS = 8.0
"""Float64 rounding of a mesh vertex (surface evaluation, transform) in ulps of its coordinates."""

BOUND_CHUNK = 1 << 16
"""Triangles whose bounds ``triangle_bounds`` computes at once (bounds its temporaries: ~20 MB)."""


def texture_derivative_bounds(texture):
    """Per-cell bounds of |T|, |T_u|, |T_v|, |T_uu|, |T_uv|, |T_vv| of a HeightTexture, and the
    signed ranges of T_u and T_v.

    Returns
    -------
    dict of (H + 1, Wc) float64 arrays, keys ``T, Tu, Tv, Tuu, Tuv, Tvv`` (bounds of the
    magnitudes) and ``Tu_lo, Tu_hi, Tv_lo, Tv_hi`` (T_u and T_v lie in [lo, hi] over the cell:
    the values they take, bilinear and midpoint4, or the derivative patches' control nets,
    bicubic), in the cell layout
    of ``idm.reconstruction.cell_bounds``: row ``r`` is cell ``i = r - 1``; column ``c`` is
    cell ``j = c`` on a periodic texture (``Wc = W``), ``j = c - 1`` on a clamped one
    (``Wc = W + 1``).  Derivatives are with respect to u and v (not texel units).
    """
    from idm.texture.reconstruction import padded_cells

    A = texture.heights
    H, W = A.shape
    P = padded_cells(A, texture.periodic_u, 2)          # P[r, c] = A[r - 2, c - 2]
    lo, hi = texture.cell_bounds()
    interp = texture.interpolation
    if interp in ("bilinear", "midpoint4"):
        c00, c10 = P[1:H + 2, 1:W + 2], P[1:H + 2, 2:W + 3]
        c01, c11 = P[2:H + 3, 1:W + 2], P[2:H + 3, 2:W + 3]
        if interp == "bilinear":
            du = [c10 - c00, c11 - c01]                        # T_u / W along the cell's two rows
            dv = [c01 - c00, c11 - c10]
            fuv = np.abs(c11 - c10 - c01 + c00)
        else:
            m2 = 0.5 * (c00 + c10 + c01 + c11)
            du = [c10 - c00, c11 - c01, m2 - c00 - c01, c10 + c11 - m2]   # per triangle
            dv = [c01 - c00, c11 - c10, m2 - c00 - c10, c01 + c11 - m2]
            fuv = np.zeros_like(c00)
        fu = np.maximum.reduce([np.abs(x) for x in du])
        fv = np.maximum.reduce([np.abs(x) for x in dv])
        su = (np.minimum.reduce(du), np.maximum.reduce(du))
        sv = (np.minimum.reduce(dv), np.maximum.reduce(dv))
        fuu = np.zeros_like(fu)
        fvv = np.zeros_like(fu)
    else:
        s = [[P[a:a + H + 1, b:b + W + 1] for b in range(4)] for a in range(4)]

        def bezier(p):
            return [p[1], p[1] + (p[2] - p[0]) / 6.0, p[2] - (p[3] - p[1]) / 6.0, p[2]]

        rows = [bezier(s[a]) for a in range(4)]                   # along u, per sample row
        net = [[None] * 4 for _ in range(4)]                      # net[p][q]: p along v, q along u
        for q in range(4):
            col = bezier([rows[a][q] for a in range(4)])
            for p in range(4):
                net[p][q] = col[p]

        def absmax(items):
            return np.maximum.reduce([np.abs(x) for x in items])

        du = [3.0 * (net[p][q + 1] - net[p][q]) for p in range(4) for q in range(3)]
        dv = [3.0 * (net[p + 1][q] - net[p][q]) for p in range(3) for q in range(4)]
        fu, fv = absmax(du), absmax(dv)
        su = (np.minimum.reduce(du), np.maximum.reduce(du))   # the derivative patches' nets
        sv = (np.minimum.reduce(dv), np.maximum.reduce(dv))
        fuu = 6.0 * absmax([net[p][q + 2] - 2 * net[p][q + 1] + net[p][q] for p in range(4) for q in range(2)])
        fvv = 6.0 * absmax([net[p + 2][q] - 2 * net[p + 1][q] + net[p][q] for p in range(2) for q in range(4)])
        fuv = 9.0 * absmax([net[p + 1][q + 1] - net[p + 1][q] - net[p][q + 1] + net[p][q]
                            for p in range(3) for q in range(3)])
    out = {"Tu": fu * W, "Tv": fv * H, "Tuu": fuu * W * W, "Tuv": fuv * W * H, "Tvv": fvv * H * H,
           "Tu_lo": su[0] * W, "Tu_hi": su[1] * W, "Tv_lo": sv[0] * H, "Tv_hi": sv[1] * H}
    if texture.periodic_u:
        out = {k: v[:, 1:] for k, v in out.items()}
    out["T"] = np.maximum(np.abs(lo), np.abs(hi))
    return {k: np.ascontiguousarray(v) for k, v in out.items()}


def cell_index(texture, u, v):
    """(row, column) of the cell tables of ``texture_derivative_bounds`` holding (u, v)."""
    H, W = texture.shape
    i = np.clip(np.floor(np.asarray(v) * H - 0.5), -1, H - 1).astype(np.int64)
    j = np.floor(np.asarray(u) * W - 0.5).astype(np.int64)
    j = np.mod(j, W) if texture.periodic_u else np.clip(j, -1, W - 1) + 1
    return i + 1, j


PATCH_BOUND_KEYS = ("T", "Tu", "Tv", "Tuu", "Tuv", "Tvv")
"""The per-cell tables ``patch_second_derivative_bounds`` reads."""


def patch_second_derivative_bounds(surface, tb, v0, v1):
    """(A, B, C): bounds of |P_uu|, |P_uv|, |P_vv| over patches spanning v0..v1 (local units).

    ``tb`` holds the texture bounds of each patch's cell (``texture_derivative_bounds``
    rows picked per patch); the formulas are derived above.
    """
    from idm.surfaces import Cone, Cylinder, Plane, Sphere

    T, Tu, Tv, Tuu, Tuv, Tvv = (tb[k] for k in ("T", "Tu", "Tv", "Tuu", "Tuv", "Tvv"))
    pi2 = np.pi * np.pi
    if isinstance(surface, Sphere):
        th0, th1 = np.pi * (v0 - 0.5), np.pi * (v1 - 0.5)
        c = np.where((th0 <= 0) & (th1 >= 0), 1.0, np.maximum(np.cos(th0), np.cos(th1)))
        s = np.maximum(np.abs(np.sin(th0)), np.abs(np.sin(th1)))
        r = surface.radius + T
        A = 4 * pi2 * r * c + Tuu + 4 * np.pi * c * Tu
        B = 2 * pi2 * r * s + Tuv + np.pi * Tu + 2 * np.pi * c * Tv
        C = pi2 * r + Tvv + 2 * np.pi * Tv
    elif isinstance(surface, Cylinder):
        A = 4 * pi2 * (surface.radius + T) + Tuu + 4 * np.pi * Tu
        B = Tuv + 2 * np.pi * Tv
        C = Tvv
    elif isinstance(surface, Cone):
        ca, ta = np.cos(surface.alpha), np.tan(surface.alpha)
        z = surface.z_min + np.maximum(v0, v1) * surface.length
        A = 4 * pi2 * (z * ta + T * ca) + Tuu + 4 * np.pi * ca * Tu
        B = 2 * np.pi * surface.length * ta + Tuv + 2 * np.pi * ca * Tv
        C = Tvv
    elif isinstance(surface, Plane):
        A, B, C = Tuu, Tuv, Tvv
    else:  # pragma: no cover - the four surfaces of the contract
        raise ValueError(f"surface: no bound for {type(surface).__name__}")
    return A, B, C


def triangle_bounds(obj, uv, faces, vertices, tables=None):
    """Certified two-sided distance (world units) of each mesh triangle to the exact surface.

    Parameters
    ----------
    obj : idm.SceneObject
    uv : (n, 2) float64 vertex parameters (unwrapped at the seam)
    faces : (m, 3) int vertex indices, every triangle inside one texel cell
    vertices : (n, 3) float64 world positions (for the rounding term)
    tables : optional ``texture_derivative_bounds(obj.texture)`` (computed if None)

    Returns
    -------
    (m,) float64
        ``e = (A hu^2 + 2 B hu hv + C hv^2) / 8`` times the transform's largest scale, plus
        the vertices' rounding (see the derivation above).  Computed ``BOUND_CHUNK``
        triangles at a time (every term is per triangle), so the temporaries stay small.
    """
    tables = texture_derivative_bounds(obj.texture) if tables is None else tables
    scale = float(np.max(np.abs(obj.transform.scale)))
    rounding = VERTEX_ROUNDING_ULPS * np.spacing(float(np.max(np.abs(vertices)))) if len(vertices) else 0.0
    out = np.empty(len(faces))
    for start in range(0, len(faces), BOUND_CHUNK):
        sl = slice(start, min(len(faces), start + BOUND_CHUNK))
        f = faces[sl]
        fu = [uv[f[:, c], 0] for c in range(3)]                        # per corner (a reduction
        fv = [uv[f[:, c], 1] for c in range(3)]                        # over rows of 3 is slow)
        u0, u1 = np.minimum.reduce(fu), np.maximum.reduce(fu)
        v0, v1 = np.minimum.reduce(fv), np.maximum.reduce(fv)
        row, col = cell_index(obj.texture, 0.5 * (u0 + u1), 0.5 * (v0 + v1))
        cell = row * tables["T"].shape[1] + col
        tb = {k: tables[k].ravel()[cell] for k in PATCH_BOUND_KEYS}
        A, B, C = patch_second_derivative_bounds(obj.surface, tb, v0, v1)
        hu, hv = u1 - u0, v1 - v0
        out[sl] = (A * hu * hu + 2 * B * hu * hv + C * hv * hv) / 8.0 * scale + rounding
    return out
