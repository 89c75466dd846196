"""Accuracy sweep of a search method against the brute-force oracle.

``python -m harness.measure.accuracy [--method minmax] [--rays N] [--hard N] [--seed S] [--smooth P]``
prints, per surface x reconstruction, the hit/miss agreement and the 99.9th
percentile of |dt| / scale for random rays and for hard rays (poles, through
and along the axis, the seam, tangent to the bounds, grazing, from inside the
shell, from 1e4 scales away), and lists the worst disagreements with g(t) at
both engines' answers.  ``--mesh`` prints instead how the reference mesh's
position error (against the method) falls with its subdivision k.
``tests/test_idm_accuracy.py`` asserts a small version of both.

The scenes and rays come from ``harness.measure.scenes``; the random set also uses a
rotated, translated, non-uniformly scaled copy.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from .scenes import HARD_KINDS, SURFACE_PARAMS, TEXTURE, _random_dirs, _unit, hard_rays, noise_scene, random_rays  # noqa: F401

# A root is verified when g changes sign across t +- VERIFY_REL * scale (well above
# the default tolerance of 1e-9 of the scale).
VERIFY_REL = 1e-8


def g_at(obj, o_world, d_world, t):
    """g = h - T at the points o + t d (world rays), NaN outside the domain."""
    x = obj.transform.to_local(o_world + t[:, None] * d_world)
    u, v, h = obj.surface.to_uvh(x)
    g = h - obj.texture(u, v)
    return np.where(obj.surface.in_domain(u, v), g, np.nan)


def compare(scene, o, d, method="minmax", step=None, tolerance=None, refine=16):
    """Agreement of a method with the brute-force oracle on rays (o, d).

    Rays where the two disagree (hit/miss, or |dt| > 1e-7 of the scale) are traced
    again by the oracle with a ``refine`` times finer step (it cannot see crossing
    pairs closer than its step nor crossings within a step of a domain edge); its
    second answer is the reference for those rays (``refined`` counts them).

    Returns dict: n, both, agree (fraction), p999 and max of |dt|/scale over rays hit
    by both, frac_dt_ok (share with |dt| <= 1e-7 of the scale), the engines' Hits,
    the indices of the remaining disagreements (``bad``) and of the worst |dt|.
    """
    import idm
    from harness import brute_force

    scale = scene.length_scale()
    h = idm.intersect(scene, o, d, method=method, tolerance=tolerance)
    ref = brute_force.intersect(scene, o, d, step=step)
    refined = 0
    if refine:
        with np.errstate(invalid="ignore"):
            dt = np.abs(h.t - ref.t)
        suspect = np.flatnonzero((h.hit != ref.hit) | (h.hit & ref.hit & (dt > 1e-7 * scale)))
        if len(suspect):
            base = brute_force.default_step(scene) if step is None else step
            again = brute_force.intersect(scene, o[suspect], d[suspect], step=base / refine)
            ref.assign(suspect, again)
            refined = len(suspect)
    agree = h.hit == ref.hit
    both = h.hit & ref.hit
    dt = np.abs(h.t[both] - ref.t[both]) / scale
    worst = np.flatnonzero(both)[np.argsort(dt)[::-1][:5]] if dt.size else np.zeros(0, int)
    worst = worst[(np.abs(h.t[worst] - ref.t[worst]) / scale) > 1e-7]
    # adjudicate what is left: a root is verified where g changes sign across t +- eps
    obj = scene.objects[0]
    eps = VERIFY_REL * scale
    with np.errstate(invalid="ignore"):
        dt_all = np.abs(h.t - ref.t)
    left = np.flatnonzero(~agree | (both & (dt_all > 1e-7 * scale)))
    verdict = {}
    for i in left:
        ok = []
        for t in (h.t[i], ref.t[i]):
            if np.isfinite(t):
                g = g_at(obj, o[i:i + 1].repeat(2, 0), d[i:i + 1].repeat(2, 0), np.array([t - eps, t + eps]))
                ok.append(bool(np.all(np.isfinite(g)) and g[0] * g[1] < 0))
            else:
                ok.append(False)
        m_t, r_t = h.t[i], ref.t[i]
        if ok[0] and not (r_t < m_t - eps):
            verdict[i] = "oracle-missed"        # the method's root is real and earlier
        elif ok[1] and not (m_t < r_t - eps):
            verdict[i] = "method-missed"        # the oracle's root is real and earlier
        else:
            verdict[i] = "touch"                # no sign change at +-eps: a tangential touch
    agree_adj = agree.copy()
    ok_dt = both.copy()
    for i, v in verdict.items():
        if v == "oracle-missed":
            agree_adj[i] = True
            ok_dt[i] = False
        elif v == "touch":
            ok_dt[i] = False        # no sign change near either answer: no first root to compare
    dt_adj = np.abs(h.t[ok_dt] - ref.t[ok_dt]) / scale
    counts = {k: sum(1 for v in verdict.values() if v == k) for k in ("oracle-missed", "method-missed", "touch")}
    return {"n": len(o), "both": int(both.sum()), "agree": float(agree.mean()) if len(o) else 1.0,
            "agree_adj": float(agree_adj.mean()) if len(o) else 1.0,
            "p999": float(np.percentile(dt, 99.9)) if dt.size else 0.0,
            "p999_adj": float(np.percentile(dt_adj, 99.9)) if dt_adj.size else 0.0,
            "max": float(dt.max()) if dt.size else 0.0,
            "frac_dt_ok": float(np.mean(dt <= 1e-7)) if dt.size else 1.0,
            "frac_dt_ok_adj": float(np.mean(dt_adj <= 1e-7)) if dt_adj.size else 1.0,
            "verdict": verdict, "counts": counts, "dt_adj": dt_adj,
            "hits": h, "ref": ref, "bad": np.flatnonzero(~agree), "worst": worst, "refined": refined,
            "o": o, "d": d}


def _step(scene, factor):
    from harness import brute_force

    return brute_force.default_step(scene) / factor


def _merge(results):
    """Pool several ``compare`` results (weights: ray counts)."""
    n = sum(r["n"] for r in results)
    dt = np.concatenate([r["dt_adj"] for r in results])
    raw = np.concatenate([np.abs(r["hits"].t[b] - r["ref"].t[b]) / r["scale"]
                          for r in results for b in [r["hits"].hit & r["ref"].hit]])
    counts = {k: sum(r["counts"][k] for r in results) for k in results[0]["counts"]}
    return {"n": n,
            "agree": sum(r["agree"] * r["n"] for r in results) / n,
            "agree_adj": sum(r["agree_adj"] * r["n"] for r in results) / n,
            "p999": float(np.percentile(raw, 99.9)) if raw.size else 0.0,
            "p999_adj": float(np.percentile(dt, 99.9)) if dt.size else 0.0,
            "ok_adj": float(np.mean(dt <= 1e-7)) if dt.size else 1.0,
            "counts": counts}


def run(method="minmax", n_random=2000, n_hard=200, seed=0, surfaces=None, interps=None, out=sys.stdout,
        explain=3, smooth=1):
    """Run the sweep and print the table; returns one dict per surface x reconstruction."""
    import idm

    surfaces = surfaces or list(SURFACE_PARAMS)
    interps = interps or ["bilinear", "midpoint4", "bicubic"]
    rows = []
    print(f"method={method}; random rays: {n_random} per case (half on a rotated, translated, non-uniformly "
          f"scaled copy), oracle at its default step; hard rays: {n_hard} per kind x {len(HARD_KINDS)} kinds, "
          f"oracle at 1/4 of it; disagreements re-traced by the oracle at 1/16 of its step, then adjudicated "
          f"by the sign of g at t -+ {VERIFY_REL:g} scale; noise smoothing passes: {smooth}", file=out)
    print("agree = hit/miss agreement (raw | adjudicated: the oracle's misses of a verified earlier crossing "
          "count for the method); p99.9 = 99.9th percentile of |dt|/scale over rays hit by both "
          "(raw | adjudicated); <=1e-7 = share of those with |dt| <= 1e-7 scale; "
          "missed = verified oracle roots the method missed; touch = unverifiable tangential touches (counted as "
          "disagreements when one engine misses, left out of |dt| when both hit)", file=out)
    header = (f"{'surface':8s} {'interp':9s} {'rays':6s} | {'agree raw':>9s} {'agree adj':>9s} | "
              f"{'p99.9 raw':>9s} {'p99.9 adj':>9s} {'<=1e-7':>8s} | {'missed':>6s} {'touch':>5s} "
              f"{'oracle-missed':>13s}")
    print(header, file=out)
    print("-" * len(header), file=out)
    for surface in surfaces:
        for interp in interps:
            t0 = time.perf_counter()
            rng = np.random.default_rng(seed)
            sc = idm.load_scene(noise_scene(surface, interp, seed=seed + 1, smooth=smooth))
            sc_t = idm.load_scene(noise_scene(surface, interp, seed=seed + 1, transformed=True, smooth=smooth))
            o1, d1 = random_rays(sc, n_random // 2, rng)
            o2, d2 = random_rays(sc_t, n_random - n_random // 2, rng)
            r1 = compare(sc, o1, d1, method)
            r2 = compare(sc_t, o2, d2, method)
            r1["scale"], r2["scale"] = sc.length_scale(), sc_t.length_scale()
            hard = hard_rays(sc, n_hard, rng)
            oh = np.vstack([v[0] for v in hard.values()])
            dh = np.vstack([v[1] for v in hard.values()])
            kinds = np.concatenate([[k] * len(v[0]) for k, v in hard.items()])
            rh = compare(sc, oh, dh, method, step=_step(sc, 4))
            rh["scale"] = sc.length_scale()
            row = {"surface": surface, "interp": interp, "random": _merge([r1, r2]), "hard": _merge([rh])}
            row["hard_bad"] = {k: int(np.sum(kinds[[i for i, v in rh["verdict"].items() if v != "oracle-missed"]]
                                             == k)) for k in hard}
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            for label in ("random", "hard"):
                m = row[label]
                c = m["counts"]
                print(f"{surface:8s} {interp:9s} {label:6s} | {m['agree']:9.5f} {m['agree_adj']:9.5f} | "
                      f"{m['p999']:9.1e} {m['p999_adj']:9.1e} {m['ok_adj']:8.5f} | {c['method-missed']:6d} "
                      f"{c['touch']:5d} {c['oracle-missed']:13d}", file=out)
            bad_kinds = {k: v for k, v in row["hard_bad"].items() if v}
            if bad_kinds:
                print(f"    hard rays not settled for the method, by kind: {bad_kinds}", file=out)
            if explain:
                for res, scn, label in ((r1, sc, "random"), (r2, sc_t, "random-T"), (rh, sc, "hard")):
                    _explain(res, scn, label, explain, out, kinds if label == "hard" else None)
    return rows


def _explain(res, scene, label, k, out, kinds=None):
    """Print g just before and after both engines' answers for the first k disagreements
    (a real crossing shows a sign change there)."""
    obj = scene.objects[0]
    h, ref, o, d = res["hits"], res["ref"], res["o"], res["d"]
    eps = 1e-7 * scene.length_scale()
    for i in [i for i, v in res["verdict"].items() if v != "oracle-missed"][:k]:
        parts = []
        for name, t in (("method", h.t[i]), ("oracle", ref.t[i])):
            if np.isfinite(t):
                g = g_at(obj, o[i:i + 1].repeat(2, 0), d[i:i + 1].repeat(2, 0), np.array([t - eps, t + eps]))
                parts.append(f"{name} t={t:.10g} g(t-+1e-7)=({g[0]:+.2e},{g[1]:+.2e})")
            else:
                parts.append(f"{name} miss")
        tag = label + (f"/{kinds[i]}" if kinds is not None else "")
        print(f"    {tag} ray {i} [{res['verdict'][i]}]: " + "; ".join(parts)
              + f"; flags={idm_flag_names(h.flags[i])}", file=out)


def idm_flag_names(v):
    from idm.hits import flag_names

    return ",".join(flag_names(v)) or "-"


def mesh_convergence(ks=(1, 2, 4, 8), n=2000, seed=0, interps=("bilinear", "bicubic"), out=sys.stdout):
    """Position error of the reference mesh against the method, per k: it should fall ~k^-2.

    Smooth noise (two box passes), rays aimed inside each object's silhouette, errors over
    rays hit by both, in units of the scene's scale."""
    import idm
    import reference_mesh

    print(f"reference mesh vs idm (minmax): |P_mesh - P_idm| / scale over rays hit by both; {n} rays aimed "
          "inside the silhouette; order = log2(e(k/2) / e(k)) of the p99", file=out)
    print(f"{'surface':8s} {'interp':9s} " + " ".join(f"{'k=' + str(k) + ' med':>11s} {'p99':>9s} {'order':>5s}"
                                                     for k in ks), file=out)
    for surface in SURFACE_PARAMS:
        for interp in interps:
            sc = idm.load_scene(noise_scene(surface, interp, seed=seed + 5, smooth=2))
            obj = sc.objects[0]
            rng = np.random.default_rng(seed)
            c, r = obj.world_bounding_ball()
            o = c + 3 * r * _random_dirs(rng, n)
            if surface == "plane":
                tgt = np.column_stack([rng.uniform(-0.8, 0.8, (n, 2)), np.zeros(n)])
            elif surface == "sphere":
                tgt = c + 0.4 * r * _random_dirs(rng, n) * rng.random((n, 1))
            else:
                zz = obj.surface.z_min + (0.2 + 0.6 * rng.random(n)) * (obj.surface.z_max - obj.surface.z_min)
                tgt = np.column_stack([rng.normal(size=(n, 2)) * 0.05, zz])
            d = _unit(tgt - o)
            h = idm.intersect(sc, o, d)
            cells, prev = [], None
            for k in ks:
                m = reference_mesh.intersect(sc, o, d, subdivisions=k)
                both = h.hit & m.hit
                e = np.linalg.norm(h.position[both] - m.position[both], axis=1) / sc.length_scale()
                med, p99 = float(np.median(e)), float(np.percentile(e, 99))
                order = f"{math.log2(prev / p99):5.2f}" if prev else "    -"
                cells.append(f"{med:11.2e} {p99:9.2e} {order}")
                prev = p99
            print(f"{surface:8s} {interp:9s} " + " ".join(cells), file=out)


def build_parser():
    from idm.search import DEFAULT_METHOD, METHODS
    from idm.texture.reconstruction import INTERPOLATIONS

    from harness.commands import options as O

    positive, count = O.positive_int, O.count

    from harness.cli import OneLineErrors

    ap = OneLineErrors(prog="python -m harness.measure.accuracy", description=__doc__.splitlines()[0])
    O.add_method(ap, default=DEFAULT_METHOD, help=f"the search method to measure (default {DEFAULT_METHOD})")
    ap.add_argument("--rays", type=positive, default=4000,
                    help="random rays per surface x reconstruction (default 4000)")
    ap.add_argument("--hard", type=count, default=300, help="hard rays per kind (default 300)")
    ap.add_argument("--seed", type=count, default=0, help="random seed (default 0)")
    O.add_list(ap, "--surface", metavar="NAME", choices=tuple(SURFACE_PARAMS),
               help="only these surfaces (default all)")
    O.add_list(ap, *O.ALIASES["--interpolation"], metavar="NAME", choices=INTERPOLATIONS, dest="interpolation",
               help="only these reconstructions (default all)")
    ap.add_argument("--explain", type=count, default=3, help="disagreements explained per case (default 3)")
    ap.add_argument("--smooth", type=count, default=1, help="box-filter passes of the noise (0: raw noise)")
    ap.add_argument("--mesh", action="store_true", help="print the reference-mesh convergence table instead")
    return ap


def main(argv=None):
    a = build_parser().parse_args(argv)
    if a.mesh:
        mesh_convergence()
        return 0
    run(a.method, a.rays, a.hard, a.seed, a.surface, a.interpolation, explain=a.explain, smooth=a.smooth)
    return 0


if __name__ == "__main__":
    sys.exit(main())
