"""Property tests (hypothesis) over the shared model: bounds and inverse maps over many decades."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from idm.texture.reconstruction import INTERPOLATIONS, cell_bounds, reconstruct
from idm.surfaces import Cone, Cylinder, Plane, Sphere

log_scale = st.floats(-3, 3).map(lambda e: 10.0 ** e)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), H=st.integers(1, 7), W=st.integers(1, 9),
       interp=st.sampled_from(INTERPOLATIONS), periodic=st.booleans(), amp=log_scale)
def test_cell_bounds_never_underestimate(seed, H, W, interp, periodic, amp):
    rng = np.random.default_rng(seed)
    A = amp * rng.normal(size=(H, W))
    lo, hi = cell_bounds(A, interp, periodic)
    u, v = rng.random(3000), rng.random(3000)
    val = reconstruct(A, u, v, interp, periodic)[0]
    j = np.floor(u * W - 0.5).astype(int)
    i = np.floor(v * H - 0.5).astype(int)
    c = np.mod(j, W) if periodic else j + 1
    slack = 8 * np.finfo(float).eps * amp * 16
    assert np.all(val >= lo[i + 1, c] - slack) and np.all(val <= hi[i + 1, c] + slack)


@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(["sphere", "cylinder", "cone", "plane"]), size=log_scale,
       seed=st.integers(0, 2**31))
def test_to_uvh_inverse_over_scales(kind, size, seed):
    rng = np.random.default_rng(seed)
    surf = {"sphere": lambda: Sphere(size), "cylinder": lambda: Cylinder(size, -size, size),
            "cone": lambda: Cone(30.0, size, 3 * size), "plane": lambda: Plane((size, 2 * size))}[kind]()
    u, v = rng.uniform(0, 0.999, 200), rng.uniform(0.02, 0.98, 200)
    h = rng.uniform(-0.3, 0.3, 200) * size * (0.5 if kind == "cone" else 1.0)
    x = surf.S(u, v) + h[:, None] * surf.N(u, v)
    u2, v2, h2 = surf.to_uvh(x)
    assert np.allclose(u2, u, atol=1e-11) and np.allclose(v2, v, atol=1e-11)
    assert np.allclose(h2, h, atol=1e-11 * size)
