"""The numba building blocks of the renderer against the numpy scene model and brute force.

Every bound is checked as a claim: sampled values of the bounded quantity never
leave the bound (seeded; a failing case prints its seed / index).
"""

import math

from pathlib import Path

import numpy as np
import pytest

import idm
from idm.texture.reconstruction import INTERPOLATIONS, reconstruct
from idm.surfaces import _kernels as geo
from idm.search import _kernels_minmax as km
from idm.search._kernels_records import Ray, Rays, Results, Texture
from idm.texture import _kernels as rec
from idm.search import minmax

RNG = np.random.default_rng(2024)

SURFACE_OBJECTS = {
    "sphere": {"surface": "sphere", "radius": 1.0},
    "cylinder": {"surface": "cylinder", "radius": 0.8, "z_min": -1.0, "z_max": 1.0},
    "cone": {"surface": "cone", "half_angle_deg": 30.0, "z_min": 0.4, "z_max": 1.8},
    "plane": {"surface": "plane", "size": [2.0, 3.0]},
}


def _scene(surface, interpolation="bilinear", size=(12, 7), scale=0.2):
    obj = dict(SURFACE_OBJECTS[surface])
    obj["displacement"] = {"texture": "noise", "params": {"size": list(size), "seed": 4},
                           "scale": scale, "interpolation": interpolation}
    return idm.load_scene({"camera": {"eye": [0, -4, 1], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                      "resolution": [4, 4]}, "objects": [obj]})


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("periodic", [True, False])
def test_reconstruct_numba_matches_numpy(interpolation, periodic):
    A = RNG.normal(size=(7, 11))
    u = np.concatenate([RNG.uniform(-0.1, 1.1, 300), [0.0, 1.0, 0.5 / 11, 1 - 0.5 / 11, 0.25]])
    v = np.concatenate([RNG.uniform(-0.1, 1.1, 300), [0.0, 1.0, 0.5 / 7, 1 - 0.5 / 7, 0.0]])
    ref = reconstruct(A, u, v, interpolation, periodic)
    code = rec.INTERP_CODES[interpolation]
    got = np.array([rec.reconstruct(A, code, periodic, a, b) for a, b in zip(u, v)]).T
    for k in range(3):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-13, atol=1e-13)
    # the value-only evaluation (the search's g) is the same number, bit for bit
    only = np.array([rec.value(A, code, periodic, a, b) for a, b in zip(u, v)])
    np.testing.assert_array_equal(only, got[0])


def _norm_60_digits(*xs):
    """|xs| as a Fraction to 60 significant digits (the exact rational sum of squares, a
    60-digit decimal root): an independent length, 1e-59 relative from the true one."""
    from decimal import Decimal, localcontext
    from fractions import Fraction
    s = sum(Fraction(x) ** 2 for x in xs)
    if not s:
        return Fraction(0)
    with localcontext() as ctx:
        ctx.prec = 60
        return Fraction(Decimal(s.numerator).sqrt() / Decimal(s.denominator).sqrt())


def _exact_norm(*xs):
    """|xs| correctly rounded to float64 (ties aside: 60 digits leave no doubt here)."""
    return float(_norm_60_digits(*xs))


def _norm_cases(k):
    """k-tuples over the whole exponent range: random mantissas and signs at exponents
    from subnormal squares (2^-600) and tiny sums near FAST_TINY to squares near
    overflow (2^600), with zeros and mixed magnitudes in one tuple."""
    rng = np.random.default_rng(7)
    out = []
    for e in (-1070, -600, -530, -501, -500, -499, -300, -1, 0, 1, 60, 300, 499, 500, 501, 511, 600, 1000):
        for _ in range(40):
            xs = rng.uniform(-1, 1, k) * 2.0 ** (e + rng.integers(-3, 4, k))
            xs[rng.uniform(size=k) < 0.15] = 0.0
            out.append(tuple(float(x) for x in xs))
    for _ in range(200):      # one large and one tiny coordinate
        xs = rng.uniform(-1, 1, k) * 2.0 ** rng.integers(-1074, 1000, k).astype(float)
        out.append(tuple(float(x) for x in xs))
    return out


@pytest.mark.parametrize("k", [2, 3])
def test_norms_within_two_units_of_the_exact_length(k):
    """norm2 / norm3 (sqrt of the sum of squares, libm's hypot near over- and underflow)
    against the correctly rounded length: within 2 units of 2^-53 relative (the
    docstrings' 1.5 and 2 units; POINT_PAD allows 8; 2^-1073 absolute for subnormal
    lengths), and exact on special values."""
    f = geo.norm2 if k == 2 else geo.norm3
    worst = 0.0
    for xs in _norm_cases(k):
        got, want = f(*xs), _exact_norm(*xs)
        assert math.isfinite(got), xs
        if want == 0.0:
            assert got == 0.0, xs
            continue
        # (a subnormal length has only its absolute spacing: 2 of 2^-1074 allowed there)
        err = abs(got - want) / (want * 2.0 ** -53 + 2.0 ** -1074)
        assert err <= 2.0, (xs, got, want)
        worst = max(worst, err)
    assert worst > 0.0        # the sqrt path rounds somewhere: the cases reach it
    assert f(*([3.0, 4.0] + [0.0] * (k - 2))) == 5.0
    assert f(*([math.inf] + [1.0] * (k - 1))) == math.inf
    assert f(*([-math.inf] + [math.nan] * (k - 1))) == math.inf     # as hypot
    assert math.isnan(f(*([math.nan] + [1.0] * (k - 1))))
    assert f(*([1e300] * k)) == pytest.approx(1e300 * math.sqrt(k), rel=1e-15)    # no overflow
    assert f(*([1e-300] * k)) == pytest.approx(1e-300 * math.sqrt(k), rel=1e-15)  # no underflow


@pytest.mark.parametrize("k", [2, 3])
def test_numpy_norm_is_the_kernels_norm_bit_for_bit(k):
    """``idm.surfaces.norm`` (the numpy model's lengths) and the kernels' norm2 / norm3
    give the same numbers on the whole exponent range, the fallbacks included."""
    from idm.surfaces import norm
    f = geo.norm2 if k == 2 else geo.norm3
    xs = np.array(_norm_cases(k) + [(math.inf,) + (1.0,) * (k - 1), (math.nan,) + (1.0,) * (k - 1)])
    want = np.array([f(*row) for row in xs])
    np.testing.assert_array_equal(norm(*xs.T), want)


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone"])
def test_height_within_its_pad_of_the_exact_height(surface):
    """``height`` (norm-based) against the exact height of the surface at random points:
    within ``height_pad``, which the shell's verified hole relies on."""
    from fractions import Fraction
    sc = _scene(surface)
    kind, sp = geo.pack_surface(sc.objects[0].surface, *sc.objects[0].height_bounds)
    rng = np.random.default_rng(11)
    for x, y, z in rng.normal(size=(400, 3)) * np.array([[1.0], [1e-3], [10.0], [1e3]]).repeat(100, 0):
        got = geo.height(kind, sp, x, y, z)
        if kind == geo.SPHERE:
            want = _norm_60_digits(x, y, z) - Fraction(sp[0])
        else:
            rho = _norm_60_digits(x, y)
            want = rho - Fraction(sp[0]) if kind == geo.CYLINDER else rho * Fraction(sp[4]) - Fraction(z) * Fraction(sp[5])
        assert abs(Fraction(got) - want) <= Fraction(geo.height_pad(sp, x, y, z)), (x, y, z)


@pytest.mark.parametrize("surface", list(SURFACE_OBJECTS))
def test_to_uvh_numba_matches_surface(surface):
    sc = _scene(surface)
    s = sc.objects[0].surface
    kind, sp = geo.pack_surface(s, *sc.objects[0].height_bounds)
    x = RNG.normal(size=(200, 3)) * 1.5
    x[:10, :2] = 0.0                        # on the axis
    x[10:20, 1] = 0.0                       # on the seam's plane
    u, v, h = s.to_uvh(x)
    got = np.array([geo.to_uvh(kind, sp, *p) for p in x]).T
    # numpy's vectorised arctan2 may differ from libm's by an ulp; h is the same number
    du = np.abs(got[0] - u)
    assert np.all(np.minimum(du, 1.0 - du) <= 1e-15)
    if s.periodic_u:
        assert np.all((got[0] >= 0.0) & (got[0] < 1.0))
    np.testing.assert_allclose(got[1], v, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got[2], h)


def _random_lines(n, scale=1.5):
    o = RNG.normal(size=(n, 3)) * scale
    d = RNG.normal(size=(n, 3))
    d[: n // 8, :2] = 0.0                   # parallel to the axis
    o[n // 8: n // 4, :2] = 0.0             # through the axis
    d[n // 4: 3 * n // 8, 2] = 0.0          # horizontal
    return o, d


@pytest.mark.parametrize("fast", [False, True], ids=["exact-records", "fast-records"])
@pytest.mark.parametrize("surface", list(SURFACE_OBJECTS))
def test_segment_extent_contains_sampled_points(surface, fast):
    """The extent from the ends' exact records, and from ``point_record_fast`` records
    (the search's split points: close to the exact ones), holds every sampled point of
    the segment (to_uvh of the numpy model)."""
    sc = _scene(surface)
    s = sc.objects[0].surface
    kind, sp = geo.pack_surface(s, *sc.objects[0].height_bounds)
    o, d = _random_lines(160)
    for k in range(len(o)):
        tc, ox, oy, oz = geo.recentre(sp, *o[k], *d[k])
        a, b = np.sort(RNG.uniform(-2, 2, 2))
        if not fast:
            ext = geo.segment_extent(kind, sp, ox, oy, oz, *d[k], a, b)
        else:
            lc = geo.line_constants(kind, sp, ox, oy, oz, *d[k])
            ra, rb = (geo.point_record_fast(kind, sp, ox, oy, oz, *d[k], t) for t in (a, b))
            ea, eb = (geo.point_record(kind, sp, ox, oy, oz, *d[k], t) for t in (a, b))
            for f, e in zip(ra + rb, ea + eb):
                assert abs(f - e) <= 1e-12 or abs(abs(f - e) - 1.0) <= 1e-12, k
            ext = geo.segment_extent_line(kind, sp, ox, oy, oz, *d[k], lc, geo.SegmentEnd(a, *ra),
                                          geo.SegmentEnd(b, *rb))
        _assert_extent_holds(s, (ox, oy, oz), d[k], a, b, ext, k)


def _assert_extent_holds(s, o, d, a, b, extent, k):
    """Every one of 401 points of the segment [a, b] (to_uvh of the numpy model) lies in
    ``extent`` = (h_lo, h_hi, u_lo, u_len, v_lo, v_hi)."""
    h_lo, h_hi, u_lo, u_len, v_lo, v_hi = extent
    x = np.array(o) + np.linspace(a, b, 401)[:, None] * d
    u, v, h = s.to_uvh(x)
    assert np.all((h >= h_lo) & (h <= h_hi)), k
    assert np.all((v >= v_lo) & (v <= v_hi)), k
    if s.periodic_u:
        rel = np.mod(u - u_lo, 1.0)
        assert np.all((rel <= u_len) | (u_len >= 1.0) | (rel >= 1.0 - 1e-15)), k
    else:
        assert np.all((u >= u_lo) & (u <= u_lo + u_len)), k


@pytest.mark.parametrize("surface", ["sphere", "cylinder", "cone"])
def test_segment_rates_contain_finite_differences(surface):
    sc = _scene(surface)
    s = sc.objects[0].surface
    kind, sp = geo.pack_surface(s, *sc.objects[0].height_bounds)
    o, d = _random_lines(80)
    for k in range(len(o)):
        tc, ox, oy, oz = geo.recentre(sp, *o[k], *d[k])
        a, b = np.sort(RNG.uniform(-1, 1, 2))
        r = geo.segment_rates(kind, sp, ox, oy, oz, *d[k], a, b)
        ts = np.linspace(a, b, 201)
        e = 1e-7
        x0 = np.array([ox, oy, oz]) + (ts - e)[:, None] * d[k]
        x1 = np.array([ox, oy, oz]) + (ts + e)[:, None] * d[k]
        u0, v0, h0 = s.to_uvh(x0)
        u1, v1, h1 = s.to_uvh(x1)
        du = np.mod(u1 - u0 + 0.5, 1.0) - 0.5
        ok = np.hypot(x0[:, 0], x0[:, 1]) > 1e-3          # away from the axis (u jumps)
        for val, lo, hi in ((h1 - h0, r[0], r[1]), (du, r[2], r[3]), (v1 - v0, r[4], r[5])):
            rate = val[ok] / (2 * e)
            slack = 1e-5 * (1 + np.abs(rate))
            assert np.all(rate >= lo - slack) and np.all(rate <= hi + slack), k


@pytest.mark.parametrize("surface", list(SURFACE_OBJECTS))
def test_shell_intervals_hold_every_shell_point(surface):
    """Points of the line inside the shell and the domain lie in the clipped intervals."""
    sc = _scene(surface, scale=0.3)
    obj = sc.objects[0]
    s = obj.surface
    t_lo, t_hi = obj.height_bounds
    kind, sp = geo.pack_surface(s, t_lo, t_hi)
    o, d = _random_lines(200, scale=1.0)
    out = np.empty((8, 2))
    for k in range(len(o)):
        tc, ox, oy, oz = geo.recentre(sp, *o[k], *d[k])
        n, flags = geo.shell_intervals(kind, sp, ox, oy, oz, *d[k], -np.inf, np.inf, 1e-12, out)
        ts = np.linspace(-4, 4, 4001)
        x = np.array([ox, oy, oz]) + ts[:, None] * d[k]
        u, v, h = s.to_uvh(x)
        inside = (h >= t_lo) & (h <= t_hi) & s.in_domain(u, v)
        covered = np.zeros(len(ts), bool)
        for j in range(n):
            covered |= (ts >= out[j, 0]) & (ts <= out[j, 1])
        assert np.all(covered[inside]), k


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_subrect_bounds_contain_samples(interpolation):
    A = RNG.normal(size=(6, 9))
    code = rec.INTERP_CODES[interpolation]
    C, Wk, E = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    H, W = A.shape
    for _ in range(150):
        i, j = int(RNG.integers(-1, H)), int(RNG.integers(-1, W))
        f0, f1 = np.sort(RNG.uniform(0, 1, 2))
        g0, g1 = np.sort(RNG.uniform(0, 1, 2))
        if RNG.random() < 0.2:
            f1 = f0                                   # degenerate (constant u)
        if code == rec.BICUBIC:
            km._bicubic_coeffs(A, True, i, j, C)
        lo, hi = km._subrect_values(Texture(A, code, True), i, j, f0, f1, g0, g1, C, Wk)
        tf_lo, tf_hi, tg_lo, tg_hi = km._subrect_slopes(Texture(A, code, True), i, j, f0, f1, g0, g1, C, Wk, E)
        ff, gg = np.meshgrid(np.linspace(f0, f1, 9), np.linspace(g0, g1, 9))
        vals = np.array([rec.cell_value(A, code, True, i, j, f, g) for f, g in zip(ff.ravel(), gg.ravel())])
        pad = 1e-12
        assert np.all(vals[:, 0] >= lo - pad) and np.all(vals[:, 0] <= hi + pad)
        assert np.all(vals[:, 1] >= tf_lo - pad) and np.all(vals[:, 1] <= tf_hi + pad)
        assert np.all(vals[:, 2] >= tg_lo - pad) and np.all(vals[:, 2] <= tg_hi + pad)


def test_ceil_log2_is_the_bit_length_of_n_minus_1():
    """The pyramid query's level choice: the least L with 2^L >= n, against Python's
    integers (around every power of two a query can meet)."""
    ns = sorted({2 ** k + j for k in range(1, 62) for j in (-1, 0, 1)} | set(range(1, 3000)))
    for n in ns:
        assert km._ceil_log2(n) == (n - 1).bit_length(), n
        assert 2 ** km._ceil_log2(n) >= n and (n == 1 or 2 ** (km._ceil_log2(n) - 1) < n), n


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (13, 21), (64, 32), (33, 65)])
def test_pyramid_levels_are_the_min_max_of_the_nodes_below(shape):
    """Every coarse level of ``build_pyramid`` (the ``coarse_levels`` kernel) against an
    independent numpy reduction: the level below padded by repeating its last row and
    column, then the min / max of each 2 x 2 block; on 1 and 2 threads alike."""
    from idm._numba_config import parallel_region

    lo0 = RNG.normal(size=shape)
    hi0 = lo0 + RNG.uniform(0.0, 1.0, size=shape)
    hi0[0, 0] = np.inf                       # infinite bounds (beyond float32) pass through
    for threads in (1, 2):
        with parallel_region(threads):
            lo, hi, off, rows, cols = minmax.build_pyramid(lo0, hi0)
        assert rows[-1] == 1 and cols[-1] == 1 and len(rows) == max(1, int(np.ceil(np.log2(max(shape)))) + 1)
        below = (lo[:lo0.size].reshape(shape), hi[:hi0.size].reshape(shape))
        for L in range(1, len(rows)):
            r, c = below[0].shape
            want = []
            for arr, fn in zip(below, (np.min, np.max)):
                pad = np.pad(arr, ((0, r % 2), (0, c % 2)), mode="edge")
                want.append(fn(pad.reshape(pad.shape[0] // 2, 2, pad.shape[1] // 2, 2), axis=(1, 3)))
            o, n = int(off[L]), int(rows[L] * cols[L])
            got = (lo[o:o + n].reshape(rows[L], cols[L]), hi[o:o + n].reshape(rows[L], cols[L]))
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), (shape, L)
            below = got
        assert lo[-1] == lo[:lo0.size].min() and hi[-1] == np.inf


@pytest.mark.parametrize("periodic", [True, False])
def test_pyramid_range_equals_min_max_of_cells(periodic):
    A = RNG.normal(size=(13, 21))
    from idm.texture.reconstruction import cell_bounds

    lo0, hi0 = cell_bounds(A, "bicubic", periodic)
    lo, hi, off, rows, cols = minmax.build_pyramid(lo0, hi0)
    R, Cc = lo0.shape
    for _ in range(300):
        r0 = int(RNG.integers(0, R))
        r1 = int(RNG.integers(r0, R))
        c0 = int(RNG.integers(0, Cc))
        nc = int(RNG.integers(1, Cc + 3 if periodic else Cc - c0 + 1))
        got = km._pyramid_range(km.Pyramid(lo, hi, off, rows, cols), r0, r1, c0, nc, periodic)
        if periodic:
            cidx = np.arange(c0, c0 + min(nc, Cc)) % Cc
        else:
            cidx = np.arange(c0, c0 + nc)
        want_lo = lo0[r0:r1 + 1][:, cidx].min()
        want_hi = hi0[r0:r1 + 1][:, cidx].max()
        # the pyramid may only widen the range (coarse nodes, float32 outward), never narrow it
        assert got[0] <= want_lo and got[1] >= want_hi
        # ... and no further than the extremes of the level-0 cells, rounded outward once
        lo_all, hi_all = minmax.outward_float32(lo0.min(), hi0.max())
        assert got[0] >= lo_all and got[1] <= hi_all



@pytest.mark.parametrize("periodic", [True, False])
def test_level0_range_of_two_by_two_cells_bounds_dense_samples(periodic):
    """The search's first test of a segment in at most 2 x 2 cells reads those cells'
    level-0 nodes (``_level_range`` at L = 0, the column wrap at the seam included):
    that range must hold the reconstruction sampled densely over the cells."""
    from idm.texture.reconstruction import cell_bounds

    H, W = 6, 9
    A = RNG.normal(size=(H, W))
    for interp in INTERPOLATIONS:
        code = rec.INTERP_CODES[interp]
        lo0, hi0 = cell_bounds(A, interp, periodic)
        lo, hi, off, rows, cols = minmax.build_pyramid(lo0, hi0)
        f = np.linspace(0.0, 1.0, 7)
        for _ in range(60):
            i0 = int(RNG.integers(-1, H))
            j0 = int(RNG.integers(0 if periodic else -1, W))
            i1 = min(i0 + int(RNG.integers(0, 2)), H - 1)
            j1 = j0 + int(RNG.integers(0, 2))
            if not periodic:
                j1 = min(j1, W - 1)
            c0 = j0 % W if periodic else j0 + 1
            got_lo, got_hi = km._level_range(lo, hi, 0, cols[0], 0, cols[0], i0 + 1, i1 + 1, c0, j1 - j0 + 1)
            vals = [rec.cell_value(A, code, periodic, i, j, a, b)[0]
                    for i in range(i0, i1 + 1) for j in range(j0, j1 + 1) for a in f for b in f]
            assert got_lo <= min(vals) and got_hi >= max(vals)


def test_cached_bicubic_coefficients_are_the_cells_own():
    """``_cached_coeffs`` under a random walk over cells (evictions included) always
    hands back exactly the cell's ``_bicubic_coeffs``."""
    A = RNG.normal(size=(7, 10))
    Cc, ck = km.new_coeff_cache()
    C = np.empty((4, 4))
    i, j = 2, 3
    for _ in range(400):
        i += int(RNG.integers(-1, 2))
        j += int(RNG.integers(-1, 2))
        k = km._cached_coeffs(A, True, i, j, Cc, ck)
        km._bicubic_coeffs(A, True, i, j, C)
        np.testing.assert_array_equal(Cc[k], C)

def test_float32_pyramid_is_outward_and_one_step_wide():
    """Level 0 bounds every cell's float64 bounds, within one float32 step of them."""
    from idm.texture.reconstruction import cell_bounds

    A = RNG.normal(size=(17, 23)) * np.array([1.0, 1e-7, 3e5])[RNG.integers(0, 3, size=(17, 23))]
    for interp in ("bilinear", "midpoint4", "bicubic"):
        lo0, hi0 = cell_bounds(A, interp, True)
        lo, hi, off, rows, cols = minmax.build_pyramid(lo0, hi0)
        assert lo.dtype == np.float32 and hi.dtype == np.float32
        l32 = lo[:lo0.size].reshape(lo0.shape).astype(np.float64)
        h32 = hi[:hi0.size].reshape(hi0.shape).astype(np.float64)
        assert np.all(l32 <= lo0) and np.all(h32 >= hi0)
        # the next float32 inward would no longer bound the cell
        assert np.all(np.nextafter(lo[:lo0.size], np.float32(np.inf)).reshape(lo0.shape) > lo0)
        assert np.all(np.nextafter(hi[:hi0.size], np.float32(-np.inf)).reshape(hi0.shape) < hi0)


def test_prepared_memory_within_1_4_times_the_texture():
    for name in ("default", "fig13-cube"):
        sc = idm.load_scene(name)
        p = minmax.prepare(sc.objects[0])
        assert p.nbytes <= 1.4 * sc.objects[0].texture.nbytes


def test_cone_sublevel_is_the_offset_cone():
    """Ray vs the offset cone h = c: the interval ends lie on it, interior points are inside."""
    sc = _scene("cone")
    kind, sp = geo.pack_surface(sc.objects[0].surface, 0.0, 0.1)
    s = sc.objects[0].surface
    for _ in range(200):
        o = RNG.normal(size=3) * 2
        d = RNG.normal(size=3)
        c = RNG.uniform(-0.2, 0.3)
        lo, hi = geo.sublevel(kind, sp, *o, *d, c)
        ts = np.linspace(-6, 6, 2001)
        h = s.to_uvh(o + ts[:, None] * d)[2]
        inside = h <= c
        if lo <= hi:
            assert np.all(inside[(ts > lo + 1e-9) & (ts < hi - 1e-9)])
            for t in (lo, hi):
                if math.isfinite(t):
                    assert abs(s.to_uvh(o + t * d)[2] - c) < 1e-9 * (1 + abs(t))
        assert not np.any(inside & ((ts < lo - 1e-9) | (ts > hi + 1e-9)))


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("surface", list(SURFACE_OBJECTS))
def test_hit_attributes_match_the_scene_model(surface, interpolation):
    """The shared model's numba attributes equal shading.surface_attributes (poles included)."""
    from idm._kernels_model import hit_attributes, object_record
    from idm.shading import surface_attributes

    sc = _scene(surface, interpolation)
    obj = sc.objects[0]
    u = np.concatenate([RNG.random(300), [0.0, 0.5, 0.25, 0.999999]])
    v = np.concatenate([RNG.random(300), [0.0, 1.0, 0.0, 1.0]])
    T, n, s = np.empty(len(u)), np.empty((len(u), 3)), np.empty((len(u), 3))
    hit_attributes(object_record(obj), u, v, False, T, n, s)
    n_ref, s_ref, T_ref = surface_attributes(obj, np.column_stack([u, v]))
    np.testing.assert_allclose(T, T_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(obj.transform.normal_to_world(n), n_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(obj.transform.normal_to_world(s), s_ref, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(n)) and np.all(np.isfinite(s))


@pytest.mark.parametrize("bump", [False, True])
def test_hits_filled_in_one_pass_match_the_scene_model(bump):
    """``idm.render``'s one-pass hit filling (``_kernels_render.fill_hits``) against the
    numpy model: position o + t d, ``shading.fill_attributes``' normals, T and uv on a
    rotated, non-uniformly scaled object beside a second one, misses untouched, and
    the grazing flag exactly where |d . n| / |d| < GRAZING_COS (IDM; none for bump)."""
    from idm.hits import GRAZING, Hits
    from idm.search.render import _fill_hits
    from idm.shading import fill_attributes
    from idm.tolerances import GRAZING_COS

    sc = idm.load_scene({"camera": {"eye": [0, -6, 1], "look_at": [0, 0, 0], "up": [0, 0, 1], "resolution": [4, 4]},
                         "objects": [dict(SURFACE_OBJECTS["sphere"], rotate_deg=[20.0, 40.0, 10.0],
                                          scale=[1.0, 1.5, 0.7], translate=[0.3, 0.0, 0.0],
                                          displacement={"texture": "noise", "params": {"size": [12, 7], "seed": 4},
                                                        "scale": 0.2, "interpolation": "bicubic"}),
                                     dict(SURFACE_OBJECTS["plane"], translate=[0.0, 0.0, -2.0])]})
    n = 500
    O = RNG.normal(size=(n, 3)) * 3.0
    D = RNG.normal(size=(n, 3))
    t = np.abs(RNG.normal(size=n)) + 0.1
    obj = RNG.integers(-1, 2, n)
    t[obj == -1] = np.inf
    uv = np.column_stack([RNG.random(n), RNG.random(n)])
    uv[obj == -1] = np.nan
    first = Hits.empty(n)
    _fill_hits(sc, first, O, D, t, obj, uv, bump=bump)
    # rays along the surface (|d . n| / |d| ~ 1e-4) on the hit rows among the first 40
    tangent = np.cross(np.nan_to_num(first.normal[:40]), RNG.normal(size=(40, 3)))
    D[:40] = tangent + 1e-4 * np.linalg.norm(tangent, axis=1, keepdims=True) * np.nan_to_num(first.normal[:40])
    got = Hits.empty(n)
    _fill_hits(sc, got, O, D, t, obj, uv, bump=bump)
    want = Hits.empty(n)
    hit = obj >= 0
    fill_attributes(sc, want, obj, uv, rows=hit)
    if bump:     # the geometric normal of bump mapping is the base surface's
        for k, o in enumerate(sc.objects):
            sel = np.flatnonzero(obj == k)
            want.normal[sel] = o.transform.normal_to_world(o.surface.N(uv[sel, 0], uv[sel, 1]))
    np.testing.assert_array_equal(got.position[hit], O[hit] + t[hit, None] * D[hit])
    assert np.all(np.isnan(got.position[~hit])) and np.all(np.isnan(got.normal[~hit]))
    for f in ("normal", "shading_normal", "height", "uv"):
        np.testing.assert_allclose(getattr(got, f)[hit], getattr(want, f)[hit], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.object_id, np.where(hit, obj, -1))
    D[~hit] = 1.0            # (zero tangents on the misses: no direction to normalise; not looked at)
    dn = D / np.linalg.norm(D, axis=1, keepdims=True)
    grazing = hit & (np.abs(np.sum(dn * got.normal, axis=1)) < GRAZING_COS)
    assert grazing.sum() >= 10
    np.testing.assert_array_equal((got.flags & GRAZING) != 0, grazing & (not bump))



_NRT_CHECK = """
import importlib, sys
import numba
from numba.core import types
import idm
from idm.search import minmax
obj = idm.load_scene("cylinder-noise").objects[0]
minmax.trace_ray(obj, [0.0, -4.0, 0.0], [0.0, 1.0, 0.0])    # compiles the search and every kernel it calls
checked = 0
for name in sys.argv[1:]:
    mod = importlib.import_module(name)
    for fn in vars(mod).values():
        if not isinstance(fn, numba.core.registry.CPUDispatcher) or fn.targetoptions.get("_nrt", True):
            continue
        for cres in fn.overloads.values():
            ret = cres.signature.return_type
            parts = list(ret) if isinstance(ret, types.BaseTuple) else [ret]
            if any(isinstance(p, types.Array) for p in parts):
                print("RETURNS AN ARRAY", name, fn.__name__, ret)
            checked += 1
print("checked", checked)
"""


def test_kernels_without_reference_counting_return_no_arrays(tmp_path):
    """A kernel compiled without numba's reference counting (``kernel(nrt=False)``, the
    default) may read and write the arrays it is given but must not hand one back: its
    caller would release a reference that was never taken (numba itself refuses only a
    new array).  In a fresh process with an empty numba cache (so that every kernel a
    search reaches is compiled, and its signatures are known), check them all."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", _NRT_CHECK, "idm.search._kernels_minmax", "idm.surfaces._kernels",
                          "idm.texture._kernels"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "RETURNS AN ARRAY" not in out.stdout, out.stdout
    assert int(out.stdout.split("checked")[-1]) > 20, out.stdout


def _plane_solve(oz, dz, level, a, b, tol, slope=0.0):
    """``_solve`` for a vertical ray over a flat texture at ``level`` on a unit plane:
    g(t) = oz + t dz - level, a closed-form root (``slope``: the bound of |g'| given to
    the solve, 0: none)."""
    sp = np.zeros(geo.SP_SIZE)
    sp[0] = sp[1] = 1.0
    A = np.full((4, 4), level)
    ga, gb = oz + a * dz - level, oz + b * dz - level
    pad_g = 1e-12 * (abs(level) + 1.0)          # as minmax.prepare's pad_T
    return km._solve(geo.PLANE, sp, Texture(A, rec.BILINEAR, False), Ray(0.0, 0.0, oz, 0.0, 0.0, dz), a, b, ga, gb,
                     tol, pad_g, slope)[:2]


def test_root_solve_closes_on_an_exact_zero_in_two_evaluations():
    """g = 1/2 - t on [0, 1]: the first secant step lands exactly on the root, where g is
    exactly 0.  The solve then tries tol / 4 before it (g > 0 there) and stops: two
    evaluations, within tol / 8 of the root (bisecting from there took ~30 and ended
    tol / 4 .. tol / 2 from it)."""
    tol = 1e-9
    t, evals = _plane_solve(1.0, -1.0, 0.5, 0.0, 1.0, tol)
    assert evals == 2
    assert abs(t - 0.5) <= tol / 8 * (1 + 1e-6)


def test_root_solve_of_linear_g_is_within_half_the_tolerance():
    """Random linear g (flat texture, vertical ray): the answer is within tol / 2 of the
    closed-form root, whether or not a secant step hits an exact zero."""
    rng = np.random.default_rng(5)
    exact_zero = 0
    for _ in range(2000):
        level = rng.uniform(-1, 1)
        dz = -rng.uniform(0.1, 10)
        root = rng.uniform(-1, 1)
        oz = level - root * dz
        a, b = root - rng.uniform(1e-6, 1.0), root + rng.uniform(1e-6, 1.0)
        ga, gb = oz + a * dz - level, oz + b * dz - level
        if not (ga > 0.0 and gb < 0.0):
            continue
        tol = 10.0 ** rng.uniform(-12, -6)
        t, evals = _plane_solve(oz, dz, level, a, b, tol)
        r = (level - oz) / dz
        assert abs(t - r) <= tol / 2 + 4 * np.spacing(max(abs(a), abs(b))), (t, r, tol)
        exact_zero += evals <= 2
        # with the exact slope bound |g'| = |dz| as well
        t, evals = _plane_solve(oz, dz, level, a, b, tol, abs(dz) * (1 - 1e-12))
        assert abs(t - r) <= tol / 2 + 4 * np.spacing(max(abs(a), abs(b))), (t, r, tol)
    assert exact_zero > 100      # the exact-zero case does occur on such rays


def test_root_solve_finds_the_start_of_a_zero_stretch():
    """g reaches 0 and stays there (a ray lying on the flat top of a bilinear ramp): the
    far end's exact zero is not isolated, the trial before it is dropped, and the solve
    still finds where the stretch starts (closed form: the texel centre u = 5/8 where
    the ramp ends)."""
    sp = np.zeros(geo.SP_SIZE)
    sp[0] = sp[1] = 1.0
    A = np.array([[0.0, 0.0, 1.0, 1.0]] * 4)      # T = 0 .. ramp from u = 3/8 to 5/8 .. 1
    ox, oz = -0.1, 1.0                             # u = 0.4 + t at height 1
    tol = 1e-9
    g = lambda t: oz - rec.value(A, rec.BILINEAR, False, ox + t + 0.5, 0.5)
    a, b = 0.0, 0.5
    assert g(a) > 0.0 and g(b) == 0.0 and g(b - tol / 4) == 0.0
    t, evals = km._solve(geo.PLANE, sp, Texture(A, rec.BILINEAR, False), Ray(ox, 0.0, oz, 1.0, 0.0, 0.0), a, b,
                         g(a), g(b), tol, 1e-12 * 2.0, 0.0)[:2]     # (g' = 0 on the stretch: no positive slope bound)
    assert abs(t - 0.225) <= tol / 2 + 1e-15


def test_trace_batch_deals_every_ray_once_whatever_the_worker_count():
    """The search kernel deals chunks of rays round-robin to its workers: with 1, 2, 3 or
    more workers than chunks every ray is traced exactly once (outputs start as a
    sentinel) and the results are bit for bit the same."""
    from idm.search._kernels_minmax import CHUNK, Search, trace_batch
    from idm.tolerances import MAX_STEPS

    sc = idm.load_scene("fig13-cube").with_resolution(24, 23)      # 552 rays: 9 chunks, the last partial
    obj = sc.objects[0]
    p = minmax.prepare(obj)
    O, D = sc.camera.rays()
    o = np.ascontiguousarray(obj.transform.to_local(O))
    d = np.ascontiguousarray(obj.transform.vector_to_local(D))
    n = len(o)
    assert n % CHUNK and n // CHUNK >= 3
    runs = []
    for workers in (1, 2, 3, 50):
        out = [np.full(n, -7.0), np.full(n, -7.0), np.full(n, -7.0), np.full(n, 7, np.uint32),
               np.full(n, -7, np.int64)]
        trace_batch(p.kind, p.sp, p.texture, p.pyramid, p.pad_T, Search(1e-9, MAX_STEPS, False),
                    Rays(o, d, np.zeros(n), np.full(n, np.inf), np.zeros(n, np.int8)), workers, Results(*out))
        assert (out[4] >= 0).all() and not (out[0] == -7.0).any()
        runs.append(out)
    assert np.isfinite(runs[0][0]).sum() > 50
    for other in runs[1:]:
        for x, y in zip(runs[0], other):
            assert np.array_equal(x, y, equal_nan=True)


# --------------------------------------------------------------------------- cheap bounds

def test_fast_turns_is_libm_atan2_within_its_pad():
    """The search's libm-free angle (segment bounds only) against libm's atan2 / 2 pi:
    random directions at every scale, the octant edges, the tan 15 deg reduction edge,
    and the special values (which go to libm: same numbers, signed zeros included)."""
    from idm.tolerances import FAST_TURN_PAD

    n = 200_000
    a = RNG.uniform(-math.pi, math.pi, n)
    ys, xs = [np.sin(a)], [np.cos(a)]
    for scale in (1e-250, 1e-5, 1e5, 1e250):
        ys.append(RNG.normal(size=n // 10) * scale)
        xs.append(RNG.normal(size=n // 10) * scale)
    t15 = math.tan(math.pi / 12) * (1 + RNG.uniform(-1e-9, 1e-9, 2000))
    ys += [t15, -t15, np.ones(2000)]
    xs += [np.ones(2000), -np.ones(2000), t15]
    edge = np.array([0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-310, 1e308, -1e308, np.inf, -np.inf])
    ye, xe = np.meshgrid(edge, edge)
    ys.append(ye.ravel())
    xs.append(xe.ravel())
    y, x = np.concatenate(ys), np.concatenate(xs)
    got = np.array([geo.fast_turns(p, q) for p, q in zip(y, x)])
    ref = np.array([math.atan2(p, q) for p, q in zip(y, x)]) / geo.TWO_PI
    err = np.abs(got - ref)
    assert np.max(err) <= FAST_TURN_PAD, (np.max(err), np.argmax(err))
    assert np.max(err) > 0.0                       # it is an approximation, not libm again
    # where it defers to libm (zeros, subnormals, huge, infinite) it is libm's number
    k = len(y) - len(edge) ** 2
    np.testing.assert_array_equal(np.signbit(got[k:]), np.signbit(ref[k:]))


def test_solve_stops_within_half_the_tolerance_of_the_root_given_a_slope_bound():
    """``_solve`` with a proven bound of |g'| returns a trial point once |g| there is below
    slope * tol / 2.  On a sphere of constant height c, g = |X| - R - c has a closed-form
    root and |g'| = |X . d| / |X| is monotone along the ray, so its least value on the
    bracket is at an end: the answer is within tol / 2 of the closed form, in fewer
    evaluations than without the bound; an overstated bound (10^6 x) is caught, landing
    farther than tol / 2 from the root."""
    import math

    from idm.search import _kernels_minmax as km
    from idm.surfaces import Sphere
    from idm.surfaces import _kernels as geo
    from idm.texture._kernels import BILINEAR

    c = 0.1
    A = np.full((32, 64), c)
    kind, sp = geo.pack_surface(Sphere(1.0), c, c)
    rng = np.random.default_rng(5)
    worst, worst_over, ev_with, ev_without, n_cases, n_records = 0.0, 0.0, 0, 0, 0, 0
    while n_cases < 300:
        o = rng.normal(size=3)
        o *= 3.0 / np.linalg.norm(o)
        d = rng.normal(size=3) * 0.3 - o / 3.0
        d /= np.linalg.norm(d)
        q1, q0 = float(o @ d), float(o @ o) - (1.0 + c) ** 2
        disc = q1 * q1 - q0
        if disc <= 0.01:
            continue
        root = -q1 - math.sqrt(disc)        # the entering root (q1 < 0 here: cancellation-free)
        a = root - rng.uniform(1e-4, 0.05)
        b = root + min(rng.uniform(1e-4, 0.05), 0.5 * math.sqrt(disc))

        def slope_at(t):
            X = o + t * d
            return float(X @ d) / float(np.linalg.norm(X))

        sa, sb = slope_at(a), slope_at(b)
        if not (sa < 0 and sb < 0):
            continue
        n_cases += 1
        slope = min(-sa, -sb) * (1 - 1e-9)
        args = (kind, sp, Texture(A, BILINEAR, True), Ray(*o, *d))
        ga = km._g(*args, a)[0]
        gb = km._g(*args, b)[0]
        tol = 10.0 ** rng.uniform(-12, -7)
        t, n, *rec_t = km._solve(*args, a, b, ga, gb, tol, 1e-15, slope)
        t0, n0 = km._solve(*args, a, b, ga, gb, tol, 1e-15, 0.0)[:2]
        t_over = km._solve(*args, a, b, ga, gb, tol, 1e-15, 1e6 * slope)[0]
        if not math.isnan(rec_t[0]):        # a trial point's record is point_record's, bit for bit
            assert tuple(rec_t) == geo.point_record(kind, sp, *o, *d, t)
            n_records += 1
        slack = 4e-16 * 3.0                 # the closed form's own rounding
        worst = max(worst, (abs(t - root) - slack) / tol)
        worst_over = max(worst_over, abs(t_over - root) / tol)
        assert abs(t0 - root) <= 0.5 * tol + slack
        ev_with += n
        ev_without += n0
    assert worst <= 0.5
    assert ev_with < ev_without
    assert worst_over > 0.5       # the bound matters: an overstated one breaks the guarantee
    assert n_records > 100        # most solves end at a trial point, whose record comes back


def test_continuous_g_accepts_only_segments_off_the_axis_seam_and_domain_edges():
    """The any_hit shortcut's guard (``_continuous_g``): a segment whose longitudes sweep
    a whole turn (it passes the axis), that crosses the seam of a texture that does not
    wrap, or that leaves the domain (v outside [0, 1]; the plane's u too) is refused;
    any other is accepted, on every surface."""
    from idm.search._kernels_minmax import _continuous_g

    S, C, K, P = geo.SPHERE, geo.CYLINDER, geo.CONE, geo.PLANE
    # (kind, periodic, u_lo, u_len, v_lo, v_hi) -> expected
    cases = [
        ((S, True, 0.2, 0.1, 0.3, 0.4), True),
        ((S, True, 0.95, 0.1, -0.01, 1.01), True),      # the sphere's v never leaves its domain
        ((S, True, 0.0, 1.0, 0.9, 1.0), False),         # through the axis
        ((S, False, 0.95, 0.1, 0.3, 0.4), False),       # across a seam that does not wrap
        ((S, False, 0.5, 0.1, 0.3, 0.4), True),
        ((C, True, 0.95, 0.1, 0.2, 0.3), True),         # across a wrapping seam
        ((C, True, 0.2, 0.1, -1e-9, 0.3), False),       # past an open end
        ((C, True, 0.2, 0.1, 0.2, 1.0 + 1e-9), False),
        ((K, True, 0.2, 1.0, 0.2, 0.3), False),         # past the cone's axis
        ((K, True, 0.2, 0.5, 0.0, 1.0), True),
        ((P, False, 0.1, 0.5, 0.2, 0.3), True),
        ((P, False, -1e-9, 0.5, 0.2, 0.3), False),      # past the plane's edges
        ((P, False, 0.6, 0.5, 0.2, 0.3), False),
        ((P, False, 0.1, 0.5, 0.2, 1.5), False),
    ]
    for args, want in cases:
        assert bool(_continuous_g(*args)) is want, args
