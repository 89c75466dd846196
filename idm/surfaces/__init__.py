"""The four base quadrics of the surface contract (``docs/design.md``, Surfaces).

Everything is in the object's local frame, z the axis; ``u, v`` in [0, 1],
phi = 2 pi u.  Each surface gives the base point S, unit normal N and their
partial derivatives, the displaced point P = S + T N with its geometric normal,
the Blinn shading normal, and the inverse map from a local point to (u, v, h):
the point ``S(u, v) + h N(u, v)`` is the given point.  All functions are
vectorised; points are (..., 3) arrays.
"""

from __future__ import annotations

import math

import numpy as np

from idm.tolerances import FAST_RANGE, FAST_TINY


def _stack(x, y, z):
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1)


def norm(*xs):
    """|(x, y)| or |(x, y, z)| elementwise, as the kernels' ``norm2`` / ``norm3``
    (``idm.surfaces._kernels``) bit for bit: ``sqrt`` of the sum of squares summed left
    to right, ``hypot`` (nested for three) where that sum is below ``FAST_TINY`` or not
    below ``FAST_RANGE^2`` (subnormal or overflowed squares).  Within 2 units of 2^-53
    relative of the exact length."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        s2 = xs[0] * xs[0]
        for x in xs[1:]:
            s2 = s2 + x * x
        root = np.sqrt(s2)
        ok = (s2 >= FAST_TINY) & (s2 < FAST_RANGE * FAST_RANGE)
        if np.all(ok):
            return root
        slow = np.hypot(xs[0], xs[1])
        if len(xs) == 3:
            slow = np.hypot(slow, xs[2])
        return np.where(ok, root, slow)


def _normalize(n):
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return n / length



def _length(x):
    """|x| along the last axis (keepdims), also where the squares over- or underflow float64
    (surfaces of size 1e99 or 1e-100): there it is max|x_i| |x / max|x_i||, the same length."""
    with np.errstate(over="ignore", under="ignore"):
        length = np.linalg.norm(x, axis=-1, keepdims=True)
    finite = np.all(np.isfinite(x), axis=-1, keepdims=True)
    peak = np.max(np.abs(x), axis=-1, keepdims=True)
    redo = finite & (~np.isfinite(length) | ((length == 0) & (peak > 0)))
    if np.any(redo):
        scale = np.where(redo, peak, 1.0)
        with np.errstate(over="ignore"):
            length = np.where(redo, scale * np.linalg.norm(x / scale, axis=-1, keepdims=True), length)
    return length


class Surface:
    """Base class; subclasses define the parametrisation."""

    name: str = ""
    periodic_u: bool = True

    # --- parametrisation -------------------------------------------------
    def S(self, u, v):
        raise NotImplementedError

    def N(self, u, v):
        raise NotImplementedError

    def S_u(self, u, v):
        raise NotImplementedError

    def S_v(self, u, v):
        raise NotImplementedError

    def N_u(self, u, v):
        raise NotImplementedError

    def N_v(self, u, v):
        raise NotImplementedError

    def to_uvh(self, x):
        """(u, v, h) of local points x (..., 3); u in [0, 1) on periodic surfaces.

        v may fall outside [0, 1] (beyond the open ends of cylinder and cone, off
        the plane's edges): use ``in_domain``.
        """
        raise NotImplementedError

    def in_domain(self, u, v):
        v = np.asarray(v)
        return (v >= 0.0) & (v <= 1.0)

    # --- derived quantities ---------------------------------------------
    def displaced(self, u, v, T):
        """P = S + T N."""
        return self.S(u, v) + np.asarray(T)[..., None] * self.N(u, v)

    def geometric_normal(self, u, v, T, T_u, T_v):
        """normalize(P_u x P_v) of the displaced surface, oriented to the side of N.

        At degenerate points (the sphere's poles) the cross product is evaluated
        at the point itself, where S_u = 0 but T_u N x P_v generally is not; where
        the product vanishes entirely (a flat pole) the limit is N itself.
        """
        T = np.asarray(T)[..., None]
        N = self.N(u, v)
        Pu = self.S_u(u, v) + np.asarray(T_u)[..., None] * N + T * self.N_u(u, v)
        Pv = self.S_v(u, v) + np.asarray(T_v)[..., None] * N + T * self.N_v(u, v)
        n = np.cross(Pu, Pv)
        length = _length(n)
        ok = (length > 0) & np.isfinite(length)
        n = np.where(ok, n / np.where(ok, length, 1.0), N)
        flip = np.sum(n * N, axis=-1, keepdims=True) < 0
        return np.where(flip, -n, n)

    def blinn_normal(self, u, v, T_u, T_v):
        """Blinn's perturbed normal n' = n + (T_u (n x S_v) - T_v (n x S_u)) / |n|, n = S_u x S_v.

        Written as |n| N + T_u (N x S_v) - T_v (N x S_u) with N = n / |n| (every
        surface here has S_u x S_v along +N), which is the same vector where
        |n| > 0 and its limit at the poles.
        """
        N = self.N(u, v)
        Su, Sv = self.S_u(u, v), self.S_v(u, v)
        nlen = _length(np.cross(Su, Sv))
        n = (nlen * N + np.asarray(T_u)[..., None] * np.cross(N, Sv)
             - np.asarray(T_v)[..., None] * np.cross(N, Su))
        length = _length(n)
        ok = (length > 0) & np.isfinite(length)
        return np.where(ok, n / np.where(ok, length, 1.0), N)

    def texel_lengths(self, u, v, shape):
        """Local length of one texel along u and along v at (u, v) on the base surface."""
        H, W = shape
        return (np.linalg.norm(self.S_u(u, v), axis=-1) / W,
                np.linalg.norm(self.S_v(u, v), axis=-1) / H)

    def validate(self, t_min):
        """Raise ValueError(key, message) if the displaced surface can fold through the axis."""

    def bounding_ball(self, t_min, t_max):
        """(centre (3,), radius) of a local ball that contains the whole displaced shell."""
        raise NotImplementedError

    def length_scale(self):
        """A characteristic size of the object (local units), for tolerances."""
        raise NotImplementedError

    def params(self):
        raise NotImplementedError


class Sphere(Surface):
    name = "sphere"
    periodic_u = True

    def __init__(self, radius):
        self.radius = float(radius)

    def params(self):
        return {"radius": self.radius}

    @staticmethod
    def _angles(u, v):
        return 2 * np.pi * np.asarray(u, dtype=np.float64), np.pi * (np.asarray(v, dtype=np.float64) - 0.5)

    def N(self, u, v):
        phi, th = self._angles(u, v)
        return _stack(np.cos(th) * np.cos(phi), np.cos(th) * np.sin(phi), np.sin(th))

    def S(self, u, v):
        return self.radius * self.N(u, v)

    def N_u(self, u, v):
        phi, th = self._angles(u, v)
        c = 2 * np.pi * np.cos(th)
        return _stack(-c * np.sin(phi), c * np.cos(phi), np.zeros_like(phi * th))

    def N_v(self, u, v):
        phi, th = self._angles(u, v)
        return np.pi * _stack(-np.sin(th) * np.cos(phi), -np.sin(th) * np.sin(phi), np.cos(th) + 0 * phi)

    def S_u(self, u, v):
        return self.radius * self.N_u(u, v)

    def S_v(self, u, v):
        return self.radius * self.N_v(u, v)

    def to_uvh(self, x):
        x = np.asarray(x, dtype=np.float64)
        rho = norm(x[..., 0], x[..., 1])
        u = np.mod(np.arctan2(x[..., 1], x[..., 0]) / (2 * np.pi), 1.0)
        u = np.where(u >= 1.0, 0.0, u)
        v = np.arctan2(x[..., 2], rho) / np.pi + 0.5
        h = norm(x[..., 0], x[..., 1], x[..., 2]) - self.radius
        return u, v, h

    def in_domain(self, u, v):
        return np.ones(np.shape(v), dtype=bool)

    def validate(self, t_min):
        if self.radius + t_min <= 0:
            raise ValueError("radius", f"expected radius + T_min > 0 (the surface would fold "
                             f"through the centre), got R = {self.radius:g}, T_min = {t_min:g}")

    def bounding_ball(self, t_min, t_max):
        return np.zeros(3), self.radius + max(t_max, 0.0)

    def length_scale(self):
        return self.radius


class Cylinder(Surface):
    name = "cylinder"
    periodic_u = True

    def __init__(self, radius, z_min, z_max):
        self.radius, self.z_min, self.z_max = float(radius), float(z_min), float(z_max)

    def params(self):
        return {"radius": self.radius, "z_min": self.z_min, "z_max": self.z_max}

    @property
    def length(self):
        return self.z_max - self.z_min

    def N(self, u, v):
        phi = 2 * np.pi * np.asarray(u, dtype=np.float64)
        return _stack(np.cos(phi), np.sin(phi), 0 * phi + 0 * np.asarray(v))

    def S(self, u, v):
        phi = 2 * np.pi * np.asarray(u, dtype=np.float64)
        z = self.z_min + np.asarray(v, dtype=np.float64) * self.length
        return _stack(self.radius * np.cos(phi), self.radius * np.sin(phi), z + 0 * phi)

    def N_u(self, u, v):
        phi = 2 * np.pi * np.asarray(u, dtype=np.float64)
        return 2 * np.pi * _stack(-np.sin(phi), np.cos(phi), 0 * phi + 0 * np.asarray(v))

    def N_v(self, u, v):
        return np.zeros(np.broadcast(np.asarray(u), np.asarray(v)).shape + (3,))

    def S_u(self, u, v):
        return self.radius * self.N_u(u, v)

    def S_v(self, u, v):
        shape = np.broadcast(np.asarray(u), np.asarray(v)).shape
        out = np.zeros(shape + (3,))
        out[..., 2] = self.length
        return out

    def to_uvh(self, x):
        x = np.asarray(x, dtype=np.float64)
        rho = norm(x[..., 0], x[..., 1])
        u = np.mod(np.arctan2(x[..., 1], x[..., 0]) / (2 * np.pi), 1.0)
        u = np.where(u >= 1.0, 0.0, u)
        v = (x[..., 2] - self.z_min) / self.length
        return u, v, rho - self.radius

    def validate(self, t_min):
        if self.radius + t_min <= 0:
            raise ValueError("radius", f"expected radius + T_min > 0 (the surface would fold "
                             f"through the axis), got R = {self.radius:g}, T_min = {t_min:g}")

    def bounding_ball(self, t_min, t_max):
        c = np.array([0.0, 0.0, 0.5 * (self.z_min + self.z_max)])
        return c, math.hypot(self.radius + max(t_max, 0.0), 0.5 * self.length)

    def length_scale(self):
        return max(self.radius, self.length)


class Cone(Surface):
    """Apex at the origin, opening to +z, half angle alpha; 0 < z_min < z_max."""

    name = "cone"
    periodic_u = True

    def __init__(self, half_angle_deg, z_min, z_max):
        self.half_angle_deg = float(half_angle_deg)
        self.alpha = math.radians(self.half_angle_deg)
        self.z_min, self.z_max = float(z_min), float(z_max)

    def params(self):
        return {"half_angle_deg": self.half_angle_deg, "z_min": self.z_min, "z_max": self.z_max}

    @property
    def length(self):
        return self.z_max - self.z_min

    def _phi_z(self, u, v):
        phi = 2 * np.pi * np.asarray(u, dtype=np.float64)
        z = self.z_min + np.asarray(v, dtype=np.float64) * self.length
        return np.broadcast_arrays(phi, z)

    def N(self, u, v):
        phi, z = self._phi_z(u, v)
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        return _stack(ca * np.cos(phi), ca * np.sin(phi), -sa + 0 * z)

    def S(self, u, v):
        phi, z = self._phi_z(u, v)
        ta = math.tan(self.alpha)
        return _stack(z * ta * np.cos(phi), z * ta * np.sin(phi), z)

    def N_u(self, u, v):
        phi, z = self._phi_z(u, v)
        c = 2 * np.pi * math.cos(self.alpha)
        return _stack(-c * np.sin(phi), c * np.cos(phi), 0 * z)

    def N_v(self, u, v):
        phi, _ = self._phi_z(u, v)
        return np.zeros(phi.shape + (3,))

    def S_u(self, u, v):
        phi, z = self._phi_z(u, v)
        c = 2 * np.pi * z * math.tan(self.alpha)
        return _stack(-c * np.sin(phi), c * np.cos(phi), 0 * z)

    def S_v(self, u, v):
        phi, _ = self._phi_z(u, v)
        ta, L = math.tan(self.alpha), self.length
        return _stack(L * ta * np.cos(phi), L * ta * np.sin(phi), L + 0 * phi)

    def to_uvh(self, x):
        # In the meridian half-plane (rho, z) the normals of the cone line are
        # parallel, so (z_s, h) <-> (rho, z) is affine: h = rho cos a - z sin a,
        # z_s = cos a (rho sin a + z cos a).
        x = np.asarray(x, dtype=np.float64)
        rho = norm(x[..., 0], x[..., 1])
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        u = np.mod(np.arctan2(x[..., 1], x[..., 0]) / (2 * np.pi), 1.0)
        u = np.where(u >= 1.0, 0.0, u)
        h = rho * ca - x[..., 2] * sa
        z_s = ca * (rho * sa + x[..., 2] * ca)
        return u, (z_s - self.z_min) / self.length, h

    def validate(self, t_min):
        if self.z_min * math.tan(self.alpha) + t_min * math.cos(self.alpha) <= 0:
            raise ValueError("z_min", "expected z_min*tan(half_angle) + T_min*cos(half_angle) > 0 "
                             f"(the surface would fold through the axis), got z_min = {self.z_min:g}, "
                             f"half_angle_deg = {self.half_angle_deg:g}, T_min = {t_min:g}")

    def bounding_ball(self, t_min, t_max):
        ca, sa, ta = math.cos(self.alpha), math.sin(self.alpha), math.tan(self.alpha)
        pts = []
        for z in (self.z_min, self.z_max):
            for h in (t_min, t_max):
                pts.append((z * ta + h * ca, z - h * sa))
        zc = 0.5 * (min(p[1] for p in pts) + max(p[1] for p in pts))
        r = max(math.hypot(p[0], p[1] - zc) for p in pts)
        return np.array([0.0, 0.0, zc]), r

    def length_scale(self):
        return max(self.z_max * math.tan(self.alpha), self.length)


class Plane(Surface):
    """S = (s_x (u - 1/2), s_y (v - 1/2), 0), N = +z; u and v clamp."""

    name = "plane"
    periodic_u = False

    def __init__(self, size):
        self.size = (float(size[0]), float(size[1]))

    def params(self):
        return {"size": list(self.size)}

    def N(self, u, v):
        shape = np.broadcast(np.asarray(u), np.asarray(v)).shape
        out = np.zeros(shape + (3,))
        out[..., 2] = 1.0
        return out

    def S(self, u, v):
        u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
        return _stack(self.size[0] * (u - 0.5), self.size[1] * (v - 0.5), np.zeros_like(u))

    def S_u(self, u, v):
        out = np.zeros(np.broadcast(np.asarray(u), np.asarray(v)).shape + (3,))
        out[..., 0] = self.size[0]
        return out

    def S_v(self, u, v):
        out = np.zeros(np.broadcast(np.asarray(u), np.asarray(v)).shape + (3,))
        out[..., 1] = self.size[1]
        return out

    def N_u(self, u, v):
        return np.zeros(np.broadcast(np.asarray(u), np.asarray(v)).shape + (3,))

    N_v = N_u

    def to_uvh(self, x):
        x = np.asarray(x, dtype=np.float64)
        return x[..., 0] / self.size[0] + 0.5, x[..., 1] / self.size[1] + 0.5, x[..., 2].copy()

    def in_domain(self, u, v):
        u, v = np.asarray(u), np.asarray(v)
        return (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)

    def bounding_ball(self, t_min, t_max):
        zc = 0.5 * (t_min + t_max)
        return np.array([0.0, 0.0, zc]), math.sqrt((0.5 * self.size[0]) ** 2 + (0.5 * self.size[1]) ** 2
                                                   + (0.5 * (t_max - t_min)) ** 2)

    def length_scale(self):
        return max(self.size)


SURFACES = {"sphere": Sphere, "cylinder": Cylinder, "cone": Cone, "plane": Plane}
