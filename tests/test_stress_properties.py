"""Property tests over random scenes and rays (hypothesis): both methods give finite,
repeatable outputs, and minmax agrees with the brute-force oracle.  Parameters span
many decades (object scale 1e-3 .. 1e3, anisotropic, heights 1e-5 .. 0.6 of the
size, 3 .. 24 texels a side); a failing example is printed by hypothesis.

The paper method's *accuracy* is deliberately not a property: its final step takes
the ray as a straight chord in (u, v, h) across a texel, and in coarse textures
hypothesis finds rays within a few dozen examples that the chord misses or hits
late (e.g. a silhouette ray on a 15 x 3 texture, whose height is far from linear
in t across one texel).  That is measured by ``idm-harness stress`` and the
per-case tables, and asserted only on fine textures in ``test_paper.py``.
"""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import idm
from harness import stress as S

SURFACES = ("sphere", "cylinder", "cone", "plane")


@st.composite
def scenes_and_rays(draw):
    surface = draw(st.sampled_from(SURFACES))
    seed = draw(st.integers(0, 2 ** 16))
    W = draw(st.integers(4, 24))
    Hh = draw(st.integers(3, 16))
    height = 10.0 ** draw(st.floats(-5.0, np.log10(0.6)))
    interp = draw(st.sampled_from(("bilinear", "midpoint4", "bicubic")))
    scale = 10.0 ** draw(st.floats(-3.0, 3.0))
    aniso = [10.0 ** draw(st.floats(-0.3, 0.3)) for _ in range(3)]
    rot = [draw(st.floats(-180.0, 180.0)) for _ in range(3)]
    geo = {"sphere": {"radius": 1.0}, "cylinder": {"radius": 0.8, "z_min": -1.0, "z_max": 1.0},
           "cone": {"half_angle_deg": 30.0, "z_min": 0.5, "z_max": 1.5}, "plane": {"size": [2.0, 2.0]}}[surface]
    if surface == "cone":
        height = min(height, 0.25)
    obj = {"surface": surface, **geo, "scale": [scale * a for a in aniso], "rotate_deg": rot,
           "displacement": {"texture": "noise", "params": {"size": [W, Hh], "seed": seed, "smooth": 1},
                            "scale": height, "offset": -0.5 * height, "interpolation": interp}}
    sc = idm.load_scene({"camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0]}, "objects": [obj]})
    rng = np.random.default_rng(seed)
    n = 24
    c, r = sc.objects[0].world_bounding_ball()
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = rng.normal(size=(n, 3))
    p -= np.sum(p * d, axis=1, keepdims=True) * d
    p *= (r * rng.uniform(0, 1.0, n) / np.linalg.norm(p, axis=1))[:, None]
    o = c + p - 2.5 * r * d
    case = S.StressCase("random", f"{surface} {interp} scale {scale:.3g} height {height:.3g}", sc, o, d,
                        bf_step_texels=1 / 32)
    return case


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(scenes_and_rays())
def test_stress_random_scenes_finite_repeatable_and_minmax_exact(case):
    r = S.run_case(case, methods=("paper", "minmax"))
    for m in ("paper", "minmax"):
        x = r.methods[m]
        assert x.finite and x.repeat, (m, case.description, x.problems)
    mm = r.methods["minmax"].counts
    assert mm["miss"] + mm["false"] + mm["early"] + mm["late"] + mm["approx"] == 0, (case.description,
                                                                                   r.methods["minmax"].worst)

