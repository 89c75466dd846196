"""Accuracy of the certified reference against the brute-force oracle.

``python -m harness.measure.reference_accuracy [--rays N] [--hard N] [--k K] [--seed S]``
prints, per surface x reconstruction and ray set (random rays on a plain and on
a rotated, translated, non-uniformly scaled copy; the hard rays of
``harness.measure.scenes.hard_rays``), for ``reference_mesh.intersect(...,
refine=True)``:

* the share of rays it proves (hit or miss) and of those it flags uncertain, over the rays
  float64 can decide: rays through a sphere's axis within float64 inside its shell (the pole,
  where u is undefined and T jumps across the axis) are counted apart (``axis``, with how many of
  them were proven anyway);
* p99 and max of |dt| / scale against the oracle over proven rays both hit (not tangent);
* the proven rays of the class ``tangent`` (``idm.hits.TANGENT``: whether they meet the
  surface there is below float64's resolution), counted apart and not judged hit or miss;
* **defects**: proven rays whose |dt| exceeds their own reported bound, or (tangent rays
  apart) whose hit/miss differs from the oracle's.  Every candidate is first re-traced by the
  oracle at 1/16 of its step (it cannot see crossing pairs closer than its step,
  nor crossings within a step of a domain edge), and a proven hit the oracle
  still misses, or finds only further on, is checked by the sign of g at t -+ 1e-8
  scale (in the domain): a sign change counts as ``oracle-missed``, not as a defect.

The oracle shares no code with the reference beyond the scene model, surfaces
and reconstruction.  Not a test: the numbers go to docs/reference-mesh.md.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .scenes import SURFACE_PARAMS, hard_rays, noise_scene, random_rays


def axis_singular(scene, o, d):
    """(n,) bool: rays that pass a sphere object's axis within float64 resolution at a point
    inside its shell.  There u = atan2(y, x) is undefined and T, over a pole row whose heights
    vary, jumps across the axis: which side a ray passes, and so whether it meets the surface
    there, is below float64's resolution of the ray."""
    eps = np.finfo(np.float64).eps
    out = np.zeros(len(o), bool)
    for obj in scene.objects:
        if obj.surface.name != "sphere":
            continue
        ol = obj.transform.to_local(o)
        dl = obj.transform.vector_to_local(d)
        dxy2 = np.sum(dl[:, :2] ** 2, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(dxy2 > 0, -np.sum(ol[:, :2] * dl[:, :2], axis=1) / dxy2, np.nan)
        p = ol + t[:, None] * dl
        size = np.linalg.norm(ol, axis=1) + np.abs(t) * np.linalg.norm(dl, axis=1)
        near = np.hypot(p[:, 0], p[:, 1]) <= 16 * eps * size
        h = np.linalg.norm(p, axis=1) - obj.surface.radius
        t_lo, t_hi = obj.height_bounds
        out |= near & (t >= 0) & (h >= t_lo) & (h <= t_hi)
    return out


def measure(scene, o, d, k=2, step=None, refine=16):
    """Certified reference vs the oracle on rays (o, d): a dict of counts and statistics
    (``decidable``: the rays not ``axis_singular``, over which ``proven`` is counted)."""
    import reference_mesh
    from harness import brute_force
    from idm.hits import TANGENT

    scale = scene.length_scale()
    h = reference_mesh.intersect(scene, o, d, subdivisions=k, refine=True)
    ref = brute_force.intersect(scene, o, d, step=step)
    proven = ~h.uncertain
    tangent = proven & ((np.asarray(h.flags) & TANGENT) != 0)
    with np.errstate(invalid="ignore"):
        dt = np.abs(h.t - ref.t)
    suspect = np.flatnonzero(proven & ~tangent & ((h.hit != ref.hit) | (h.hit & ref.hit & ~(dt <= h.bound))))
    if suspect.size:
        base = brute_force.default_step(scene) if step is None else step
        ref.assign(suspect, brute_force.intersect(scene, o[suspect], d[suspect], step=base / refine))
        with np.errstate(invalid="ignore"):
            dt = np.abs(h.t - ref.t)
    both = proven & ~tangent & h.hit & ref.hit
    over = both & ~(dt <= h.bound)
    coverage = proven & ~tangent & (h.hit != ref.hit)
    # a proven hit the finer oracle still misses, or finds only later: adjudicated by the sign
    # of g across the hit (the oracle cannot see a crossing within a step of a domain edge, nor
    # a crossing pair closer than its step)
    oracle_missed = 0
    judged = both.copy()                   # the dt statistics: not over a crossing the oracle missed
    for i in np.flatnonzero((coverage & h.hit) | (over & (h.t < ref.t))):
        obj = scene.objects[int(h.object_id[i])]
        x = obj.transform.to_local(o[i] + (h.t[i] + np.array([-1.0, 1.0])[:, None] * 1e-8 * scale) * d[i])
        u, v, hh = obj.surface.to_uvh(x)
        g = hh - obj.texture(u, v)
        if np.all(obj.surface.in_domain(u, v)) and g[0] * g[1] < 0:
            coverage[i] = over[i] = judged[i] = False
            oracle_missed += 1
    rel = dt[judged] / scale
    axis = axis_singular(scene, o, d)
    return {"n": len(o), "decidable": int((~axis).sum()), "proven": int((proven & ~axis).sum()),
            "axis": int(axis.sum()), "axis_proven": int((proven & axis).sum()),
            "tangent": int(tangent.sum()),
            "uncertain": int((~proven).sum()),
            "both": int(both.sum()), "p99": float(np.percentile(rel, 99)) if rel.size else 0.0,
            "max": float(rel.max()) if rel.size else 0.0,
            "bound_p99": float(np.percentile(h.bound[both] / scale, 99)) if both.any() else 0.0,
            "over_bound": int(over.sum()), "coverage_defects": int(coverage.sum()),
            "rechecked": int(suspect.size), "oracle_missed": oracle_missed}


def run(n_random=1000, n_hard=40, k=2, seed=0, surfaces=None, interps=None, out=sys.stdout):
    import idm
    from harness import brute_force

    surfaces = surfaces or list(SURFACE_PARAMS)
    interps = interps or ["bilinear", "midpoint4", "bicubic"]
    print(f"certified reference (k={k}) vs harness.brute_force: {n_random} random rays per case (half on a "
          f"transformed copy), {n_hard} hard rays per kind (oracle at 1/4 step); candidates re-traced by the "
          f"oracle at 1/16 step; dt relative to the scene size", file=out)
    header = (f"{'surface':8s} {'interp':9s} {'rays':6s} {'n':>6s} {'proven':>7s} {'axis':>7s} {'tangent':>7s} "
              f"{'p99 dt':>9s} {'max dt':>9s} {'bound p99':>9s} {'over-bound':>10s} {'hit/miss':>8s} {'oracle-missed':>13s} {'s':>5s}")
    print(header, file=out)
    print("-" * len(header), file=out)
    rows = []
    for surface in surfaces:
        for interp in interps:
            rng = np.random.default_rng(seed)
            sc = idm.load_scene(noise_scene(surface, interp, seed=seed + 1))
            sc_t = idm.load_scene(noise_scene(surface, interp, seed=seed + 1, transformed=True))
            t0 = time.perf_counter()
            o1, d1 = random_rays(sc, n_random // 2, rng)
            o2, d2 = random_rays(sc_t, n_random - n_random // 2, rng)
            a, b = measure(sc, o1, d1, k), measure(sc_t, o2, d2, k)
            rand = {key: a[key] + b[key] for key in ("n", "decidable", "proven", "axis", "axis_proven", "tangent", "uncertain",
                                                     "both", "over_bound", "coverage_defects", "rechecked",
                                                     "oracle_missed")}
            rand.update({key: max(a[key], b[key]) for key in ("p99", "max", "bound_p99")})
            t_rand = time.perf_counter() - t0
            t0 = time.perf_counter()
            hard = hard_rays(sc, n_hard, rng)
            oh = np.vstack([v[0] for v in hard.values()])
            dh = np.vstack([v[1] for v in hard.values()])
            hd = measure(sc, oh, dh, k, step=brute_force.default_step(sc) / 4)
            t_hard = time.perf_counter() - t0
            for label, m, secs in (("random", rand, t_rand), ("hard", hd, t_hard)):
                rows.append({"surface": surface, "interp": interp, "rays": label, **m})
                axis = f"{m['axis_proven']}/{m['axis']}"
                print(f"{surface:8s} {interp:9s} {label:6s} {m['n']:6d} {m['proven'] / max(m['decidable'], 1):7.4f} "
                      f"{axis:>7s} {m['tangent']:7d} "
                      f"{m['p99']:9.1e} {m['max']:9.1e} {m['bound_p99']:9.1e} {m['over_bound']:10d} "
                      f"{m['coverage_defects']:8d} {m['oracle_missed']:13d} {secs:5.1f}", file=out, flush=True)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rays", type=int, default=1000, help="random rays per case")
    p.add_argument("--hard", type=int, default=40, help="hard rays per kind")
    p.add_argument("--k", type=int, default=2, help="mesh subdivisions")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    run(args.rays, args.hard, args.k, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
