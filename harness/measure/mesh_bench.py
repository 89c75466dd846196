"""Measurements of the reference mesh: ``python -m harness.measure.mesh_bench``.

1. Convergence: p99 (and median) position error of mesh hits against the
   brute-force tracer (``harness.brute_force``) for k = 1, 2, 4, 8 on seeded,
   smoothed noise textures on all four surfaces, with the observed order
   ``log2(e(k) / e(2k))`` (the chord error is O(k^-2): order 2).  Rays are aimed
   well inside each object's silhouette and compared where both engines hit.
2. Cost on the built-in scene ``default`` (sphere, 800x400 cube texture) at
   k = 1, 2, 4: triangles, mesh bytes, tessellation and BVH build seconds, and
   primary-ray throughput of a 512x512 camera on 1 and 2 threads (best of 3),
   reusing the built mesh (Embree alone, and the whole ``intersect`` with the float64 rebuild).
3. ``--rays``: only the primary-ray throughput of one scene's mesh (default ``fig13-cube``,
   k = 1, 512x512), each thread count in a fresh process (1 thread with
   ``NUMBA_NUM_THREADS=1``), medians of ``--repeats``: Embree alone
   (``tracer().intersect``) and the whole ``reference_mesh.intersect`` (validation, Embree,
   float64 rebuild), wall and process CPU seconds.  ``--against DIR`` runs the same
   measurement in another checkout of the project too (e.g. a ``git worktree`` of an older
   commit), alternating the two in fresh processes for ``--rounds`` rounds.

Not a test: numbers depend on the machine.  ``--quick`` runs a smaller version.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np

import idm

from reference_mesh import build, intersect

from ..brute_force import intersect as brute_force
from .scenes import SURFACE_PARAMS, interior_rays, noise_scene



def mesh_scene(surface, size=(32, 16), seed=1, scale=0.1, interpolation="bilinear"):
    """The convergence scenes: ``surface`` displaced by smoothed seeded noise, T in [0, scale]."""
    return idm.load_scene(noise_scene(surface, interpolation, seed=seed, size=size, texture_scale=scale,
                                      offset=0.0))


def position_errors(scene, origins, directions, reference, k):
    """|mesh hit - reference hit| over rays both hit, at k subdivisions."""
    hits = intersect(scene, origins, directions, subdivisions=k)
    both = hits.hit & reference.hit
    return np.linalg.norm(hits.position[both] - reference.position[both], axis=1)


def convergence_table(ks=(1, 2, 4, 8), n_rays=2000, size=(32, 16)):
    lines = [f"convergence: p99 position error against harness.brute_force (noise {size[0]}x{size[1]}, "
             f"smooth=1, scale 0.1, bilinear; {n_rays} interior rays; world units)",
             f"{'surface':<9}" + "".join(f"{'k=' + str(k):>11}" for k in ks)
             + "   order (p99)   order (median)"]
    for surface in SURFACE_PARAMS:
        scene = mesh_scene(surface, size=size)
        o, d = interior_rays(surface, n_rays)
        reference = brute_force(scene, o, d)
        errors = [position_errors(scene, o, d, reference, k) for k in ks]
        p99 = np.array([np.percentile(e, 99) for e in errors])
        med = np.array([np.median(e) for e in errors])
        order = np.log2(p99[:-1] / p99[1:])
        order_med = np.log2(med[:-1] / med[1:])
        lines.append(f"{surface:<9}" + "".join(f"{x:>11.3e}" for x in p99)
                     + "   " + " ".join(f"{x:.2f}" for x in order)
                     + "   " + " ".join(f"{x:.2f}" for x in order_med))
    return lines


def cost_table(ks=(1, 2, 4), resolution=(512, 512), threads=(1, 2)):
    scene = idm.load_scene("default").with_resolution(*resolution)
    origins, directions = scene.camera.rays()
    H, W = scene.objects[0].texture.shape
    columns = [("k", 2), ("triangles", 12), ("MiB mesh", 10), ("MiB embree", 11), ("tess s", 8),
               ("bvh s", 7), ("build s", 8)]
    columns += [(f"Embree Mray/s {t}t", 18) for t in threads] + [(f"intersect Mray/s {max(threads)}t", 20)]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines = [f"cost: scene 'default' (sphere, {W}x{H} cube texture), {resolution[0]}x{resolution[1]} "
             f"primary rays, {os.cpu_count()} CPUs; load average {load} at start",
             "".join(f"{name:>{width}}" for name, width in columns)]
    for k in ks:
        mesh = build(scene, k)
        tracer = mesh.tracer()
        rates = [len(origins) / _best_seconds(lambda: tracer.intersect(origins, directions, threads=t))
                 for t in threads]
        rates.append(len(origins) / _best_seconds(
            lambda: intersect(scene, origins, directions, mesh=mesh, threads=max(threads))))
        tess, bvh = mesh.stats["build_seconds"], tracer.build_seconds
        embree_mib = tracer.embree_bytes / 2**20 if tracer.embree_bytes is not None else float("nan")
        cells = [f"{k}", f"{mesh.n_triangles:,}", f"{mesh.nbytes / 2**20:.1f}", f"{embree_mib:.1f}",
                 f"{tess:.2f}", f"{bvh:.2f}", f"{tess + bvh:.2f}"] + [f"{r / 1e6:.2f}" for r in rates]
        lines.append("".join(f"{cell:>{width}}" for cell, (_, width) in zip(cells, columns)))
        mesh.release_tracer()
        del mesh, tracer
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    lines.append(f"peak RSS of this process: {peak:.2f} GiB")
    return lines


def _best_seconds(fn, repeats=3):
    """Shortest wall time of ``repeats`` calls (the first one also warms caches and pages)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def rays_in_this_process(name, res, k, threads, repeats):
    """Primary-ray throughput of the mesh of ``name`` (medians of ``repeats`` calls), measured in the
    process it runs in (``rays_table`` runs it in a fresh one, ``harness.measure.fresh``)."""
    import reference_mesh

    scene = idm.load_scene(name).with_resolution(res, res)
    o, d = scene.camera.rays()
    mesh = reference_mesh.build(scene, k)
    tracer = mesh.tracer()
    unit = d / np.linalg.norm(d, axis=1)[:, None]
    reference_mesh.intersect(scene, o, d, mesh=mesh, threads=threads)           # warm: kernels loaded
    tracer.intersect(o, unit, threads)
    wall, cpu, embree = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        reference_mesh.intersect(scene, o, d, mesh=mesh, threads=threads)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        tracer.intersect(o, unit, threads)
        embree.append(time.perf_counter() - t0)
    return {"rays": len(o), "triangles": mesh.n_triangles, "wall": float(np.median(wall)),
            "cpu": float(np.median(cpu)), "embree": float(np.median(embree))}


def _rays_child(tree, scene, res, k, threads, repeats):
    from .fresh import run

    env = {"NUMBA_NUM_THREADS": "1"} if threads == 1 else {}
    return run(rays_in_this_process, scene, res, k, threads, repeats, pythonpath=tree, cwd=os.path.abspath(tree),
               env=env)


def rays_table(scene="fig13-cube", res=512, k=1, threads=(1, 2), repeats=7, against=None, rounds=1):
    """The ``--rays`` lines: primary-ray throughput of the mesh, this checkout (and ``against``)."""
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    trees = [("this", here)] + ([("against", against)] if against else [])
    runs = {}
    for _ in range(rounds):
        for label, tree in trees:
            for t in threads:
                runs.setdefault((label, t), []).append(_rays_child(tree, scene, res, k, t, repeats))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines = [f"primary rays: scene {scene!r}, {res}x{res}, k = {k}; medians of {repeats} calls in a fresh process "
             f"per row, {rounds} round(s) alternating; {os.cpu_count()} CPUs, load average {load} at the end",
             f"{'checkout':<10}{'threads':>8}{'triangles':>11}{'Embree s':>10}{'Embree Mray/s':>15}"
             f"{'intersect s':>13}{'CPU s':>8}{'intersect Mray/s':>18}"]
    for label, tree in trees:
        for t in threads:
            rs = runs[(label, t)]
            med = {key: float(np.median([r[key] for r in rs])) for key in ("wall", "cpu", "embree")}
            n = rs[0]["rays"]
            lines.append(f"{label:<10}{t:>8}{rs[0]['triangles']:>11,}{med['embree']:>10.4f}"
                         f"{n / med['embree'] / 1e6:>15.2f}{med['wall']:>13.4f}{med['cpu']:>8.4f}"
                         f"{n / med['wall'] / 1e6:>18.2f}")
    if against:
        lines.append(f"against = {os.path.abspath(against)}")
    return lines


def main(argv=None):
    from harness.cli import OneLineErrors

    parser = OneLineErrors(prog="python -m harness.measure.mesh_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rays and smaller meshes")
    parser.add_argument("--rays", action="store_true",
                        help="only the primary-ray throughput of one scene's mesh (Embree alone and intersect)")
    parser.add_argument("--scene", default="fig13-cube", help="scene of --rays (default fig13-cube)")
    parser.add_argument("--k", type=int, default=1, help="subdivisions of --rays' mesh (default 1)")
    parser.add_argument("--resolution", type=int, default=512, help="square camera of --rays (default 512)")
    parser.add_argument("--repeats", type=int, default=7, help="calls per process of --rays (median; default 7)")
    parser.add_argument("--rounds", type=int, default=1, help="rounds of fresh processes of --rays (default 1)")
    parser.add_argument("--against", metavar="DIR",
                        help="with --rays: also measure the checkout in DIR, alternating with this one")
    args = parser.parse_args(argv)
    if args.against and not os.path.isfile(os.path.join(args.against, "reference_mesh", "__init__.py")):
        parser.error(f"--against: {args.against} is not a checkout of this project (no reference_mesh/__init__.py)")
    for name in ("k", "resolution", "repeats", "rounds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    if args.rays:
        print("\n".join(rays_table(args.scene, args.resolution, args.k, repeats=args.repeats,
                                   against=args.against, rounds=args.rounds)))
        return
    if args.quick:
        lines = (convergence_table(ks=(1, 2, 4), n_rays=300, size=(16, 8)) + [""]
                 + cost_table(ks=(1,), resolution=(128, 128)))
    else:
        lines = convergence_table() + [""] + cost_table()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
