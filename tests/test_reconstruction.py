"""Reconstructions: interpolation, analytic derivatives, wrap/clamp rules, conservative cell bounds."""

import numpy as np
import pytest

from idm.texture.reconstruction import INTERPOLATIONS, cell_bounds, reconstruct

RNG = np.random.default_rng(1234)
A = RNG.random((6, 10))


@pytest.mark.parametrize("interp", INTERPOLATIONS)
def test_reconstruct_interpolates_samples(interp):
    H, W = A.shape
    i, j = np.mgrid[0:H, 0:W]
    val, _, _ = reconstruct(A, (j + 0.5) / W, (i + 0.5) / H, interp, periodic_u=True)
    assert np.allclose(val, A, atol=1e-14)


@pytest.mark.parametrize("interp", INTERPOLATIONS)
@pytest.mark.parametrize("periodic", [True, False])
def test_reconstruct_derivatives_match_finite_differences(interp, periodic):
    u, v = RNG.random(2000), RNG.random(2000)
    val, du, dv = reconstruct(A, u, v, interp, periodic)
    h = 1e-7
    fu = (reconstruct(A, u + h, v, interp, periodic)[0] - reconstruct(A, u - h, v, interp, periodic)[0]) / (2 * h)
    fv = (reconstruct(A, u, v + h, interp, periodic)[0] - reconstruct(A, u, v - h, interp, periodic)[0]) / (2 * h)
    # a central difference straddling a crease (cell edge, midpoint4 diagonal) disagrees: allow those few
    ok_u = np.abs(fu - du) <= 1e-5 * (1 + np.abs(du))
    ok_v = np.abs(fv - dv) <= 1e-5 * (1 + np.abs(dv))
    assert ok_u.mean() > 0.99 and ok_v.mean() > 0.99


@pytest.mark.parametrize("interp", INTERPOLATIONS)
def test_reconstruct_continuous_across_cell_edges(interp):
    H, W = A.shape
    v = RNG.random(200)
    for j in range(W):
        x = (j + 0.5) / W
        left = reconstruct(A, np.full_like(v, x - 1e-12), v, interp)[0]
        right = reconstruct(A, np.full_like(v, x + 1e-12), v, interp)[0]
        assert np.allclose(left, right, atol=1e-9)


@pytest.mark.parametrize("interp", INTERPOLATIONS)
def test_reconstruct_periodic_wrap_and_plane_clamp(interp):
    u, v = RNG.random(100), RNG.random(100)
    assert np.allclose(reconstruct(A, u, v, interp, True)[0], reconstruct(A, u + 1.0, v, interp, True)[0], atol=1e-12)
    if interp == "bicubic":
        return  # the Catmull-Rom stencil still reaches column 1 near the edge: not constant there
    # clamped: within half a texel of the edge the value along u is constant
    H, W = A.shape
    edge = reconstruct(A, np.full(100, 0.0), v, interp, False)
    inner = reconstruct(A, np.full(100, 0.49 / W), v, interp, False)
    assert np.allclose(edge[0], inner[0], atol=1e-14) and np.allclose(edge[1], 0.0)


@pytest.mark.parametrize("interp", INTERPOLATIONS)
def test_reconstruct_reproduces_linear_data(interp):
    H, W = 8, 12
    i, j = np.mgrid[0:H, 0:W]
    L = 0.3 * (j + 0.5) / W - 0.7 * (i + 0.5) / H + 0.1
    # inside the region where every stencil is in range (bicubic needs one more sample each side)
    u = RNG.uniform(2.5 / W, 1 - 2.5 / W, 500)
    v = RNG.uniform(2.5 / H, 1 - 2.5 / H, 500)
    val, du, dv = reconstruct(L, u, v, interp, periodic_u=False)
    assert np.allclose(val, 0.3 * u - 0.7 * v + 0.1, atol=1e-13)
    assert np.allclose(du, 0.3, atol=1e-12) and np.allclose(dv, -0.7, atol=1e-12)


@pytest.mark.parametrize("interp", INTERPOLATIONS)
@pytest.mark.parametrize("periodic", [True, False])
def test_cell_bounds_contain_reconstruction(interp, periodic):
    H, W = A.shape
    lo, hi = cell_bounds(A, interp, periodic)
    assert lo.shape == (H + 1, W if periodic else W + 1)
    u, v = RNG.random(50000), RNG.random(50000)
    val = reconstruct(A, u, v, interp, periodic)[0]
    j = np.floor(u * W - 0.5).astype(int)
    i = np.floor(v * H - 0.5).astype(int)
    c = np.mod(j, W) if periodic else j + 1
    assert np.all(val >= lo[i + 1, c] - 1e-15) and np.all(val <= hi[i + 1, c] + 1e-15)


def test_bicubic_overshoots_samples_but_not_its_bounds():
    # a step: Catmull-Rom rings beyond [0, 1]; the per-cell bound must cover it (will always be >= the true max)
    S = np.zeros((4, 8))
    S[:, 4:] = 1.0
    u = np.linspace(0, 1, 4001)
    v = np.full_like(u, 0.5)
    val = reconstruct(S, u, v, "bicubic", True)[0]
    assert val.max() > 1.0 + 1e-3 and val.min() < -1e-3
    lo, hi = cell_bounds(S, "bicubic", True)
    assert hi.max() >= val.max() and lo.min() <= val.min()


@pytest.mark.parametrize("interp", INTERPOLATIONS)
@pytest.mark.parametrize("periodic", [True, False])
def test_cell_bounds_in_blocks_are_the_bounds_of_one_block(interp, periodic):
    """Blocks of rows (one row each, a few, or the whole texture at once) give the same
    numbers, and the minmax pyramid built from the blocks is the one built from the whole."""
    from idm.search import minmax
    from idm.texture import HeightTexture
    from idm.texture.reconstruction import cell_bound_blocks

    A = np.random.default_rng(7).normal(size=(37, 53))

    def whole(block):
        parts = list(cell_bound_blocks(A, interp, periodic, block_elements=block))
        assert [p[0] for p in parts] == sorted(p[0] for p in parts) and parts[-1][1] == A.shape[0] + 1
        return np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts])

    one = whole(10**9)
    for block in (1, 54 * 5, 54 * 11 + 3):
        lo, hi = whole(block)
        assert np.array_equal(lo, one[0]) and np.array_equal(hi, one[1])
    tex = HeightTexture(A, interpolation=interp, periodic_u=periodic)
    (lo, hi, off, rows, cols), t_min, t_max = minmax._texture_pyramid(tex)
    ref = minmax.build_pyramid(*one)
    for a, b in zip((lo, hi, off, rows, cols), ref):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert (t_min, t_max) == (float(one[0].min()), float(one[1].max()))


def test_float32_outward_rounding_of_the_pyramid_kernel_is_outward_float32():
    """The kernel's float32 rounding (``_down32`` / ``_up32``) gives ``outward_float32``'s
    numbers, signed zeros included, on edge values: zeros, subnormals, powers of two and
    their neighbours, float32's largest and beyond, infinities."""
    import numba

    from idm.search.minmax import outward_float32
    from idm.texture import _kernels as K

    @numba.njit
    def both(x, lo, hi):
        for i in range(x.size):
            lo[i] = K._down32(x[i])
            hi[i] = K._up32(x[i])

    f32max = float(np.finfo(np.float32).max)
    special = [0.0, -0.0, 2.0 ** -149, -2.0 ** -149, 2.0 ** -150, -2.0 ** -150, 2.0 ** -126, -2.0 ** -126,
               f32max, -f32max, 3.5e38, -3.5e38, 1e39, -1e39, np.inf, -np.inf, 0.1, -0.1]
    near = [s * 2.0 ** e * (1 + d) for e in range(-160, 130, 7) for s in (1, -1)
            for d in (0, 1e-9, -1e-9, 2 ** -24, -2 ** -24, 2 ** -25, 3 * 2 ** -25)]
    rng = np.random.default_rng(3)
    x = np.concatenate([special, near, rng.normal(size=5000) * 10.0 ** rng.uniform(-45, 39, 5000)])
    lo, hi = np.empty(x.size, np.float32), np.empty(x.size, np.float32)
    both(x, lo, hi)
    rlo, rhi = outward_float32(x, x)
    assert np.array_equal(lo, rlo) and np.array_equal(hi, rhi)
    assert np.array_equal(np.signbit(lo), np.signbit(rlo)) and np.array_equal(np.signbit(hi), np.signbit(rhi))
    assert np.all(lo.astype(np.float64) <= x) and np.all(hi.astype(np.float64) >= x)
