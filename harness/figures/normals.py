"""Closed forms for the normal claims of the paper's Section 5 (Figures 13 and 15).

The displaced sphere
--------------------
On a sphere of radius R the base surface is S = R N (N the unit radial direction,
``docs/design.md``, Surfaces), so S_u = R N_u, S_v = R N_v, and the displaced
surface is P = S + T N = (R + T) N.  Its tangents are

    P_u = T_u N + (R + T) N_u,        P_v = T_v N + (R + T) N_v,

and with N_u x N_v = |N_u x N_v| N (true of this parameterisation), N x N = 0:

    P_u x P_v = (R + T) [ (R + T) |N_u x N_v| N  +  T_u (N x N_v) - T_v (N x N_u) ].

Blinn's normal (``Surface.blinn_normal``) keeps only S_u x S_v + T_u N x S_v +
T_v S_u x N and drops T N_u, T N_v from the tangents:

    n_B = R [ R |N_u x N_v| N  +  T_u (N x N_v) - T_v (N x N_u) ].

Both have the same tangential part g = T_u (N x N_v) - T_v (N x N_u); only the
normal component differs, by the factor (1 + tau), tau = T / R.  With the slope
s = |g| / (R |N_u x N_v|) (the gradient of T per unit arc length of the base
sphere), Blinn tilts N by atan(s) and the true surface by atan(s / (1 + tau)):

    angle(n_B, n_exact) = atan(s) - atan(s / (1 + tau))        (signed: > 0 when T < 0).

The dropped terms are T (N_u x S_v + S_u x N_v) = 2 tau S_u x S_v, the tangential
tau (T_u N x S_v + T_v S_u x N), tau^2 S_u x S_v, and T_u T_v (N x N).  Only the last is
exactly zero (on every surface); the others are parallel to Blinn's own terms on a
sphere, not zero, and vanish only where T = 0.

The cube texture
----------------
``gen_cube`` reverse-engineers a cube of half size h: along the radial direction N,
the cube's surface is at distance h / max_i |N_i|, so T = h / max_i |N_i| - R and
the exact normal of the displaced surface is the face normal sign(N_k) e_k with
k = argmax_i |N_i| (``cube_normal``).
"""

from __future__ import annotations

import numpy as np


def sphere_frame(u, v):
    """N, N_u, N_v of the unit sphere at (u, v) (the parameterisation of ``idm.surfaces.Sphere``)."""
    from idm.surfaces import Sphere

    s = Sphere(1.0)
    return s.N(u, v), s.N_u(u, v), s.N_v(u, v)


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def sphere_exact_normal(R, u, v, T, T_u, T_v):
    """Unit normal of P = (R + T) N in closed form (the module docstring)."""
    N, Nu, Nv = sphere_frame(u, v)
    area = np.linalg.norm(np.cross(Nu, Nv), axis=-1, keepdims=True)
    T, T_u, T_v = (np.asarray(x, dtype=np.float64)[..., None] for x in (T, T_u, T_v))
    return _unit((R + T) * area * N + T_u * np.cross(N, Nv) - T_v * np.cross(N, Nu))


def sphere_blinn_normal(R, u, v, T_u, T_v):
    """Unit Blinn normal on the sphere in closed form (the module docstring)."""
    N, Nu, Nv = sphere_frame(u, v)
    area = np.linalg.norm(np.cross(Nu, Nv), axis=-1, keepdims=True)
    T_u, T_v = (np.asarray(x, dtype=np.float64)[..., None] for x in (T_u, T_v))
    return _unit(R * area * N + T_u * np.cross(N, Nv) - T_v * np.cross(N, Nu))


def sphere_slope(R, u, v, T_u, T_v):
    """s = |T_u (N x N_v) - T_v (N x N_u)| / (R |N_u x N_v|): tan of Blinn's tilt of N."""
    N, Nu, Nv = sphere_frame(u, v)
    area = np.linalg.norm(np.cross(Nu, Nv), axis=-1)
    g = np.asarray(T_u)[..., None] * np.cross(N, Nv) - np.asarray(T_v)[..., None] * np.cross(N, Nu)
    return np.linalg.norm(g, axis=-1) / (R * area)


def blinn_tilt_error_deg(tau, slope):
    """Signed angle (degrees) between Blinn's normal and the exact one: atan(s) - atan(s / (1 + tau))."""
    tau, slope = np.asarray(tau, dtype=np.float64), np.asarray(slope, dtype=np.float64)
    return np.degrees(np.arctan(slope) - np.arctan(slope / (1.0 + tau)))


def cube_face(u, v):
    """Face index k = argmax_i |N_i| (0, 1, 2) and its sign at (u, v), and the margin
    max |N_i| - second largest |N_i| (0 on an edge)."""
    N, _, _ = sphere_frame(u, v)
    a = np.abs(N)
    k = np.argmax(a, axis=-1)
    s = np.sort(a, axis=-1)
    sign = np.sign(np.take_along_axis(N, k[..., None], axis=-1)[..., 0])
    return k, sign, s[..., 2] - s[..., 1]


def cube_normal(u, v):
    """The exact normal of the cube-displaced sphere at (u, v): the face normal sign(N_k) e_k."""
    k, sign, _ = cube_face(u, v)
    n = np.zeros(np.shape(k) + (3,))
    np.put_along_axis(n, k[..., None], sign[..., None], axis=-1)
    return n


def angle_deg(a, b):
    """Angle between unit vectors (degrees), robust near 0 and 180."""
    c = np.linalg.norm(np.cross(a, b), axis=-1)
    d = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(c, d))
