"""Cost of the three dicing modes of the reference mesh: ``python -m harness.measure.dicing_bench``.

For each scene (default ``fig13-cube`` and ``fig6-spikes``) at 512 x 512 and a
tolerance ``eps`` (world units), it measures, each in a fresh process (so the
peak resident memory is that mode's own):

* ``tolerance`` — ``build(scene, tolerance=eps)``;
* ``uniform`` — the uniform grid that reaches the same certified bound on the
  patches rays can meet: the smallest k whose triangles there are all below eps
  (built and measured when it has at most ``MAX_BUILD`` triangles, else its
  triangle count is exact and its cost extrapolated linearly from the largest
  uniform grid measured, marked "est.");
* ``dicing_rate=1`` — the screen-space mode (Cycles' default of 1 px), with the
  certified bound it happens to reach.

Columns: triangles, tessellation + BVH build seconds, trace seconds (512^2
primary rays, facet hits, Embree + float64 rebuild), peak RSS of the process,
and the largest certified triangle bound over the pixels hit.  Not a test.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time

MAX_BUILD = 12_000_000

def build_and_trace(name, res, mode, value):
    """Build the mesh of ``name`` (``mode``: tolerance, uniform or dicing_rate = ``value``) and trace its
    camera rays, in the process it runs in (``_run`` runs it in a fresh one: its own peak memory)."""
    import numpy as np

    import idm
    import reference_mesh

    scene = idm.load_scene(name).with_resolution(res, res)
    t0 = time.perf_counter()
    if mode == "tolerance":
        mesh = reference_mesh.build(scene, tolerance=value)
    elif mode == "uniform":
        mesh = reference_mesh.build(scene, int(value))
    else:
        mesh = reference_mesh.build(scene, dicing_rate=value)
    tracer = mesh.tracer()
    build = time.perf_counter() - t0
    o, d = scene.camera.rays()
    t0 = time.perf_counter()
    geom, prim, bu, bv = tracer.intersect(o, d)
    trace = time.perf_counter() - t0
    bound = 0.0
    for g, om in enumerate(mesh.objects):
        sel = geom == g
        if sel.any():
            bound = max(bound, float(np.max(om.bound[prim[sel]])))
    del geom, prim, bu, bv, sel          # the bench's own arrays: not part of the reference's peak
    t0 = time.perf_counter()
    reference_mesh.intersect(scene, o, d, mesh=mesh)
    trace += time.perf_counter() - t0
    return {"triangles": mesh.n_triangles, "build": build, "trace": trace, "bound": bound,
            "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}


def _run(name, res, mode, value):
    from .fresh import run

    return run(build_and_trace, name, res, mode, value)


def uniform_k_for(scene, eps):
    """The smallest uniform k whose triangles on the patches rays can meet are all below eps, and its
    triangle count (k = 1 grid cells x 2 k^2, as ``object_grid_lines`` steps)."""
    import numpy as np

    from reference_mesh import adaptive, object_grid_lines

    ks, tris = [], 0
    balls, e1s, grids = [], [], []
    for obj in scene.objects:
        u_lines, v_lines = object_grid_lines(obj, 1, min_steps=1)     # the patches of adaptive.build_objects
        e1 = adaptive.patch_bounds(obj, u_lines, v_lines)
        e1s.append(e1)
        grids.append((u_lines, v_lines))
        balls.append(adaptive._patch_balls(obj, u_lines, v_lines, e1.ravel()))
    need = adaptive.needed_patches(scene, balls)
    for obj, e1, nd in zip(scene.objects, e1s, need):
        worst = float(np.max(e1.ravel()[nd])) if nd.any() else 0.0
        ks.append(max(1, math.ceil(math.sqrt(worst / eps))))
    k = max(ks)
    for obj in scene.objects:
        u_lines, v_lines = object_grid_lines(obj, k)
        tris += 2 * (len(u_lines) - 1) * (len(v_lines) - 1)
    return k, tris


def run(scenes=("fig13-cube", "fig6-spikes"), res=512, rel_tolerance=1e-4, out=sys.stdout, tolerance_only=False):
    """Print (and return) the rows; ``tolerance_only``: the tolerance rows alone (no uniform or
    dicing_rate builds)."""
    import idm

    print(f"dicing modes at {res}x{res}; tolerance eps = {rel_tolerance:g} x scene size; each row a fresh "
          f"process (peak RSS is its own); shared 2-core machine", file=out)
    header = (f"{'scene':12s} {'mode':22s} {'triangles':>11s} {'build s':>8s} {'trace s':>8s} {'build+trace':>11s} "
              f"{'peak RSS':>9s} {'max bound hit':>13s}")
    print(header, file=out)
    print("-" * len(header), file=out)
    rows = []
    for name in scenes:
        scene = idm.load_scene(name).with_resolution(res, res)
        eps = rel_tolerance * scene.length_scale()
        tol = _run(name, res, "tolerance", eps)
        if tolerance_only:
            rows.append({"scene": name, "mode": f"tolerance {eps:.2g}", **tol})
            _print_row(out, name, rows[-1]["mode"], tol)
            continue
        k, tris = uniform_k_for(scene, eps)
        if tris <= MAX_BUILD:
            uni, est = _run(name, res, "uniform", k), ""
        else:
            k_m = k
            while True:
                k_m = max(1, k_m // 2)
                _, t_m = uniform_k_for_k(scene, k_m)
                if t_m <= MAX_BUILD or k_m == 1:
                    break
            base = _run(name, res, "uniform", k_m)
            f = tris / base["triangles"]
            uni = {"triangles": tris, "build": base["build"] * f, "trace": base["trace"],
                   "rss": base["rss"] * f, "bound": float("nan")}
            est = f" (est. from k={k_m})"
        rate = _run(name, res, "dicing_rate", 1.0)
        for mode, r in ((f"tolerance {eps:.2g}", tol), (f"uniform k={k}{est}", uni), ("dicing_rate 1 px", rate)):
            rows.append({"scene": name, "mode": mode, **r})
            _print_row(out, name, mode, r)
        print(f"{name:12s} uniform / tolerance: {uni['triangles'] / tol['triangles']:.1f}x triangles, "
              f"{(uni['build'] + uni['trace']) / (tol['build'] + tol['trace']):.1f}x build+trace", file=out)
    return rows


def _print_row(out, name, mode, r):
    print(f"{name:12s} {mode:22s} {r['triangles']:11d} {r['build']:8.2f} {r['trace']:8.2f} "
          f"{r['build'] + r['trace']:11.2f} {r['rss'] / 2**20:7.0f} MB {r['bound']:13.2e}", file=out, flush=True)


def uniform_k_for_k(scene, k):
    from reference_mesh import object_grid_lines

    tris = 0
    for obj in scene.objects:
        u_lines, v_lines = object_grid_lines(obj, k)
        tris += 2 * (len(u_lines) - 1) * (len(v_lines) - 1)
    return k, tris


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--rel-tolerance", type=float, default=1e-4, help="tolerance as a fraction of the scene size")
    p.add_argument("--tolerance-only", action="store_true",
                   help="only the tolerance rows (its peak RSS is the memory target; ~10 s a scene)")
    p.add_argument("scenes", nargs="*", default=["fig13-cube", "fig6-spikes"])
    args = p.parse_args(argv)
    run(tuple(args.scenes), args.resolution, args.rel_tolerance, tolerance_only=args.tolerance_only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
