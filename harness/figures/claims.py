"""The paper's claims, each quoted and measured (``CLAIMS``).

A claim belongs to one panel (it is measured when that panel is selected) and its
``measure(ctx, result)`` returns ``{"measurement": text, "numbers": {...},
"verdict": "holds" | "does not hold" | "holds in part", "criterion": text}``.
Timings are medians of a few repeats in one process, side by side; the machine may
be shared, so only the ratios are meant to be read.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from idm.hits import BUDGET_EXHAUSTED

from . import normals as NM

REPEATS = 5
# Every timed engine runs on one numba thread: steadier on a shared machine, and like for like
# against the single-threaded numpy oracle.
TIMING_THREADS = 1
TIMING_RESOLUTION = (128, 128)
# texture sizes (N x N) of the constant-time claim: Figure 13's height function resampled
# (``harness.sweep.measure.build_scene``, as the sweep's texture series)
CONSTANT_TIME_SIZES = (64, 128, 256, 512, 1024, 2048)
CONSTANT_TIME_RESOLUTION = (64, 64)
# "constant time": every ray's work within this factor of the median ray's, at one resolution
CONSTANT_SPREAD = 2.0
ORACLE_RAYS = 64          # per side: the brute-force claim casts ORACLE_RAYS^2 camera rays
FLAT_FACE_POINTS = 200_000
ORACLE_REPEATS = 3


@dataclass
class Claim:
    key: str
    quote: str
    section: str
    panel: str                # Panel.key it is measured with
    measure: object           # measure(ctx, panel_result) -> dict


def _res(ctx, default):
    """The claim's camera resolution: ``default``, or the gallery's resolution where smaller."""
    if ctx.resolution is None:
        return default
    return (min(default[0], ctx.resolution[0]), min(default[1], ctx.resolution[1]))


def _median_ray_time(role, engine, scene):
    """(Median over REPEATS renders of the ray time (primary + attributes + shadow), seconds; the frame)."""
    from .. import service

    r = service.render(role, scene, engine=engine, options={"threads": TIMING_THREADS}, repeats=REPEATS,
                       warm_up=True, measure_memory=False)
    times = [t["trace"] + t.get("attributes", 0.0) + t["shadow"] for t in r.phases]
    return float(np.median(times)), r.frame


def _median_first_hits(engine, o, d, repeats):
    """(median seconds of ``repeats`` calls of ``engine.first_hits`` on the rays, the last hits)."""
    n = len(o)
    times, hits = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        hits = engine.first_hits(o, d, np.zeros(n), np.full(n, np.inf))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), hits


def _timings(ctx):
    """Ray times of minmax, paper and bump on the spike and the cube scenes (shared by two claims)."""
    if getattr(ctx, "_claim_timings", None) is None:
        res = _res(ctx, TIMING_RESOLUTION)
        out = {}
        for name in ("fig6-spikes", "fig13-cube"):
            scene = ctx.scene(name, resolution=res)
            out[name] = {}
            for eng in ("minmax", "paper", "bump"):
                ctx.step(f"claims: timing {eng} on {name}")
                t, frame = _median_ray_time("bump" if eng == "bump" else "idm", eng, scene)
                out[name][eng] = {"ray_seconds": t, "rays": int(frame.stats["rays_cast"]),
                                  "us_per_ray": 1e6 * t / max(frame.stats["rays_cast"], 1),
                                  "steps_mean": float(frame.stats["steps_mean"])}
        out["resolution"] = list(res)
        ctx._claim_timings = out
    return ctx._claim_timings


def measure_speed(ctx, result):
    tm = _timings(ctx)
    nums, parts = {"resolution": tm["resolution"], "repeats": REPEATS}, []
    ratios = []
    for name in ("fig6-spikes", "fig13-cube"):
        b = tm[name]["bump"]["ray_seconds"]
        for m in ("minmax", "paper"):
            r = tm[name][m]["ray_seconds"] / b
            ratios.append(r)
            nums[f"{name}.{m}_over_bump"] = r
        nums[f"{name}.us_per_ray"] = {e: tm[name][e]["us_per_ray"] for e in ("minmax", "paper", "bump")}
        parts.append(f"{name}: minmax {nums[f'{name}.minmax_over_bump']:.1f}×, paper "
                     f"{nums[f'{name}.paper_over_bump']:.1f}× the bump renderer's ray time "
                     f"({tm[name]['bump']['us_per_ray']:.3g} µs per ray for bump)")
    verdict = "holds" if min(ratios) >= 10 else "does not hold" if max(ratios) < 10 else "holds in part"
    return {"measurement": "; ".join(parts) + f" ({tm['resolution'][0]}×{tm['resolution'][1]} camera rays plus "
            f"shadow rays, median of {REPEATS}, same process, one thread each; both renderers are numba-compiled).",
            "numbers": nums, "verdict": verdict,
            "criterion": "holds if IDM's ray time is ≥ 10× bump mapping's on every scene and method"}


def measure_mip(ctx, result):
    tm = _timings(ctx)
    nums, parts, faster = {"resolution": tm["resolution"]}, [], []
    for name in ("fig6-spikes", "fig13-cube"):
        r = tm[name]["paper"]["ray_seconds"] / tm[name]["minmax"]["ray_seconds"]
        nums[f"{name}.paper_over_minmax_time"] = r
        nums[f"{name}.steps_mean"] = {m: tm[name][m]["steps_mean"] for m in ("minmax", "paper")}
        faster.append(r)
        parts.append(f"{name}: the paper's method takes {r:.2f}× minmax's ray time")
    rows = {row["engine"]: row["comparison"].metrics for row in result.comparisons}
    q = {}
    for eng in ("minmax", "paper"):
        if eng in rows:
            q[eng] = {k: rows[eng][k] for k in ("position_error_texels_p99", "coverage_mismatch",
                                                 "shadow_mismatch", "image_psnr")}
    nums["quality_fig6_spikes"] = q
    better_q = ("minmax" in q and "paper" in q
                and q["minmax"]["position_error_texels_p99"] <= q["paper"]["position_error_texels_p99"])
    if better_q:
        parts.append(f"on Figure 6a's scene minmax's position error p99 is "
                     f"{q['minmax']['position_error_texels_p99']:.3g} texels against the paper's "
                     f"{q['paper']['position_error_texels_p99']:.3g}")
    speed = min(faster) >= 2.0
    verdict = "holds" if speed and better_q else "holds in part" if (max(faster) >= 2.0 or better_q) else \
        "does not hold"
    return {"measurement": "; ".join(parts) + ". minmax is a min-max pyramid over the texture's cells: the "
            "MIP-map-like structure the paper anticipates.", "numbers": nums, "verdict": verdict,
            "criterion": "holds if minmax (the pyramid) is ≥ 2× faster on both scenes and no less accurate "
                         "against the reference"}


def measure_constant_time(ctx, result):
    from ..engines import get_engine
    from ..sweep.measure import build_scene

    res = _res(ctx, CONSTANT_TIME_RESOLUTION)
    table, fits, step_fits = [], {}, {}
    for m in ("minmax", "paper"):
        xs, ys = [], []
        for size in CONSTANT_TIME_SIZES:
            ctx.step(f"claims: {m} at texture {size}x{size}")
            scene = build_scene({"scene": "fig13-cube", "resolution": list(res), "texture_size": size})
            eng = get_engine(m)(scene, threads=TIMING_THREADS)
            o, d = scene.camera.rays()
            n = len(o)
            times = []
            for _ in range(REPEATS):
                t0 = time.perf_counter()
                hits = eng.first_hits(o, d, np.zeros(n), np.full(n, np.inf))
                times.append(time.perf_counter() - t0 - eng.last_phases.get("attributes", 0.0))
            st = hits.steps[hits.hit]
            us = 1e6 * float(np.median(times)) / n
            table.append({"method": m, "texture": f"{size}x{size}", "us_per_ray": us,
                          "steps_median": float(np.median(st)), "steps_p99": float(np.percentile(st, 99)),
                          "steps_max": float(st.max()),
                          "budget_exhausted": int(np.count_nonzero(hits.flags & BUDGET_EXHAUSTED))})
            xs.append(size * size)
            ys.append(us)
        fits[m] = float(np.polyfit(np.log(xs), np.log(ys), 1)[0])
        rows_m = [r for r in table if r["method"] == m]
        step_fits[m] = float(np.polyfit(np.log(xs), np.log([r["steps_median"] for r in rows_m]), 1)[0])
    by = {m: [r for r in table if r["method"] == m] for m in ("minmax", "paper")}
    spread = {m: max(r["steps_max"] / max(r["steps_median"], 1.0) for r in by[m]) for m in by}
    growth = {m: by[m][-1]["us_per_ray"] / by[m][0]["us_per_ray"] for m in by}
    lo, hi = CONSTANT_TIME_SIZES[0], CONSTANT_TIME_SIZES[-1]
    text = "; ".join(f"{m}: per-ray time grows {growth[m]:.2f}× from {lo}² to {hi}² "
                     f"texels (≈ N^{fits[m]:.2f} in the texel count N; its median work, steps, ≈ N^"
                     f"{step_fits[m]:.2f}), and at one size the work of single rays "
                     f"varies up to {spread[m]:.0f}× the median" for m in by)
    exhausted = sum(r["budget_exhausted"] for r in table)
    text += f"; {exhausted} rays stopped at the step budget"
    if exhausted:
        verdict = "does not hold"
    elif max(spread.values()) <= CONSTANT_SPREAD:
        verdict = "holds"
    else:
        verdict = "holds in part"
    return {"measurement": text + f" ({res[0]}×{res[1]} camera rays of the Figure 13 view, its height function "
            f"resampled at each size; one thread, median of {REPEATS}).",
            "numbers": {"table": table, "exponent": fits, "steps_exponent": step_fits,
                        "max_over_median_steps": spread,
                        "budget_exhausted": exhausted},
            "verdict": verdict,
            "criterion": f"holds if at each resolution every ray's work is within {CONSTANT_SPREAD:g}× the median "
                         "(one time per resolution); in part if every ray terminates but the work varies more "
                         "from ray to ray; does not hold if some ray runs out of the step budget"}


def _flat_face_points(shape, n=FLAT_FACE_POINTS, seed=0):
    """Area-uniform random (u, v) on the sphere, kept where the cell is inside a flat face."""
    from .panels import on_flat_face

    rng = np.random.default_rng(seed)
    u = rng.random(n)
    v = np.arcsin(rng.uniform(-1.0, 1.0, n)) / np.pi + 0.5
    keep = on_flat_face(u, v, shape)
    return u[keep], v[keep]


def _cube_exact(u, v, h=0.62, R=1.0):
    """Exact T, T_u, T_v of the cube height function T = h / |N_k| - R."""
    N, Nu, Nv = NM.sphere_frame(u, v)
    k, sign, _ = NM.cube_face(u, v)
    nk = np.take_along_axis(N, k[..., None], axis=-1)[..., 0]
    nku = np.take_along_axis(Nu, k[..., None], axis=-1)[..., 0]
    nkv = np.take_along_axis(Nv, k[..., None], axis=-1)[..., 0]
    a = np.abs(nk)
    return h / a - R, -h * sign * nku / a ** 2, -h * sign * nkv / a ** 2


def measure_bending(ctx, result):
    from idm.surfaces import Sphere
    from idm.texture import HeightTexture

    scene = ctx.scene("fig13-cube")
    obj = scene.objects[0]
    samples = obj.texture.heights
    u, v = _flat_face_points(samples.shape)
    exact = NM.cube_normal(u, v)
    sph = Sphere(obj.surface.radius)
    nums = {"points": int(len(u))}
    for interp in ("bilinear", "midpoint4", "bicubic"):
        T, Tu, Tv = HeightTexture(samples, interpolation=interp).evaluate(u, v)
        g = NM.angle_deg(sph.geometric_normal(u, v, T, Tu, Tv), exact)
        b = NM.angle_deg(sph.blinn_normal(u, v, Tu, Tv), exact)
        nums[interp] = {"geometric_median_deg": float(np.median(g)), "geometric_p99_deg": float(np.percentile(g, 99)),
                        "geometric_max_deg": float(g.max()), "blinn_median_deg": float(np.median(b)),
                        "blinn_p99_deg": float(np.percentile(b, 99)), "blinn_max_deg": float(b.max())}
    T, Tu, Tv = _cube_exact(u, v, R=obj.surface.radius)
    be = NM.angle_deg(sph.blinn_normal(u, v, Tu, Tv), exact)
    nums["blinn_exact_derivatives"] = {"median_deg": float(np.median(be)), "max_deg": float(be.max())}
    nums["rendered_flat_face_pixels"] = result.data.get("normal_errors", {})
    bl, bc = nums["bilinear"], nums["bicubic"]
    text = (f"On {len(u)} random points of Figure 13's flat faces (cells whose 4 × 4 samples lie on one face): the "
            f"exact normal of the bilinear surface is off the cube's face normal by median "
            f"{bl['geometric_median_deg']:.3g}° (max {bl['geometric_max_deg']:.3g}°), of the bicubic one by "
            f"{bc['geometric_median_deg']:.3g}° (max {bc['geometric_max_deg']:.3g}°), midpoint4 "
            f"{nums['midpoint4']['geometric_median_deg']:.3g}°. Blinn's normal, which the image is shaded "
            f"with, is off by median {bl['blinn_median_deg']:.3g}° (max {bl['blinn_max_deg']:.3g}°) with "
            f"bilinear, {bc['blinn_median_deg']:.3g}° (max {bc['blinn_max_deg']:.3g}°) with bicubic, and "
            f"{nums['blinn_exact_derivatives']['median_deg']:.3g}° (max "
            f"{nums['blinn_exact_derivatives']['max_deg']:.3g}°) even with the exact derivatives: a smooth, "
            f"systematic tilt across each face")
    rp = nums["rendered_flat_face_pixels"]
    if {"geo-bilinear", "blinn-bilinear", "geo-bicubic"} <= set(rp):
        text += (f". In the rendered Figure 13 ({rp['blinn-bilinear']['pixels']} flat-face pixels) the shading "
                 f"normal is off by median {rp['blinn-bilinear']['median']:.3g}°, the surface's own normal by "
                 f"{rp['geo-bilinear']['median']:.3g}° (bilinear) and {rp['geo-bicubic']['median']:.3g}° (bicubic)")
    interp_part = bl["geometric_median_deg"]
    formula_part = nums["blinn_exact_derivatives"]["median_deg"]
    if formula_part > 2 * interp_part:
        verdict = "does not hold"
        text += (f". Cubic interpolation does remove the interpolation error (median "
                 f"{bl['geometric_median_deg']:.3g}° "
                 f"to {bc['geometric_median_deg']:.3g}°), but the shaded faces bend the same: the bend comes from "
                 "Blinn's formula, not from linear interpolation.")
    elif bc["blinn_median_deg"] < 0.5 * bl["blinn_median_deg"]:
        verdict = "holds"
        text += "."
    else:
        verdict = "holds in part"
        text += "."
    return {"measurement": text, "numbers": nums, "verdict": verdict,
            "criterion": "holds if the shading normal error on the flat faces is mostly interpolation error "
                         "(bicubic halves it); does not hold if Blinn's formula alone, with exact derivatives, "
                         "errs more than twice the bilinear surface's own normal error"}


def measure_blinn_zero(ctx, result):
    from idm.surfaces import Sphere

    scene = ctx.scene("fig13-cube")
    obj = scene.objects[0]
    R = obj.surface.radius
    u, v = _flat_face_points(obj.texture.shape)
    T, Tu, Tv = _cube_exact(u, v, R=R)
    tau = T / R
    s = NM.sphere_slope(R, u, v, Tu, Tv)
    closed = np.abs(NM.blinn_tilt_error_deg(tau, s))
    vector = NM.angle_deg(Sphere(R).blinn_normal(u, v, Tu, Tv), NM.cube_normal(u, v))
    grid = {f"tau={t:+.2f},s={sl:g}": float(NM.blinn_tilt_error_deg(t, sl))
            for t in (-0.3, -0.1, 0.1, 0.25) for sl in (0.1, 0.5, 1.0, 5.0)}
    worst = int(np.argmax(closed))
    nums = {"flat_face_max_deg": float(closed.max()), "flat_face_median_deg": float(np.median(closed)),
            "worst_tau": float(tau[worst]), "worst_slope": float(s[worst]),
            "closed_form_vs_vector_max_diff_deg": float(np.max(np.abs(closed - vector))),
            "tau_range": [float(tau.min()), float(tau.max())], "grid_deg": grid}
    text = ("On a sphere the dropped terms are T (N_u × S_v + S_u × N_v) = 2τ S_u × S_v, τ(T_u N × S_v + "
            "T_v S_u × N) and τ² S_u × S_v (τ = T / R): parallel to Blinn's own terms, not zero; only T_u T_v "
            "(N × N) is exactly zero, on any surface. Blinn's normal tilts N by atan(s), the displaced sphere by "
            f"atan(s / (1 + τ)) (s the slope per unit arc length). On Figure 13's flat faces (τ from "
            f"{tau.min():.3f} to {tau.max():.3f}) that is a median {np.median(closed):.3g}°, max "
            f"{closed.max():.3g}° error (at τ = {tau[worst]:.3f}, s = {s[worst]:.3f}); the closed form matches the "
            f"vector computation to {nums['closed_form_vs_vector_max_diff_deg']:.1e}°. It vanishes only where T "
            "= 0 or the map is flat.")
    return {"measurement": text, "numbers": nums, "verdict": "does not hold",
            "criterion": "holds if Blinn's normal equals the exact normal of the displaced sphere for any T"}


def measure_silhouette(ctx, result):
    from scipy.ndimage import distance_transform_edt

    scene = ctx.scene(result.data["scene"])
    bump, ref = result.data["bump"], result.data["reference"]
    obj = scene.objects[0]
    # the undisplaced sphere's own coverage, in closed form per camera ray
    o, d = scene.camera.rays()
    c = obj.transform.to_world(np.zeros((1, 3)))[0]
    R = obj.surface.radius * float(np.max(np.abs(obj.transform.scale)))
    oc = o - c
    b = np.sum(oc * d, axis=1)
    disc = b * b - (np.sum(oc * oc, axis=1) - R * R)
    base = ((disc >= 0) & (-b + np.sqrt(np.maximum(disc, 0)) > 0)).reshape(bump.hit.shape)
    ref_only = ref.hit & ~bump.hit
    dist = distance_transform_edt(~bump.hit)
    nums = {"bump_vs_base_disc_mismatch_pixels": int((bump.hit ^ base).sum()),
            "reference_outside_bump_pixels": int(ref_only.sum()),
            "bump_outside_reference_pixels": int((bump.hit & ~ref.hit).sum()),
            "max_px_beyond_bump_silhouette": float(dist[ref_only].max()) if ref_only.any() else 0.0,
            "max_height_beyond": float(np.nanmax(ref.height[ref_only])) if ref_only.any() else 0.0}
    ok = nums["bump_vs_base_disc_mismatch_pixels"] == 0 and nums["reference_outside_bump_pixels"] > 0
    text = (f"Bump mapping covers exactly the undisplaced sphere's disc ({nums['bump_vs_base_disc_mismatch_pixels']} "
            f"pixels differ from the closed-form disc); the reference's spikes cover "
            f"{nums['reference_outside_bump_pixels']} pixels outside it, up to "
            f"{nums['max_px_beyond_bump_silhouette']:.1f} px beyond the bump silhouette (heights up to "
            f"{nums['max_height_beyond']:.3g})")
    return {"measurement": text + ".", "numbers": nums, "verdict": "holds" if ok else "does not hold",
            "criterion": "holds if bump mapping's coverage is the undisplaced disc and the displaced spikes "
                         "cover pixels outside it"}


def measure_edges(ctx, result):
    from .common import project

    scene = ctx.scene(result.data["scene"])
    obj = scene.objects[0]
    centre = project(scene.camera, obj.transform.to_world(np.zeros((1, 3))))[0]
    e_ref, e_bump = result.data["edges_ref"], result.data["edges_bump"]
    from .panels import edge_bow

    # an edge's bow is resolved only on edges long against the pixel: shorter ones (near the
    # silhouette, foreshortened) are listed but not judged
    min_len = max(scene.camera.resolution) / 8
    rows = []
    for key in sorted(set(e_ref) & set(e_bump)):
        if len(e_ref[key]) < 8 or len(e_bump[key]) < 8:
            continue
        br, rr, lr = edge_bow(e_ref[key], centre)
        bb, rb, lb = edge_bow(e_bump[key], centre)
        rows.append({"faces": list(key), "reference_bow_px": br, "reference_rms_px": rr, "reference_length_px": lr,
                     "bump_bow_px": bb, "bump_rms_px": rb, "bump_length_px": lb})
    judged = [r for r in rows if r["bump_length_px"] >= min_len]
    toward = [r for r in judged if r["bump_bow_px"] > abs(r["reference_bow_px"]) + 1.0]
    nums = {"edges": rows, "min_length_px": min_len, "edges_judged": len(judged),
            "edges_bowed_toward_silhouette": len(toward)}
    if not judged:
        return {"measurement": f"no cube edge at least {min_len:.0f} px long is visible in both images at this "
                               "resolution", "numbers": nums, "verdict": "not measured", "criterion": ""}
    text = "; ".join(f"edge {r['faces'][0]}|{r['faces'][1]}: reference bow {r['reference_bow_px']:+.1f} px, bump "
                     f"{r['bump_bow_px']:+.1f} px over {r['bump_length_px']:.0f} px" for r in rows)
    verdict = "holds" if len(toward) == len(judged) else "holds in part" if toward else "does not hold"
    return {"measurement": f"{len(toward)} of the {len(judged)} visible cube edges at least {min_len:.0f} px long "
            f"bow toward the silhouette in bump mapping (bow: the middle of the edge off its chord, positive away "
            f"from the sphere's centre): " + text + ". The reference's edges are those of the terraced "
            "(truncated) cube, straight up to its 0.05 steps.", "numbers": nums, "verdict": verdict,
            "criterion": "holds if every visible edge of Figure 16 at least 1/8 of the image long bows outward "
                         "by more than 1 px beyond the reference edge's own bow"}


def measure_brute_force(ctx, result):
    from ..engines import get_engine

    scene = ctx.scene("fig13-cube")
    W, H = scene.camera.resolution
    n_side = min(ORACLE_RAYS, W, H)
    xs = (np.arange(n_side) + 0.5) * W / n_side
    ys = (np.arange(n_side) + 0.5) * H / n_side
    X, Y = np.meshgrid(np.floor(xs), np.floor(ys))
    d = scene.camera.pixel_directions(X.ravel(), Y.ravel())
    o = np.broadcast_to(scene.camera.eye, d.shape).copy()
    n = len(o)
    idm_eng = get_engine("minmax")(scene, threads=TIMING_THREADS)     # one thread, like the numpy oracle
    oracle = get_engine("brute_force")(scene)
    ctx.step(f"claims: brute-force oracle on {n} rays")
    t_oracle, h_o = _median_first_hits(oracle, o, d, ORACLE_REPEATS)
    t_idm, h_i = _median_first_hits(idm_eng, o, d, REPEATS)
    both = h_o.hit & h_i.hit
    ratio = t_oracle / t_idm
    frame_rays = 512 * 512
    nums = {"rays": n, "oracle_seconds": t_oracle, "idm_seconds": t_idm, "ratio": ratio,
            "oracle_step": float(oracle.step), "hit_agreement": float(np.mean(h_o.hit == h_i.hit)),
            "t_difference_median": float(np.median(np.abs(h_o.t[both] - h_i.t[both]))) if both.any() else None,
            "oracle_seconds_per_512x512_frame": t_oracle / n * frame_rays}
    verdict = "holds" if ratio >= 100 else "holds in part" if ratio >= 10 else "does not hold"
    text = (f"On {n} camera rays of Figure 13 the project's brute-force oracle (marching at a quarter texel, "
            f"{oracle.step:.3g}, then bisection; numpy, one thread) takes {t_oracle:.3g} s, IDM (minmax, one "
            f"numba thread) {t_idm:.3g} s (medians of {ORACLE_REPEATS} and {REPEATS}): "
            f"{ratio:.0f}× slower, about {nums['oracle_seconds_per_512x512_frame'] / 60:.1f} min per 512 × 512 "
            f"frame of primary rays; they agree on {100 * nums['hit_agreement']:.1f} % of hits. (The paper's "
            "divide-and-conquer technique is not described; the oracle stands in for it.)")
    return {"measurement": text, "numbers": nums, "verdict": verdict,
            "criterion": "holds if the brute-force search is ≥ 100× slower than IDM on the same rays"}


CLAIMS = (
    Claim("speed", "“our undeveloped renderer is consistently at least one order of magnitude slower than a "
                   "similar bump mapping renderer”", "Section 2", "fig6a", measure_speed),
    Claim("mipmap", "“developments are in hand to exploit MipMapping to effect significant improvements in "
                    "both speed and image quality”", "Section 2", "fig6a", measure_mip),
    Claim("constant-time", "“our method converges on a solution in constant time for a given texture "
                           "resolution”", "Section 2", "fig9-12", measure_constant_time),
    Claim("bending", "“The slight bending of the large flat areas is caused by the use of linear interpolation "
                     "… the problem could be solved directly by using cubic interpolation.”", "Section 5",
          "fig13-14", measure_bending),
    Claim("blinn-zero", "“The effect is not caused by the approximations in the Blinn formula since the terms "
                        "which are assumed to be zero are in fact exactly zero for the special case of normal "
                        "perturbation on a sphere.”", "Section 5", "fig13-14", measure_blinn_zero),
    Claim("silhouette", "“bump mapping is not suitable for textures whose height values are large enough to be "
                        "distinguishable on the silhouette” … “The viewer would expect the spikes near the sides "
                        "of the sphere to break the silhouette yet this does not happen.”", "Section 1",
          "fig1-2", measure_silhouette),
    Claim("edges", "“the visible parts of the ‘edges’ of the cube can be seen to be curving towards the edges "
                   "of the (unperturbed) silhouette”", "Section 5", "fig15-16", measure_edges),
    Claim("brute-force", "“it is still fast compared to the brute-force divide-and conquer technique one of us "
                         "tried in order to see if it would be practicable … It wasn't.”", "Section 5",
          "fig13-14", measure_brute_force),
)
