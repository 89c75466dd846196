"""Both IDM methods see the same surface: one packing, one point map, one domain.

The minmax and paper searches call the shared kernels of ``idm.surfaces._kernels``;
these tests check, through the very entry points each method's search uses, that a
point gets bit-identical (u, v, h) from both, on many random points of every surface
including the u seam and the sphere's poles, and that the shared domain intervals
agree with the numpy model's ``in_domain`` (an independent statement of the domain).
"""

import numpy as np
import pytest

import idm
from harness.measure.scenes import SURFACE_PARAMS, noise_scene
from idm.search import _kernels_paper as kp
from idm.search._kernels_records import Ray
from idm.search import minmax, paper
from idm.surfaces import _kernels as geo

RNG = np.random.default_rng(8)

SURFACES = tuple(SURFACE_PARAMS)


def _object(surface):
    return idm.load_scene(noise_scene(surface)).objects[0]


def _points(surface, n=3000):
    """Points near the surface: random (u, v, h) and the hard places (seam, poles)."""
    s = surface
    tiny = [0.0, 1e-300, 5e-324, 1e-17, 1e-12, 1e-7]
    u = np.concatenate([RNG.uniform(0, 1, n), tiny, [1.0 - t for t in tiny[2:]],
                        RNG.choice([0.0, 0.5, 0.25, 0.75], 64)])
    v = np.concatenate([RNG.uniform(0, 1, n), RNG.choice(tiny + [1.0 - t for t in tiny[3:]] + [1.0],
                                                         len(u) - n)])
    h = RNG.uniform(-0.3, 0.3, len(u))
    x = s.displaced(u, v, h)
    # exactly on and just either side of the seam's half-plane (y = 0, x > 0) and the axis
    k = 200
    seam = x[:k].copy()
    seam[:, 0] = np.abs(seam[:, 0]) + 0.1
    seam[:, 1] = RNG.choice([0.0, -0.0, 1e-300, -1e-300, 1e-17, -1e-17, -1e-12], k)
    axis = x[:40].copy()
    axis[:, :2] = RNG.choice([0.0, -0.0, 1e-300, -1e-300], (40, 2))
    return np.concatenate([x, seam, axis, RNG.normal(size=(500, 3)) * 2.0])


def _bits(values):
    return np.asarray(values, dtype=np.float64).view(np.int64)


@pytest.mark.parametrize("name", list(SURFACES))
def test_both_methods_map_points_to_bit_identical_uvh(name):
    obj = _object(name)
    pm = minmax.prepare(obj)
    pp = paper.prepare(obj)
    # one packing: the same kind code and the same 16 parameters for both methods
    assert pm.kind == pp.kind
    assert np.array_equal(_bits(pm.sp), _bits(pp.sp))
    kind, sp = pm.kind, pm.sp
    x = _points(obj.surface)
    z3 = (0.0, 0.0, 0.0)
    # the point X(1) = 0 + 1 x of a line, formed as the kernels form it
    x = 0.0 + 1.0 * x
    mm = np.array([geo.point_record(kind, sp, *z3, *p, 1.0)[:3] for p in x])       # minmax's search
    hit = np.array([geo.to_uvh(kind, sp, *p) for p in x])                           # minmax's hits
    pe = np.array([kp._endpoint_uv(kind, pp.sp, Ray(*z3, *p), 1.0, False, 0.0) for p in x])
    ph = np.array([kp._bound_height(kind, pp.sp, kp.Bounds(pp.t_lo, pp.t_hi), Ray(*z3, *p), 1.0,
                                    np.nan, np.nan, np.nan, np.nan) for p in x])
    for other in (hit, pe):
        bad = np.flatnonzero(np.any(_bits(mm) != _bits(other), axis=1))
        assert bad.size == 0, (x[bad[:3]], mm[bad[:3]], other[bad[:3]])
    assert np.array_equal(_bits(mm[:, 2]), _bits(ph))
    # and it is the contract's map (numpy's vectorised atan2 may differ from libm's by an ulp)
    u, v, h = obj.surface.to_uvh(x)
    du = np.abs(mm[:, 0] - u)
    assert np.all(np.minimum(du, 1.0 - du) <= 1e-15)
    if obj.surface.periodic_u:
        assert np.all((mm[:, 0] >= 0.0) & (mm[:, 0] < 1.0))
    np.testing.assert_allclose(mm[:, 1], v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mm[:, 2], h, rtol=0, atol=1e-15)


def test_wrap_u_is_the_contracts_rule():
    a = np.concatenate([RNG.uniform(-3, 3, 2000), [-1.0, -0.5, -1e-300, -0.0, 0.0, 1.0, 2.0, 1 - 2 ** -53,
                                                   -2 ** -60, 0.5]])
    got = np.array([geo.wrap_u(x) for x in a])
    ref = np.mod(a, 1.0)
    ref = np.where(ref >= 1.0, 0.0, ref)
    assert np.all((got >= 0.0) & (got < 1.0))
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("name", list(SURFACES))
def test_domain_intervals_agree_with_the_model(name):
    """Sampled along random lines, a point is in the numpy model's domain exactly where the
    shared kernel's intervals say (away from the interval ends by rounding)."""
    obj = _object(name)
    s = obj.surface
    kind, sp = geo.pack_surface(s, *obj.height_bounds)
    ell = s.length_scale()
    ts = np.linspace(-6.0, 6.0, 2401)
    checked = 0
    for _ in range(300):
        o = RNG.normal(size=3) * 1.5
        d = RNG.normal(size=3)
        if RNG.uniform() < 0.2:
            d[:2] *= 1e-3            # nearly along the axis
        a1, b1, a2, b2 = geo.domain_intervals(kind, sp, *o, *d)
        x = o + ts[:, None] * d
        u, v, _ = s.to_uvh(x)
        inside = s.in_domain(u, v) & ((u >= 0) & (u <= 1) if kind == geo.PLANE else True)
        claim = ((a1 <= ts) & (ts <= b1)) | ((a2 <= ts) & (ts <= b2))
        ends = np.array([e for e in (a1, b1, a2, b2) if np.isfinite(e)])
        pad = 1e-9 * ell / np.linalg.norm(d)
        far = np.all(np.abs(ts[:, None] - ends[None, :]) > pad, axis=1) if ends.size else np.ones_like(ts, bool)
        assert np.array_equal(inside[far], claim[far]), (o, d, (a1, b1, a2, b2))
        checked += int(far.sum())
    assert checked > 100000
