"""The four quadrics: parametrisation, inverse map, normals (against finite differences and closed forms)."""

import numpy as np
import pytest

from idm.surfaces import Cone, Cylinder, Plane, Sphere

SURFACES = [Sphere(1.3), Cylinder(0.7, -0.5, 1.5), Cone(25.0, 0.4, 2.0), Plane((2.0, 3.0))]
IDS = [s.name for s in SURFACES]
RNG = np.random.default_rng(7)


@pytest.mark.parametrize("surf", SURFACES, ids=IDS)
def test_to_uvh_inverts_displaced_point(surf):
    u, v = RNG.uniform(0.0, 0.999, 1000), RNG.uniform(0.01, 0.99, 1000)
    h = RNG.uniform(-0.2, 0.3, 1000)
    x = surf.S(u, v) + h[:, None] * surf.N(u, v)
    u2, v2, h2 = surf.to_uvh(x)
    assert np.allclose(u2, u, atol=1e-12) and np.allclose(v2, v, atol=1e-12) and np.allclose(h2, h, atol=1e-12)


@pytest.mark.parametrize("surf", SURFACES, ids=IDS)
def test_partials_match_finite_differences(surf):
    u, v = RNG.uniform(0.05, 0.95, 200), RNG.uniform(0.05, 0.95, 200)
    e = 1e-6
    for fn, dfn_u, dfn_v in ((surf.S, surf.S_u, surf.S_v), (surf.N, surf.N_u, surf.N_v)):
        fu = (fn(u + e, v) - fn(u - e, v)) / (2 * e)
        fv = (fn(u, v + e) - fn(u, v - e)) / (2 * e)
        assert np.allclose(fu, dfn_u(u, v), atol=1e-6) and np.allclose(fv, dfn_v(u, v), atol=1e-6)


@pytest.mark.parametrize("surf", SURFACES, ids=IDS)
def test_normal_is_unit_and_orthogonal_to_tangents(surf):
    u, v = RNG.uniform(0.0, 1.0, 200), RNG.uniform(0.02, 0.98, 200)
    N = surf.N(u, v)
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-14)
    assert np.allclose(np.sum(N * surf.S_u(u, v), 1), 0, atol=1e-12)
    assert np.allclose(np.sum(N * surf.S_v(u, v), 1), 0, atol=1e-12)
    # S_u x S_v points along +N on every surface (the Blinn formula relies on it)
    assert np.all(np.sum(np.cross(surf.S_u(u, v), surf.S_v(u, v)) * N, 1) > 0)


def test_geometric_normal_of_linear_cylinder_is_the_cone_normal():
    # T = b v on a cylinder: rho = R + b (z - z_min)/L, a cone of slope m = b/L; normal ~ (cos phi, sin phi, -m)
    cyl = Cylinder(1.0, 0.0, 2.0)
    b = 0.4
    u, v = RNG.random(100), RNG.random(100)
    n = cyl.geometric_normal(u, v, b * v, np.zeros(100), np.full(100, b))
    m = b / 2.0
    phi = 2 * np.pi * u
    expect = np.stack([np.cos(phi), np.sin(phi), np.full(100, -m)], 1) / np.sqrt(1 + m * m)
    assert np.allclose(n, expect, atol=1e-13)


@pytest.mark.parametrize("surf", SURFACES, ids=IDS)
def test_constant_height_normals_equal_base_normal(surf):
    u, v = RNG.random(100), RNG.uniform(0.02, 0.98, 100)
    z = np.zeros(100)
    assert np.allclose(surf.geometric_normal(u, v, z + 0.1, z, z), surf.N(u, v), atol=1e-13)
    assert np.allclose(surf.blinn_normal(u, v, z, z), surf.N(u, v), atol=1e-13)


def test_sphere_normals_at_poles_are_finite():
    s = Sphere(1.0)
    u = RNG.random(50)
    for v0 in (0.0, 1.0):
        v = np.full(50, v0)
        for Tu in (np.zeros(50), RNG.normal(size=50)):
            n = s.geometric_normal(u, v, np.full(50, 0.1), Tu, RNG.normal(size=50))
            b = s.blinn_normal(u, v, Tu, RNG.normal(size=50))
            assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n, axis=1), 1)
            assert np.all(np.isfinite(b)) and np.allclose(np.linalg.norm(b, axis=1), 1)
        # a flat pole (T_u = 0) keeps the base normal
        n = s.geometric_normal(u, v, np.zeros(50), np.zeros(50), np.zeros(50))
        assert np.allclose(n, s.N(u, v), atol=1e-12)


def test_blinn_normal_tilts_against_the_slope_on_a_plane():
    p = Plane((2.0, 2.0))
    # T = a u: height rises along +x by a/size per unit length; the normal tilts to -x
    n = p.blinn_normal(np.array([0.5]), np.array([0.5]), np.array([0.6]), np.array([0.0]))
    expect = np.array([-0.3, 0.0, 1.0]) / np.sqrt(1.09)
    assert np.allclose(n[0], expect, atol=1e-14)
