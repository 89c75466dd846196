"""The render driver's per-pixel kernels (``idm._kernels_frame``): camera rays, light
directions, shading, and the lazily gathered hit rows of ``Hits.rows``."""

import math

import numba
import numpy as np
import pytest

import idm
from idm.hits import Hits
from idm.scene import Light
from idm.shading import shade


def _camera_scene(resolution=(37, 23), fov=41.0, eye=(0.3, -4.0, 1.2), look_at=(0.1, 0.2, -0.1), up=(0.1, 0.2, 1.0)):
    return idm.load_scene({"camera": {"eye": list(eye), "look_at": list(look_at), "up": list(up),
                                      "fov_y_deg": fov, "resolution": list(resolution)},
                           "objects": [{"surface": "sphere", "radius": 1.0}],
                           "lights": [{"kind": "point", "position": [3.0, -3.0, 3.0]},
                                      {"kind": "directional", "direction": [0.3, 1.0, -0.4], "intensity": 0.5}]})


def test_numpy_sums_rows_of_three_left_to_right():
    """The kernels replicate ``np.sum(a, axis=1)`` and ``np.linalg.norm(a, axis=-1)`` of (n, 3)
    rows as (a0 + a1) + a2: if numpy ever sums them otherwise, this fails first."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5000, 3)) * np.exp(rng.uniform(-20, 20, (5000, 3)))
    assert np.array_equal(np.sum(a, axis=1), (a[:, 0] + a[:, 1]) + a[:, 2])
    q = a * a
    assert np.array_equal(np.linalg.norm(a, axis=-1), np.sqrt((q[:, 0] + q[:, 1]) + q[:, 2]))


def test_camera_rays_are_the_pinhole_directions():
    """Each ray leaves the eye through its pixel centre: in the camera's frame its direction is
    (sx, sy, 1) / |(sx, sy, 1)| with sx = (2 (x + 1/2) / W - 1) tan(fov/2) W / H and
    sy = (1 - 2 (y + 1/2) / H) tan(fov/2), row-major from the top-left pixel."""
    sc = _camera_scene()
    cam = sc.camera
    W, H = cam.resolution
    o, d = cam.rays()
    assert o.shape == d.shape == (W * H, 3)
    assert np.all(o == cam.eye)
    y, x = np.divmod(np.arange(W * H), W)
    th = math.tan(math.radians(cam.fov_y_deg) / 2)
    sx = (2 * (x + 0.5) / W - 1) * th * W / H
    sy = (1 - 2 * (y + 0.5) / H) * th
    basis = np.stack([cam.right, cam.true_up, cam.forward])
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-15)
    local = d @ basis.T                          # (d . right, d . true_up, d . forward)
    expect = np.stack([sx, sy, np.ones_like(sx)], axis=1)
    expect /= np.sqrt(np.sum(expect ** 2, axis=1))[:, None]
    np.testing.assert_allclose(local, expect, rtol=0, atol=4e-16)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=0, atol=3e-16)
    assert local[0, 0] < 0 < local[0, 1] and local[-1, 0] > 0 > local[-1, 1]    # top-left first


def test_camera_rays_equal_pixel_directions_and_the_numpy_formula():
    """``rays`` and ``pixel_directions`` (any shape, sub-pixel positions) give the numbers of
    the numpy expression of the pinhole formula bit for bit, for 1 and 2 threads."""
    sc = _camera_scene(resolution=(64, 48), fov=28.0)
    cam = sc.camera
    W, H = cam.resolution
    y, x = np.mgrid[0:H, 0:W]
    th = math.tan(math.radians(cam.fov_y_deg) / 2)

    def numpy_dirs(x, y):
        sx = (2 * (np.asarray(x, np.float64) + 0.5) / W - 1) * th * W / H
        sy = (1 - 2 * (np.asarray(y, np.float64) + 0.5) / H) * th
        d = cam.forward + sx[..., None] * cam.right + sy[..., None] * cam.true_up
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    ref = numpy_dirs(x.ravel(), y.ravel())
    prev = numba.get_num_threads()
    try:
        for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(threads)
            assert cam.rays()[1].tobytes() == ref.tobytes()
    finally:
        numba.set_num_threads(prev)
    assert cam.pixel_directions(x, y).tobytes() == ref.reshape(H, W, 3).tobytes()
    rng = np.random.default_rng(0)
    px, py = rng.uniform(-1, W + 1, (7, 5)), rng.uniform(-1, H + 1, (7, 5))
    assert cam.pixel_directions(px, py).tobytes() == numpy_dirs(px, py).tobytes()
    one = cam.pixel_directions(3.25, 7.5)
    assert one.shape == (3,) and one.tobytes() == numpy_dirs(np.array(3.25), np.array(7.5)).tobytes()


def test_point_light_directions():
    """``towards`` a point light: unit directions that reach the light after ``dist``, the same
    numbers as the numpy expression; a point on the light gives NaN, distance 0."""
    light = Light("point", np.array([1.5, -2.0, 3.25]), 1.0)
    rng = np.random.default_rng(1)
    p = rng.uniform(-3, 3, (300, 3))
    p[17] = light.vector
    d, dist = light.towards(p)
    ok = np.arange(300) != 17
    np.testing.assert_allclose(p[ok] + dist[ok, None] * d[ok], np.broadcast_to(light.vector, (299, 3)),
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(d[ok], axis=1), 1.0, rtol=0, atol=3e-16)
    assert dist[17] == 0 and np.all(np.isnan(d[17]))
    v = light.vector - p
    n = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore"):
        assert d.tobytes() == (v / n[:, None]).tobytes() and dist.tobytes() == n.tobytes()
    one_d, one_dist = light.towards(p[3])
    assert one_d.shape == (3,) and one_d.tobytes() == d[3].tobytes() and one_dist == dist[3]
    sun = Light("directional", np.array([0.0, 0.0, -2.0]), 1.0)
    sd, sdist = sun.towards(p)
    assert np.all(sd == [0.0, 0.0, 1.0]) and np.all(np.isinf(sdist))


def _direct_shade(scene, hit, normals, directions, points, obj, shadow):
    """The documented shading formula, one pixel at a time in Python floats."""
    out = np.empty((len(hit), 3))
    for r in range(len(hit)):
        if not hit[r]:
            out[r] = scene.background
            continue
        n = [float(c) for c in normals[r]]
        if n[0] * directions[r, 0] + n[1] * directions[r, 1] + n[2] * directions[r, 2] > 0:
            n = [-c for c in n]
        total = scene.ambient
        for k, light in enumerate(scene.lights):
            if light.kind == "point":
                v = [float(light.vector[i] - points[r, i]) for i in range(3)]
                length = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                l_dir = [c / length if length > 0 else math.nan for c in v]
            else:
                l_dir = [float(c) for c in -light.vector / np.linalg.norm(light.vector)]   # -normalize(direction)
            lam = n[0] * l_dir[0] + n[1] * l_dir[1] + n[2] * l_dir[2]
            lam = 0.0 if math.isnan(lam) else max(0.0, lam)
            total += light.intensity * lam * (0.0 if shadow[r, k] else 1.0)
        out[r] = scene.objects[obj[r]].albedo * total
    return out


def test_shade_is_the_documented_formula():
    """Two-sided Lambert with ambient, a point and a directional light, shadows, the
    background on misses and a NaN normal (lambert 0), against a per-pixel evaluation; also
    with a shading-normal override and for 1 and 2 threads."""
    sc = idm.load_scene({"camera": {"eye": [0, -4, 1], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                    "resolution": [40, 30]},
                         "objects": [{"surface": "sphere", "radius": 1.0, "albedo": [0.9, 0.5, 0.2]},
                                     {"surface": "plane", "size": [4.0, 4.0], "translate": [0, 0, -1.2],
                                      "albedo": [0.3, 0.7, 0.6]}],
                         "lights": [{"kind": "point", "position": [2.0, -3.0, 3.0], "intensity": 0.8},
                                    {"kind": "directional", "direction": [0.3, 1.0, -0.4], "intensity": 0.5}],
                         "render": {"ambient": 0.15, "background": [0.05, 0.1, 0.2]}})
    n = 1200
    rng = np.random.default_rng(7)
    hits = Hits.empty(n)
    hits.hit[:] = rng.random(n) < 0.7
    hits.object_id[hits.hit] = rng.integers(0, 2, int(hits.hit.sum()))
    normals = rng.standard_normal((n, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    hits.shading_normal[hits.hit] = normals[hits.hit]
    hits.position[hits.hit] = rng.uniform(-1.5, 1.5, (int(hits.hit.sum()), 3))
    first = np.flatnonzero(hits.hit)[:2]
    hits.shading_normal[first[0]] = np.nan                      # a NaN normal: only the ambient term
    hits.position[first[1]] = sc.lights[0].vector               # on the point light: NaN direction
    directions = rng.standard_normal((n, 3))
    shadow = rng.random((n, 2)) < 0.3
    want = _direct_shade(sc, hits.hit, hits.shading_normal, directions, hits.position, hits.object_id, shadow)
    prev = numba.get_num_threads()
    try:
        for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(threads)
            got = shade(sc, hits, directions, shadow)
            assert got.tobytes() == want.tobytes()
    finally:
        numba.set_num_threads(prev)
    r0 = first[0]
    np.testing.assert_array_equal(got[r0], sc.objects[hits.object_id[r0]].albedo * sc.ambient)
    assert np.all(got[~hits.hit] == sc.background)
    lit = hits.hit & ~shadow.any(axis=1)
    assert np.any(got[lit] > got[lit] * 0 + sc.ambient)           # some light arrives
    other = -hits.shading_normal
    want2 = _direct_shade(sc, hits.hit, other, directions, hits.position, hits.object_id, shadow)
    assert shade(sc, hits, directions, shadow, shading_normal=other).tobytes() == want2.tobytes()


def test_hit_rows_gather_lazily():
    h = Hits.empty(10)
    h.hit[::3] = True
    h.t[::3] = np.arange(4.0)
    h.position[:] = np.arange(30.0).reshape(10, 3)
    rows = np.flatnonzero(h.hit)
    lazy, full = h.rows(rows), h.take(rows)
    assert isinstance(lazy, Hits) and len(lazy) == 4
    assert "uv" not in vars(lazy) and "position" not in vars(lazy)
    np.testing.assert_array_equal(lazy.position, full.position)
    assert "position" in vars(lazy) and "uv" not in vars(lazy)
    from dataclasses import fields
    for f in fields(Hits):
        np.testing.assert_array_equal(getattr(lazy, f.name), getattr(full, f.name))
    assert "bound" not in vars(h.rows(rows)) and h.rows(rows).uncertain.shape == (4,)


def test_leaving_sense_is_the_side_of_the_light():
    """+1 where the light lies on the normal's side (n . l >= 0, a zero counting +1), else -1
    (a NaN normal: -1), for 1 and 2 threads."""
    from idm.search.render import _leaving_sense

    rng = np.random.default_rng(5)
    n, l_dir = rng.standard_normal((700, 3)), rng.standard_normal((700, 3))
    l_dir[:50] = np.cross(n[:50], rng.standard_normal((50, 3)))      # near-perpendicular
    n[50] = [1.0, 0.0, 0.0]
    l_dir[50] = [0.0, 1.0, 0.0]                                       # exactly 0: +1
    n[51] = np.nan
    want = np.array([1 if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] >= 0 else -1 for a, b in zip(n, l_dir)], np.int8)
    assert want[50] == 1 and want[51] == -1 and set(want) == {-1, 1}
    prev = numba.get_num_threads()
    try:
        for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(threads)
            got = _leaving_sense(n, l_dir)
            assert got.dtype == np.int8 and np.array_equal(got, want)
    finally:
        numba.set_num_threads(prev)
