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

Not a test: numbers depend on the machine.  ``--quick`` runs a smaller version.
"""

from __future__ import annotations

import argparse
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


def main(argv=None):
    from harness.cli import OneLineErrors

    parser = OneLineErrors(prog="python -m harness.measure.mesh_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rays and smaller meshes")
    args = parser.parse_args(argv)
    if args.quick:
        lines = (convergence_table(ks=(1, 2, 4), n_rays=300, size=(16, 8)) + [""]
                 + cost_table(ks=(1,), resolution=(128, 128)))
    else:
        lines = convergence_table() + [""] + cost_table()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
