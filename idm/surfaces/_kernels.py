"""Per-surface ray geometry in numba, shared read-only by every search method.

Everything is in the object's local frame (z the axis).  A ray is
``X(t) = o + t d`` with ``d`` *not* normalised (t keeps its world meaning).  The
height coordinate ``h`` of a point is the one of ``Surface.to_uvh`` (``docs/design.md``, Surfaces):

* sphere   h = |X| - R
* cylinder h = rho - R                       (rho = |(x, y)|)
* cone     h = rho cos a - z sin a,  v from z_s = cos a (rho sin a + z cos a)
* plane    h = z

Along any line ``h`` is a convex function of ``t`` (a norm of an affine map plus
a linear term), so ``{t : h(X(t)) <= c}`` -- the inside of the offset surface at
height ``c``, a quadric (a plane for the plane) -- is one interval; the cone's
``z_s`` is convex along a line too.  These facts give every conservative bound
below.

Accuracy: pass an origin recentred near the object (``recentre``) -- the
quadratics are then well conditioned; rays from 1e4 radii away lose nothing.

Surface encoding (``pack_surface``): an integer ``kind`` and a float64 vector
``sp`` of ``SP_SIZE`` entries:

====== ===================================================================
index  meaning
====== ===================================================================
0..6   sphere: R | cylinder: R, z_min, z_max, L | cone: alpha, z_min,
       z_max, L, cos a, sin a, tan a | plane: s_x, s_y
8      local length scale (``Surface.length_scale``)
9..11  centre of a local ball holding the shell; 12 its radius
13, 14 T_min, T_max: height bounds of the shell (inner, outer offset)
====== ===================================================================

Functions (all ``@njit``; scalars in, tuples out):

``to_uvh(kind, sp, x, y, z) -> (u, v, h)``
    exactly the formulas of ``Surface.to_uvh`` (same operations, same rounding); its
    lengths are ``norm2`` / ``norm3`` (``idm.surfaces.norm``): ``sqrt`` of the sum of
    squares, within 2 units of 2^-53 relative, libm's ``hypot`` only where the squares
    could over- or underflow.
``in_domain(kind, u, v)``
``domain_intervals(kind, sp, o, d) -> (a1, b1, a2, b2)``
    the ray's t intervals inside the (u, v) domain (the cone's z_min end cuts a hole).
``height_argmin(kind, sp, o, d)``, ``grazes_bound(kind, sp, o, d)``
    t of the line's lowest height; whether that height grazes a bound of the shell.
``wrap_u(a)``
    a longitude in turns brought to [0, 1) (the contract's u rule).
``sublevel(kind, sp, o, d, c) -> (lo, hi)``
    ray vs the offset surface at height ``c``: t interval where ``h <= c``
    (empty: lo > hi; unbounded ends are +-inf).
``shell_intervals(kind, sp, o, d, t_lo, t_hi, pad, out) -> (n, flags)``
    the ray's t intervals inside the shell ``T_min <= h <= T_max`` and the
    domain (cylinder/cone v range, plane edges), at most 3, sorted, written to
    ``out[k, 0:2]``; conservative (outer parts widened by ``pad``, holes only
    removed where verified); flags: silhouette, grazing, inside-shell, open-end.
``segment_extent(kind, sp, o, d, a, b) -> (h_lo, h_hi, u_lo, u_len, v_lo, v_hi)``
    conservative bounds of the ray on ``[a, b]``: exact height interval (cone:
    the tangent-line bound, exact to second order); (u, v) extent with u as an
    arc ``[u_lo, u_lo + u_len]`` (periodic surfaces: may pass 1 = the seam;
    longitude is monotone along a line, sweeping less than 1/2, unless the line
    meets the axis), v including the sphere's latitude extremum (where the
    linear function ``v_numerator`` vanishes) or the cone's v minimum; padded
    by the rounding of the endpoint evaluations.
``fast_turns(y, x)``, ``point_record_fast(kind, sp, o, d, t)``
    ``atan2(y, x) / 2 pi`` and ``point_record`` without libm (a polynomial and
    ``sqrt``), within ``FAST_TURN_PAD`` / ``POINT_PAD``: for segment bounds only
    (``segment_extent_line`` pads for them); never for g.
``point_record(kind, sp, o, d, t) -> (u, v, h, rho)`` and
``segment_extent_cached(kind, sp, o, d, end_a, end_b)``
    the same from the cached records of the two ends, ``SegmentEnd(t, u, v, h, rho)``
    (one new point per split); ``line_constants(kind, sp, o, d) -> LineConstants`` and
    ``segment_extent_line(kind, sp, o, d, lc, end_a, end_b)`` split it into what depends
    on the line only (lengths, the closest approaches to the centre and the axis, the
    latitude extremum: computed once per ray) and the per-segment rest; same numbers.
``segment_rates(kind, sp, o, d, a, b) -> (dh_lo, dh_hi, du_lo, du_hi, dv_lo, dv_hi)``
    intervals of dh/dt, du/dt, dv/dt on ``[a, b]`` (inf where unbounded).
``range_flags(kind, sp, o, d, a, b, H) -> flags``
    pole / equator / seam / turning-point flags of the ray on ``[a, b]``;
    ``range_flags_line(kind, sp, o, d, lc, end_a, end_b, H)`` the same
    from the line constants and the end records.
``frame(kind, sp, u, v) -> TangentFrame``, ``cross(ax, ay, az, bx, by, bz)``
    the surface's frame at (u, v) -- ``Surface.N``, ``S_u``, ``S_v``, ``N_u``, ``N_v`` -- and the
    cross product of two vectors given as 6 scalars; every engine's normals start from
    these (``idm._kernels_model.blinn``, the reference mesh's rebuild).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from idm import hits as _hits
from idm._numba_config import kernel
from idm.tolerances import (AXIS_REL, FAST_RANGE, FAST_TINY, FAST_TURN_PAD, GRAZING_BAND, HALF_TURN_MARGIN, POINT_PAD,
                             RATE_PAD_REL)

SPHERE, CYLINDER, CONE, PLANE = 0, 1, 2, 3
SURFACE_CODES = {"sphere": SPHERE, "cylinder": CYLINDER, "cone": CONE, "plane": PLANE}
SP_SIZE = 16
SP_SCALE, SP_CENTRE, SP_RADIUS, SP_TMIN, SP_TMAX = 8, 9, 12, 13, 14

TWO_PI = 2.0 * math.pi
POLE = _hits.POLE
EQUATOR = _hits.EQUATOR
SEAM = _hits.SEAM
AXIS_PLANE = _hits.AXIS_PLANE
SILHOUETTE = _hits.SILHOUETTE
GRAZING = _hits.GRAZING
THROUGH_AXIS = _hits.THROUGH_AXIS
INSIDE_SHELL = _hits.INSIDE_SHELL
OPEN_END = _hits.OPEN_END
TURNING_POINT = _hits.TURNING_POINT

INF = np.inf

SegmentEnd = namedtuple("SegmentEnd", "t u v h rho")
SegmentEnd.__doc__ = """One end of a ray segment: its parameter t and the ``point_record`` (u, v, h, rho) there."""
LineConstants = namedtuple("LineConstants", "dl ol oxy dxy A2 B2 cz tc qc ts vs")
LineConstants.__doc__ = """What ``segment_extent_line`` needs of a line alone (``line_constants``)."""
TangentFrame = namedtuple("TangentFrame", "nx ny nz sux suy suz svx svy svz nux nuy nuz nvx nvy nvz")
TangentFrame.__doc__ = """The surface's frame at (u, v) (``frame``): the unit normal N, the tangents S_u,
S_v and the derivatives N_u, N_v of N, local frame."""


def surface_code(surface):
    """Integer kind of an ``idm.surfaces.Surface``."""
    return SURFACE_CODES[surface.name]


def pack_surface(surface, t_min, t_max):
    """(kind, sp) for a surface and the height bounds (T_min, T_max) of its texture."""
    kind = surface_code(surface)
    sp = np.zeros(SP_SIZE)
    if kind == SPHERE:
        sp[0] = surface.radius
    elif kind == CYLINDER:
        sp[0:4] = surface.radius, surface.z_min, surface.z_max, surface.length
    elif kind == CONE:
        a = surface.alpha
        sp[0:7] = a, surface.z_min, surface.z_max, surface.length, math.cos(a), math.sin(a), math.tan(a)
    else:
        sp[0:2] = surface.size
    centre, radius = surface.bounding_ball(t_min, t_max)
    sp[SP_SCALE] = surface.length_scale()
    sp[SP_CENTRE:SP_CENTRE + 3] = centre
    sp[SP_RADIUS] = radius
    sp[SP_TMIN], sp[SP_TMAX] = t_min, t_max
    return kind, sp


# --------------------------------------------------------------------------- points

@kernel(inline="always")
def wrap_u(a):
    """a in turns brought to [0, 1): numpy's ``mod(a, 1.0)`` followed by the u >= 1 -> 0 rule.

    For ``atan2 / 2 pi`` (in [-1/2, 1/2]) this is one addition (``a - floor(a)`` is
    ``a + 1`` there, the same rounding); any other finite value is reduced by floor.
    """
    if a < 0.0 or a >= 1.0:
        a = a - math.floor(a)
    if a >= 1.0:
        a = 0.0
    return a


@kernel
def to_uvh(kind, sp, x, y, z):
    """(u, v, h) of a local point, as ``Surface.to_uvh``."""
    u, v, h, _ = _uvh_rho(kind, sp, x, y, z, False)
    return u, v, h


@kernel(inline="always")
def _uvh_rho(kind, sp, x, y, z, fast):
    """(u, v, h, rho) of a local point (plane: rho 0): the one copy of the inverse map,
    ``Surface.to_uvh``'s operations; with ``fast`` the angles by ``fast_turns`` instead
    of libm's ``atan2`` (bounds only: ``point_record_fast``)."""
    if kind == PLANE:
        return x / sp[0] + 0.5, y / sp[1] + 0.5, z, 0.0
    rho = norm2(x, y)
    u = wrap_u(fast_turns(y, x) if fast else math.atan2(y, x) / TWO_PI)
    if kind == SPHERE:
        v = 2.0 * fast_turns(z, rho) + 0.5 if fast else math.atan2(z, rho) / math.pi + 0.5
        return u, v, norm3(x, y, z) - sp[0], rho
    if kind == CYLINDER:
        return u, (z - sp[1]) / sp[3], rho - sp[0], rho
    ca, sa = sp[4], sp[5]
    h = rho * ca - z * sa
    z_s = ca * (rho * sa + z * ca)
    return u, (z_s - sp[1]) / sp[3], h, rho


@kernel
def height(kind, sp, x, y, z):
    """h of a local point (see module docstring; ``to_uvh``'s h)."""
    if kind == PLANE:
        return z
    if kind == SPHERE:
        return norm3(x, y, z) - sp[0]
    rho = norm2(x, y)
    if kind == CYLINDER:
        return rho - sp[0]
    return rho * sp[4] - z * sp[5]


@kernel(inline="always")
def _fast_norm_ok(s2):
    """May a length be taken as ``sqrt`` of its sum of squares s2?  Not where a square
    overflowed (s2 >= FAST_RANGE^2, inf or NaN) or where s2 < FAST_TINY (subnormal
    squares lose their relative accuracy); a subnormal square beside a sum >= FAST_TINY
    errs by less than 2^-1074, far below the sum's own rounding."""
    return FAST_TINY <= s2 < FAST_RANGE * FAST_RANGE


@kernel(inline="always")
def norm2(x, y):
    """``hypot(x, y)`` within ``POINT_PAD`` relative: ``sqrt`` of the sum of squares (the
    radicand rounds by at most 2 units of 2^-53 relative, the root halves that and adds
    half a unit: 1.5 units, against libm's < 1; ``POINT_PAD`` is 8 units), libm's
    ``hypot`` where ``_fast_norm_ok`` refuses (a subnormal length: within 2^-1073
    absolute).  About twice as fast as ``hypot``."""
    s2 = x * x + y * y
    if _fast_norm_ok(s2):
        return math.sqrt(s2)
    return math.hypot(x, y)


@kernel(inline="always")
def norm3(x, y, z):
    """|(x, y, z)| as ``norm2`` (3 squares: within 2 units of 2^-53 relative; libm where
    refused)."""
    s2 = x * x + y * y + z * z
    if _fast_norm_ok(s2):
        return math.sqrt(s2)
    return math.hypot(math.hypot(x, y), z)


@kernel(inline="always")
def height_pad(sp, x, y, z):
    """A bound of the rounding of ``height`` at (x, y, z), and of the cone's z_s: ``2
    POINT_PAD`` times the magnitudes the length, its products and the sum are formed
    from (the length within ``POINT_PAD`` of it, each further operation half a unit)."""
    return 2.0 * POINT_PAD * (abs(x) + abs(y) + abs(z) + sp[SP_SCALE])


@kernel
def in_domain(kind, u, v):
    """Is (u, v) on the surface (v in [0, 1]; plane: u too)."""
    if kind == SPHERE:
        return True
    if kind == PLANE and not (0.0 <= u <= 1.0):
        return False
    return 0.0 <= v <= 1.0


@kernel
def recentre(sp, ox, oy, oz, dx, dy, dz):
    """(t_c, X(t_c)): the point of the line closest to the shell's ball centre.

    Geometry on ``X(t_c) + s d`` is well conditioned; ``t = t_c + s``.
    """
    dd = dx * dx + dy * dy + dz * dz
    tc = -((ox - sp[9]) * dx + (oy - sp[10]) * dy + (oz - sp[11]) * dz) / dd
    return tc, ox + tc * dx, oy + tc * dy, oz + tc * dz


# --------------------------------------------------------------------------- offset surfaces

@kernel
def _radial_sublevel(r, ox, oy, dx, dy, oz, dz, use_z):
    """t where |X| <= r (use_z) or rho <= r (not use_z), by the closest approach."""
    if not (r >= 0.0):
        return INF, -INF
    a = dx * dx + dy * dy
    if use_z:
        a += dz * dz
    if a == 0.0:
        rr = norm3(ox, oy, oz) if use_z else norm2(ox, oy)
        if rr <= r:
            return -INF, INF
        return INF, -INF
    b = ox * dx + oy * dy
    if use_z:
        b += oz * dz
    t0 = -b / a
    px, py, pz = ox + t0 * dx, oy + t0 * dy, oz + t0 * dz
    rho0 = norm3(px, py, pz) if use_z else norm2(px, py)
    if rho0 > r:
        return INF, -INF
    half = math.sqrt((r - rho0) * (r + rho0) / a)
    return t0 - half, t0 + half


@kernel
def _cone_sublevel(alpha, beta, c, ox, oy, oz, dx, dy, dz):
    """t where alpha rho + beta z <= c (alpha > 0): an interval (a convex function).

    alpha rho <= w = c - beta z  <=>  w >= 0 and Q(t) = alpha^2 rho^2 - w^2 <= 0.
    """
    A = dx * dx + dy * dy
    B = ox * dx + oy * dy
    C = ox * ox + oy * oy
    w0 = c - beta * oz
    w1 = -beta * dz
    a2 = alpha * alpha
    q2 = a2 * A - w1 * w1
    q1 = a2 * B - w0 * w1
    q0 = a2 * C - w0 * w0
    if w1 > 0.0:
        hl_lo, hl_hi = -w0 / w1, INF
    elif w1 < 0.0:
        hl_lo, hl_hi = -INF, -w0 / w1
    elif w0 >= 0.0:
        hl_lo, hl_hi = -INF, INF
    else:
        return INF, -INF
    disc = q1 * q1 - q2 * q0
    if q2 > 0.0:
        if disc < 0.0:
            return INF, -INF
        sq = math.sqrt(disc)
        k = -(q1 + math.copysign(sq, q1))
        if k == 0.0:
            r1 = r2 = 0.0
        else:
            r1, r2 = k / q2, q0 / k
        lo, hi = min(r1, r2), max(r1, r2)
        return max(lo, hl_lo), min(hi, hl_hi)
    if q2 < 0.0:
        if disc <= 0.0:
            return hl_lo, hl_hi
        sq = math.sqrt(disc)
        k = -(q1 + math.copysign(sq, q1))
        r1, r2 = k / q2, q0 / k
        lo, hi = min(r1, r2), max(r1, r2)
        # Q <= 0 on (-inf, lo] and [hi, inf); in exact arithmetic only one of the
        # two pieces meets the half-line w >= 0.  Take the hull (conservative).
        p1_lo, p1_hi = hl_lo, min(lo, hl_hi)
        p2_lo, p2_hi = max(hi, hl_lo), hl_hi
        ok1, ok2 = p1_lo <= p1_hi, p2_lo <= p2_hi
        if ok1 and ok2:
            return p1_lo, p2_hi
        if ok1:
            return p1_lo, p1_hi
        if ok2:
            return p2_lo, p2_hi
        return INF, -INF
    # q2 == 0: 2 q1 t + q0 <= 0
    if q1 > 0.0:
        return hl_lo, min(hl_hi, -q0 / (2.0 * q1))
    if q1 < 0.0:
        return max(hl_lo, -q0 / (2.0 * q1)), hl_hi
    if q0 <= 0.0:
        return hl_lo, hl_hi
    return INF, -INF


@kernel
def _slab(o, d, lo, hi):
    """t where lo <= o + t d <= hi."""
    if d == 0.0:
        if lo <= o <= hi:
            return -INF, INF
        return INF, -INF
    t1, t2 = (lo - o) / d, (hi - o) / d
    return min(t1, t2), max(t1, t2)


@kernel
def sublevel(kind, sp, ox, oy, oz, dx, dy, dz, c):
    """Ray vs the offset surface at height c: the t interval where h(X(t)) <= c."""
    if kind == SPHERE:
        return _radial_sublevel(sp[0] + c, ox, oy, dx, dy, oz, dz, True)
    if kind == CYLINDER:
        return _radial_sublevel(sp[0] + c, ox, oy, dx, dy, oz, dz, False)
    if kind == CONE:
        return _cone_sublevel(sp[4], -sp[5], c, ox, oy, oz, dx, dy, dz)
    # plane: z <= c
    if dz > 0.0:
        return -INF, (c - oz) / dz
    if dz < 0.0:
        return (c - oz) / dz, INF
    if oz <= c:
        return -INF, INF
    return INF, -INF


@kernel
def height_argmin(kind, sp, ox, oy, oz, dx, dy, dz):
    """t of the line's lowest height h (its closest approach to the inner offset
    surfaces), NaN where h is monotone or constant along the line (plane; a line
    parallel to the axis of a cylinder or cone; a cone line steeper than its slope)."""
    if kind == PLANE:
        return np.nan
    if kind == SPHERE:
        return -(ox * dx + oy * dy + oz * dz) / (dx * dx + dy * dy + dz * dz)
    a = dx * dx + dy * dy
    if a == 0.0:
        return np.nan
    b = ox * dx + oy * dy
    if kind == CYLINDER:
        return -b / a
    ca, sa = sp[4], sp[5]
    Aq = a * ca * ca - sa * sa * dz * dz
    if not Aq > 0.0:
        return np.nan
    ex, ey = ox - (b / a) * dx, oy - (b / a) * dy
    e = ex * ex + ey * ey
    s = math.copysign(sa * abs(dz) * math.sqrt(e / (a * Aq)), dz)
    return -b / a + s


@kernel
def grazes_bound(kind, sp, ox, oy, oz, dx, dy, dz):
    """Is the line grazing a bound of the shell: its lowest height within
    ``GRAZING_BAND`` of the shell's thickness of T_min or T_max (``idm.tolerances``)."""
    ts = height_argmin(kind, sp, ox, oy, oz, dx, dy, dz)
    if not (ts == ts):
        return False
    t_lo, t_hi = sp[SP_TMIN], sp[SP_TMAX]
    h = height(kind, sp, ox + ts * dx, oy + ts * dy, oz + ts * dz)
    band = GRAZING_BAND * (t_hi - t_lo) + POINT_PAD * (sp[SP_SCALE] + max(abs(t_lo), abs(t_hi)))
    return abs(h - t_hi) <= band or abs(h - t_lo) <= band


@kernel
def _domain_convex(kind, sp, ox, oy, oz, dx, dy, dz):
    """The convex part of the domain constraint along the ray (plane: the box's
    x/y slabs, cylinder: the z slab, cone: z_s <= z_max); sphere: everything."""
    if kind == CYLINDER:
        return _slab(oz, dz, sp[1], sp[2])
    if kind == CONE:
        ca, sa = sp[4], sp[5]
        # z_s = ca (rho sa + z ca) <= z_max  <=>  (ca sa) rho + ca^2 z <= z_max
        return _cone_sublevel(ca * sa, ca * ca, sp[2], ox, oy, oz, dx, dy, dz)
    if kind == PLANE:
        a1, b1 = _slab(ox, dx, -0.5 * sp[0], 0.5 * sp[0])
        a2, b2 = _slab(oy, dy, -0.5 * sp[1], 0.5 * sp[1])
        return max(a1, a2), min(b1, b2)
    return -INF, INF


@kernel
def domain_intervals(kind, sp, ox, oy, oz, dx, dy, dz):
    """(a1, b1, a2, b2): the at most two t intervals where the ray is inside the surface's
    (u, v) domain (empty as a > b): the convex part (``_domain_convex``) less, for the
    cone, the solid cone ``z_s < z_min`` (``z_s`` is convex along a line, so that is one
    interval, and the rest is at most two)."""
    o1, o2 = _domain_convex(kind, sp, ox, oy, oz, dx, dy, dz)
    if kind != CONE or not (o1 <= o2):
        return o1, o2, INF, -INF
    ca, sa = sp[4], sp[5]
    i1, i2 = _cone_sublevel(ca * sa, ca * ca, sp[1], ox, oy, oz, dx, dy, dz)
    if not (i1 <= i2):
        return o1, o2, INF, -INF
    return o1, min(i1, o2), max(i2, o1), o2


@kernel
def _verified_hole(kind, sp, ox, oy, oz, dx, dy, dz, hole, pad, c, zs):
    """Shrink a hole {f < c} (f = h, or the cone's z_s when zs), the t interval ``hole`` =
    (lo, hi), by pad and keep it only if f < c at both (finite) ends, proven despite the
    rounding of f (``height_pad``): f is convex along the line, so it is then
    below c on the whole hole.  Returns (lo, hi), empty as lo > hi."""
    lo, hi = hole[0] + pad, hole[1] - pad
    if not (lo < hi):
        return INF, -INF
    for t in (lo, hi):
        x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
        if zs:
            f = sp[4] * (norm2(x, y) * sp[5] + z * sp[4])
        else:
            f = height(kind, sp, x, y, z)
        if not (f + height_pad(sp, x, y, z) < c):
            return INF, -INF
    return lo, hi


@kernel
def _subtract(n, out, lo, hi):
    """Remove the open interval (lo, hi) from the n sorted intervals in out[0:n]
    (rows 4..7 of out are scratch).  Returns the new count."""
    if not (lo < hi):
        return n
    m = 0
    for k in range(n):
        a, b = out[k, 0], out[k, 1]
        if hi <= a or lo >= b:
            out[4 + m, 0], out[4 + m, 1] = a, b
            m += 1
            continue
        if a < lo:
            out[4 + m, 0], out[4 + m, 1] = a, lo
            m += 1
        if hi < b:
            out[4 + m, 0], out[4 + m, 1] = hi, b
            m += 1
    for k in range(m):
        out[k, 0], out[k, 1] = out[4 + k, 0], out[4 + k, 1]
    return m


@kernel
def shell_intervals(kind, sp, ox, oy, oz, dx, dy, dz, t_lo, t_hi, pad, out):
    """t intervals of the ray inside the shell and the domain (see module docstring).

    out : (8, 2) float64 array (rows 4..7 scratch).  Returns (n, flags).
    """
    flags = 0
    t_min_b, t_max_b = sp[SP_TMIN], sp[SP_TMAX]
    o_lo, o_hi = sublevel(kind, sp, ox, oy, oz, dx, dy, dz, t_max_b)
    if not (o_lo <= o_hi):
        return 0, flags
    # inner bound (a hole for the quadrics; for the plane: z >= T_min is a half-line)
    i_lo, i_hi = sublevel(kind, sp, ox, oy, oz, dx, dy, dz, t_min_b)
    if kind == PLANE:
        # h >= T_min: complement of {z < T_min}
        if dz > 0.0:
            o_lo = max(o_lo, (t_min_b - oz) / dz)
        elif dz < 0.0:
            o_hi = min(o_hi, (t_min_b - oz) / dz)
        elif oz < t_min_b:
            return 0, flags
    d_lo, d_hi = _domain_convex(kind, sp, ox, oy, oz, dx, dy, dz)
    lo = max(o_lo, d_lo) - pad
    hi = min(o_hi, d_hi) + pad
    if d_lo > o_lo or d_hi < o_hi:
        if max(o_lo, d_lo) <= min(o_hi, d_hi):
            flags |= OPEN_END
    lo = max(lo, t_lo)
    hi = min(hi, t_hi)
    if not (lo <= hi):
        return 0, flags
    out[0, 0], out[0, 1] = lo, hi
    n = 1
    if grazes_bound(kind, sp, ox, oy, oz, dx, dy, dz):
        flags |= GRAZING
    if kind != PLANE:
        if not (i_lo <= i_hi):
            flags |= SILHOUETTE
        else:
            a, b = _verified_hole(kind, sp, ox, oy, oz, dx, dy, dz, (max(i_lo, lo), min(i_hi, hi)),
                                  pad, t_min_b, False)
            n = _subtract(n, out, a, b)
    if kind == CONE and n > 0:
        ca, sa = sp[4], sp[5]
        z_lo, z_hi = _cone_sublevel(ca * sa, ca * ca, sp[1], ox, oy, oz, dx, dy, dz)
        if z_lo <= z_hi:
            if z_hi > out[0, 0] and z_lo < out[n - 1, 1]:
                flags |= OPEN_END
            a, b = _verified_hole(kind, sp, ox, oy, oz, dx, dy, dz, (max(z_lo, out[0, 0]),
                                  min(z_hi, out[n - 1, 1])), pad, sp[1], True)
            n = _subtract(n, out, a, b)
    if n > 0 and t_lo > -INF and out[0, 0] == t_lo:
        # the search starts inside the (padded) shell: flag it if truly inside
        x, y, z = ox + t_lo * dx, oy + t_lo * dy, oz + t_lo * dz
        hh = height(kind, sp, x, y, z)
        if t_min_b <= hh <= t_max_b:
            flags |= INSIDE_SHELL
    return n, flags


# --------------------------------------------------------------------------- segments

@kernel(inline="always")
def _arc(ua, ub, cz):
    """The arc of longitudes swept from ua to ub by a line with (X x d)_z = cz."""
    if cz > 0.0:
        lo, ln = ua, ub - ua
    elif cz < 0.0:
        lo, ln = ub, ua - ub
    else:
        lo, ln = ua, ub - ua
    if ln < 0.0:
        ln += 1.0
    if ln > 0.5 + HALF_TURN_MARGIN:
        # a line sweeps less than half a turn: the rounding reversed a tiny sweep
        lo = ub if lo == ua else ua
        ln = 1.0 - ln
    elif ln > 0.5 - HALF_TURN_MARGIN:
        # (nearly) through the axis: both half-turns are possible
        lo, ln = 0.0, 1.0
    return lo, ln


@kernel(inline="always")
def _convex_min(fa, fb, da, db, a, b):
    """Lower bound of a convex function on [a, b] from its values and one-sided
    derivatives at the ends: the meeting point of the two tangent lines."""
    if da >= 0.0:
        return fa
    if db <= 0.0:
        return fb
    tcross = (fb - fa + da * a - db * b) / (da - db)
    m = fa + da * (tcross - a)
    return min(m, fa, fb)


@kernel(inline="always")
def _rho_rate(x, y, dx, dy, right):
    """d rho / dt at (x, y); at rho = 0 the one-sided value (right: +, left: -)."""
    rho = norm2(x, y)
    if rho > 0.0:
        return (x * dx + y * dy) / rho
    s = norm2(dx, dy)
    return s if right else -s


@kernel
def point_record(kind, sp, ox, oy, oz, dx, dy, dz, t):
    """(u, v, h, rho) of X(t): ``to_uvh`` plus the distance to the axis (plane: 0).

    The search caches these per segment end, so that splitting a segment costs
    one new point."""
    return _uvh_rho(kind, sp, ox + t * dx, oy + t * dy, oz + t * dz, False)


# atan on [0, 2 - sqrt 3] (tan 15 deg): the Taylor series to r^19; the first omitted term
# is below 0.268^21 / 21 < 5e-14 rad (``FAST_TURN_PAD``)
_ATAN_TAYLOR = tuple((-1.0) ** k / (2 * k + 1) for k in range(10))
_TAN15 = 2.0 - math.sqrt(3.0)
_SQRT3 = math.sqrt(3.0)
_PI_6 = math.pi / 6.0
_PI_2 = 0.5 * math.pi
_ANGLE_TINY, _ANGLE_HUGE = 2.0 ** -900, 2.0 ** 1000    # the reductions stay normal and finite


@kernel(inline="always")
def fast_turns(y, x):
    """``atan2(y, x) / (2 pi)`` (turns in [-1/2, 1/2]) to within ``FAST_TURN_PAD`` without
    libm: the ratio of the smaller to the larger magnitude, brought below tan 15 deg by
    atan r = pi / 6 + atan((r sqrt 3 - 1) / (r + sqrt 3)), a Taylor polynomial, and the
    octant's symmetries.  For segment bounds only (padded by ``FAST_TURN_PAD``); every
    g evaluation uses libm's ``atan2`` (``to_uvh``)."""
    ax, ay = abs(x), abs(y)
    mx, mn = max(ax, ay), min(ax, ay)
    if not (_ANGLE_TINY < mx < _ANGLE_HUGE):
        # zeros, subnormals, huge or non-finite values: libm (its conventions and accuracy)
        return math.atan2(y, x) / TWO_PI
    # selects rather than branches (the octant of a ray's points is unpredictable);
    # the reduction's numerator and denominator are selected, so one division serves
    big = mn > _TAN15 * mx
    num = (mn * _SQRT3 - mx) if big else mn
    den = (mn + mx * _SQRT3) if big else mx
    r = num / den
    x1 = r * r
    x2 = x1 * x1
    x4 = x2 * x2
    x8 = x4 * x4
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = _ATAN_TAYLOR
    # Estrin's scheme for sum c_k x1^k (short dependency chains)
    p = ((c0 + c1 * x1) + (c2 + c3 * x1) * x2) + ((c4 + c5 * x1) + (c6 + c7 * x1) * x2) * x4 + (c8 + c9 * x1) * x8
    a = (_PI_6 if big else 0.0) + r * p
    a = (_PI_2 - a) if ay > ax else a
    a = (math.pi - a) if x < 0.0 else a
    a = math.copysign(a, y)
    return a / TWO_PI


@kernel(inline="always")
def point_record_fast(kind, sp, ox, oy, oz, dx, dy, dz, t):
    """``point_record`` for segment bounds only: the angles by ``fast_turns`` (within
    ``FAST_TURN_PAD`` turns; ``segment_extent_line``'s pads cover them), the lengths,
    h and rho ``point_record``'s numbers.  Not for g: its u and v are not ``to_uvh``'s
    bit for bit."""
    return _uvh_rho(kind, sp, ox + t * dx, oy + t * dy, oz + t * dz, True)


@kernel
def line_constants(kind, sp, ox, oy, oz, dx, dy, dz):
    """What ``segment_extent_cached`` needs of the line alone (see ``segment_extent_line``):
    the ``LineConstants`` (|d|, |o|, |o_xy|, |d_xy|, A2, B2, cz, t_c, q_c, t_s, v_s) with t_c the parameter of
    the closest approach to the centre (sphere) or the axis (cylinder) and q_c the
    distance there (sphere) or the height there (cylinder), t_s / v_s the sphere's
    latitude extremum; NaN where a parameter does not exist (never inside a segment)."""
    dl = norm3(dx, dy, dz)
    ol = norm3(ox, oy, oz)
    A2 = dx * dx + dy * dy
    B2 = ox * dx + oy * dy
    oxy = norm2(ox, oy)
    dxy = math.sqrt(A2)
    cz = ox * dy - oy * dx
    tc, qc, ts, vs = np.nan, np.nan, np.nan, np.nan
    if kind == SPHERE:
        AA = A2 + dz * dz
        if AA > 0.0:
            tc = -(B2 + oz * dz) / AA
            qc = ol                      # the origin is the closest approach
            if tc != 0.0:
                qc = norm3(ox + tc * dx, oy + tc * dy, oz + tc * dz)
        C2 = ox * ox + oy * oy
        n0 = dz * C2 - oz * B2
        n1 = dz * B2 - oz * A2
        if n1 != 0.0:
            ts = -n0 / n1
            xs, ys, zs = ox + ts * dx, oy + ts * dy, oz + ts * dz
            vs = 2.0 * fast_turns(zs, norm2(xs, ys)) + 0.5      # as point_record_fast's v
    elif kind == CYLINDER and A2 > 0.0:
        tc = -B2 / A2
        qc = norm2(ox + tc * dx, oy + tc * dy) - sp[0]
    return LineConstants(dl, ol, oxy, dxy, A2, B2, cz, tc, qc, ts, vs)


@kernel
def segment_extent_cached(kind, sp, ox, oy, oz, dx, dy, dz, end_a, end_b):
    """``segment_extent`` from the ``SegmentEnd`` records of both ends."""
    lc = line_constants(kind, sp, ox, oy, oz, dx, dy, dz)
    return segment_extent_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, end_a, end_b)


@kernel(inline="always")
def segment_extent_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, end_a, end_b):
    """``segment_extent_cached`` given ``lc = line_constants(kind, sp, o, d)``; the segment
    is [end_a.t, end_b.t] (``SegmentEnd`` records)."""
    a, ua, va, ha, rho_a = end_a
    b, ub, vb, hb, rho_b = end_b
    if kind == PLANE:
        e = POINT_PAD
        return (min(ha, hb), max(ha, hb), min(ua, ub) - e, abs(ub - ua) + 2 * e,
                min(va, vb) - e, max(va, vb) + e)
    dl, ol, oxy, dxy, A2, B2, cz, tc, qc, ts, vs = lc
    tmax = max(abs(a), abs(b))
    # rounding of the end positions, for the angle paddings (u: of x and y only)
    perr = POINT_PAD * (ol + tmax * dl)
    perr_xy = POINT_PAD * (oxy + tmax * dxy)
    ulo, ulen = _arc(ua, ub, cz)
    rmin_end = min(rho_a, rho_b)
    if A2 == 0.0:
        # parallel to the axis: x and y are the same numbers at every t, so is u
        # (on the axis itself signed zeros may still flip it by 1/2)
        # (the ends' u may come from ``point_record_fast``: within FAST_TURN_PAD of it)
        if ua == ub:
            ulo, ulen = ua - FAST_TURN_PAD, 2.0 * FAST_TURN_PAD
            if ulo < 0.0:
                ulo += 1.0
        else:
            ulo, ulen = 0.0, 1.0
    elif ulen < 1.0:
        du = perr_xy / (TWO_PI * rmin_end) + POINT_PAD + FAST_TURN_PAD if rmin_end > 0.0 else 1.0
        if ulen + 2.0 * du >= 1.0:
            ulo, ulen = 0.0, 1.0
        else:
            ulo = ulo - du
            if ulo < 0.0:
                ulo += 1.0
            ulen = ulen + 2.0 * du
    if kind == SPHERE:
        R = sp[0]
        if a < tc < b:
            rmin = qc
            h_lo = rmin - R
        else:
            h_lo = min(ha, hb)
            rmin = h_lo + R
        h_hi = max(ha, hb)
        v_lo, v_hi = min(va, vb), max(va, vb)
        # latitude extremum: v' = N(t) / (pi rho |X|^2) with N linear in t
        if a < ts < b:
            v_lo, v_hi = min(v_lo, vs), max(v_hi, vs)
        dv = perr / (math.pi * max(rmin, 1e-300)) + POINT_PAD + 2.0 * FAST_TURN_PAD
        h_err = POINT_PAD * (abs(ha) + abs(hb) + 2.0 * R)
        return h_lo - h_err, h_hi + h_err, ulo, ulen, v_lo - dv, v_hi + dv
    if kind == CYLINDER:
        R = sp[0]
        if a < tc < b:
            h_lo = qc
        else:
            h_lo = min(ha, hb)
        h_hi = max(ha, hb)
        h_err = POINT_PAD * (max(rho_a, rho_b) + R)
        dv = POINT_PAD * (abs(va) + abs(vb) + 1.0)
        return h_lo - h_err, h_hi + h_err, ulo, ulen, min(va, vb) - dv, max(va, vb) + dv
    # cone: h = ca rho - sa z and v = (ca (sa rho + ca z) - z_min) / L are convex in t
    ca, sa, L = sp[4], sp[5], sp[3]
    pa = _rho_rate(ox + a * dx, oy + a * dy, dx, dy, True)
    pb = _rho_rate(ox + b * dx, oy + b * dy, dx, dy, False)
    h_lo = _convex_min(ha, hb, ca * pa - sa * dz, ca * pb - sa * dz, a, b)
    v_lo = _convex_min(va, vb, ca * (sa * pa + ca * dz) / L, ca * (sa * pb + ca * dz) / L, a, b)
    za, zb = oz + a * dz, oz + b * dz
    err = 2.0 * POINT_PAD * (max(rho_a, rho_b) + abs(za) + abs(zb))
    return (h_lo - err, max(ha, hb) + err, ulo, ulen, v_lo - err / L - POINT_PAD,
            max(va, vb) + err / L + POINT_PAD)


@kernel
def segment_extent(kind, sp, ox, oy, oz, dx, dy, dz, a, b):
    """Conservative (h_lo, h_hi, u_lo, u_len, v_lo, v_hi) of the ray on [a, b]."""
    ua, va, ha, ra = point_record(kind, sp, ox, oy, oz, dx, dy, dz, a)
    ub, vb, hb, rb = point_record(kind, sp, ox, oy, oz, dx, dy, dz, b)
    return segment_extent_cached(kind, sp, ox, oy, oz, dx, dy, dz, SegmentEnd(a, ua, va, ha, ra),
                                 SegmentEnd(b, ub, vb, hb, rb))


@kernel(inline="always")
def _inv_range(lo, hi):
    """[1/hi, 1/lo] for 0 <= lo <= hi (inf where lo = 0)."""
    return (1.0 / hi if hi > 0.0 else INF), (1.0 / lo if lo > 0.0 else INF)


@kernel(inline="always")
def _mul(a_lo, a_hi, b_lo, b_hi):
    """Interval product; NaN-free (0 * inf -> inf, conservative)."""
    lo = INF
    hi = -INF
    for x in (a_lo, a_hi):
        for y in (b_lo, b_hi):
            if (x == 0.0 and math.isinf(y)) or (y == 0.0 and math.isinf(x)):
                return -INF, INF
            p = x * y
            lo = min(lo, p)
            hi = max(hi, p)
    return lo, hi


@kernel
def segment_rates(kind, sp, ox, oy, oz, dx, dy, dz, a, b):
    """Intervals of dh/dt, du/dt, dv/dt on [a, b]."""
    if kind == PLANE:
        return dz, dz, dx / sp[0], dx / sp[0], dy / sp[1], dy / sp[1]
    xa, ya, za = ox + a * dx, oy + a * dy, oz + a * dz
    xb, yb, zb = ox + b * dx, oy + b * dy, oz + b * dz
    A2 = dx * dx + dy * dy
    B2 = ox * dx + oy * dy
    rho2_a, rho2_b = xa * xa + ya * ya, xb * xb + yb * yb
    t_ax = -B2 / A2 if A2 > 0.0 else a
    if a < t_ax < b:
        xm, ym = ox + t_ax * dx, oy + t_ax * dy
        rho2_min = xm * xm + ym * ym
    else:
        rho2_min = min(rho2_a, rho2_b)
    rho2_max = max(rho2_a, rho2_b)
    cz = ox * dy - oy * dx
    i_lo, i_hi = _inv_range(rho2_min, rho2_max)
    if cz == 0.0:
        du_lo, du_hi = 0.0, 0.0
    else:
        k = cz / TWO_PI
        du_lo, du_hi = _mul(k, k, i_lo, i_hi)
    w = 1.0 + RATE_PAD_REL
    if kind == SPHERE:
        ra = math.sqrt(rho2_a + za * za)
        rb = math.sqrt(rho2_b + zb * zb)
        AA = A2 + dz * dz
        # |X| is convex: its rate grows from a to b (one-sided values at the centre)
        ha = (xa * dx + ya * dy + za * dz) / ra if ra > 0.0 else math.sqrt(AA)
        hb = (xb * dx + yb * dy + zb * dz) / rb if rb > 0.0 else -math.sqrt(AA)
        # v' = N(t) / (pi rho |X|^2)
        C2 = ox * ox + oy * oy
        n0 = dz * C2 - oz * B2
        n1 = dz * B2 - oz * A2
        na, nb = n0 + n1 * a, n0 + n1 * b
        tr = -(B2 + oz * dz) / AA if AA > 0.0 else a
        r2a, r2b = rho2_a + za * za, rho2_b + zb * zb
        if a < tr < b:
            xm, ym, zm = ox + tr * dx, oy + tr * dy, oz + tr * dz
            r2min = xm * xm + ym * ym + zm * zm
        else:
            r2min = min(r2a, r2b)
        r2max = max(r2a, r2b)
        den_lo = math.sqrt(rho2_min) * r2min * math.pi
        den_hi = math.sqrt(rho2_max) * r2max * math.pi
        j_lo, j_hi = _inv_range(den_lo, den_hi)
        n_lo, n_hi = min(na, nb), max(na, nb)
        n_lo -= RATE_PAD_REL * (abs(na) + abs(nb))
        n_hi += RATE_PAD_REL * (abs(na) + abs(nb))
        dv_lo, dv_hi = _mul(n_lo, n_hi, j_lo, j_hi)
        return min(ha, hb) * w - 1e-300, max(ha, hb) * w + 1e-300, du_lo * w, du_hi * w, dv_lo, dv_hi
    pa = _rho_rate(xa, ya, dx, dy, True)      # (cylinder and cone only)
    pb = _rho_rate(xb, yb, dx, dy, False)
    if kind == CYLINDER:
        L = sp[3]
        return pa - abs(pa) * RATE_PAD_REL, pb + abs(pb) * RATE_PAD_REL, du_lo * w, du_hi * w, dz / L, dz / L
    ca, sa, L = sp[4], sp[5], sp[3]
    h_lo, h_hi = ca * pa - sa * dz, ca * pb - sa * dz
    e = RATE_PAD_REL * (abs(pa) + abs(pb) + abs(dz))
    v_lo = ca * (sa * pa + ca * dz) / L
    v_hi = ca * (sa * pb + ca * dz) / L
    return h_lo - e, h_hi + e, du_lo * w, du_hi * w, v_lo - e / L, v_hi + e / L


@kernel
def range_flags(kind, sp, ox, oy, oz, dx, dy, dz, a, b, H):
    """Pole, equator, seam, turning-point and through-axis flags of the ray on [a, b]."""
    if not (a <= b) or kind == PLANE:
        return 0
    ua, va, ha, ra = point_record(kind, sp, ox, oy, oz, dx, dy, dz, a)
    ub, vb, hb, rb = point_record(kind, sp, ox, oy, oz, dx, dy, dz, b)
    lc = line_constants(kind, sp, ox, oy, oz, dx, dy, dz)
    return range_flags_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, SegmentEnd(a, ua, va, ha, ra),
                            SegmentEnd(b, ub, vb, hb, rb), H)


@kernel
def range_flags_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, end_a, end_b, H):
    """``range_flags`` given ``lc = line_constants(...)`` and the ``SegmentEnd`` records of
    both ends (the search has them): the same flags."""
    flags = 0
    a, b = end_a.t, end_b.t
    if not (a <= b) or kind == PLANE:
        return flags
    h_lo, h_hi, ulo, ulen, v_lo, v_hi = segment_extent_line(kind, sp, ox, oy, oz, dx, dy, dz, lc, end_a, end_b)
    if ulo + ulen > 1.0 or ulen >= 1.0:
        flags |= SEAM
    dl, ol, oxy, dxy, A2, B2, cz, tc, qc, ts, vs = lc
    if abs(cz) <= AXIS_REL * (ol + sp[SP_SCALE]) * dl:
        flags |= AXIS_PLANE
        t_ax = -B2 / A2 if A2 > 0.0 else a
        if a <= t_ax <= b:
            flags |= THROUGH_AXIS
    if kind == SPHERE:
        edge = 0.5 / H
        if v_lo <= edge or v_hi >= 1.0 - edge:
            flags |= POLE
        za, zb = oz + a * dz, oz + b * dz
        if (za < 0.0 < zb) or (zb < 0.0 < za):
            flags |= EQUATOR
        if a < ts < b:          # the latitude extremum (NaN where the line has none)
            flags |= TURNING_POINT
    elif kind == CONE:
        ca, sa = sp[4], sp[5]
        pa = _rho_rate(ox + a * dx, oy + a * dy, dx, dy, True)
        pb = _rho_rate(ox + b * dx, oy + b * dy, dx, dy, False)
        if sa * pa + ca * dz < 0.0 < sa * pb + ca * dz:
            flags |= TURNING_POINT
    return flags


# --------------------------------------------------------------------------- frames

@kernel(inline="always")
def frame(kind, sp, u, v):
    """The ``TangentFrame`` at (u, v): N, S_u, S_v, N_u, N_v (``docs/design.md``, Surfaces;
    ``Surface.N``, ``Surface.S_u``, ...), local frame."""
    phi = TWO_PI * u
    cp, sn = math.cos(phi), math.sin(phi)
    if kind == SPHERE:
        R = sp[0]
        th = math.pi * (v - 0.5)
        ct, st = math.cos(th), math.sin(th)
        c = TWO_PI * ct
        nux, nuy, nuz = -c * sn, c * cp, 0.0
        nvx, nvy, nvz = math.pi * (-st * cp), math.pi * (-st * sn), math.pi * ct
        return TangentFrame(ct * cp, ct * sn, st, R * nux, R * nuy, R * nuz, R * nvx, R * nvy, R * nvz,
                            nux, nuy, nuz, nvx, nvy, nvz)
    if kind == CYLINDER:
        R, L = sp[0], sp[3]
        nux, nuy = TWO_PI * -sn, TWO_PI * cp
        return TangentFrame(cp, sn, 0.0, R * nux, R * nuy, 0.0, 0.0, 0.0, L, nux, nuy, 0.0, 0.0, 0.0, 0.0)
    if kind == CONE:
        L, ca, sa, ta = sp[3], sp[4], sp[5], sp[6]
        z = sp[1] + v * L
        c = TWO_PI * z * ta
        cn = TWO_PI * ca
        return TangentFrame(ca * cp, ca * sn, -sa, -c * sn, c * cp, 0.0, L * ta * cp, L * ta * sn, L,
                            -cn * sn, cn * cp, 0.0, 0.0, 0.0, 0.0)
    return TangentFrame(0.0, 0.0, 1.0, sp[0], 0.0, 0.0, 0.0, sp[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@kernel(inline="always")
def cross(ax, ay, az, bx, by, bz):
    """a x b."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
