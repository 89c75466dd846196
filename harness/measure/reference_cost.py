"""What the certified reference leaves uncertain, and what a certified frame costs against IDM's.

``python -m harness.measure.reference_cost [--scenes A,B] [--resolution N] [--repeats R]``
prints, per built-in scene at N x N (default 512):

* the pixels ``reference_mesh.render`` leaves ``uncertain`` at k = 1 and at k = 2, and whether
  the two sets are the same (the mesh only places brackets, so they should be);
* the shadow segments it leaves unproven (``shadow_uncertain``) and the march's evaluations a
  pixel (``Frame.steps``, mean);
* the wall time of ``idm.render`` (the IDM frame, minmax) and of the certified frame (mesh build
  + BVH + certified render at k = 1), each the median of ``R`` runs taken alternately in this one
  process after a warm-up, and their ratio.

Not a test: the numbers go to docs/reference-mesh.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np


def measure(name, resolution=512, repeats=3):
    """One scene's figures (a dict)."""
    import idm
    import reference_mesh

    scene = idm.load_scene(name).with_resolution(resolution, resolution)
    small = scene.with_resolution(32, 32)
    idm.render(small)                                      # compile and warm both
    reference_mesh.render(small)
    t_idm, t_cert = [], []
    frame = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        idm.render(scene)
        t_idm.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        mesh = reference_mesh.build(scene, 1)
        frame = reference_mesh.render(scene, mesh=mesh)
        t_cert.append(time.perf_counter() - t0)
    k2 = reference_mesh.render(scene, subdivisions=2)
    u1, u2 = np.asarray(frame.uncertain, bool), np.asarray(k2.uncertain, bool)
    shadow = np.asarray(frame.shadow_uncertain) if frame.shadow_uncertain is not None else np.zeros(1)
    return {"scene": name, "pixels": u1.size, "uncertain_k1": int(u1.sum()), "uncertain_k2": int(u2.sum()),
            "same_set": bool(np.array_equal(u1, u2)), "shadow_unproven": int(np.count_nonzero(shadow)),
            "evaluations": float(np.mean(frame.steps)), "idm_s": statistics.median(t_idm),
            "certified_s": statistics.median(t_cert)}


def run(scenes=None, resolution=512, repeats=3, out=sys.stdout):
    import idm

    scenes = scenes or sorted(idm.builtin_scenes())
    print(f"certified reference at {resolution}x{resolution}: uncertain pixels at k = 1 and 2, unproven "
          f"shadows, march evaluations a pixel; wall s, median of {repeats} (IDM frame: idm.render; certified "
          f"frame: build k = 1 + BVH + render)", file=out)
    head = (f"{'scene':16s} {'unc k1':>7s} {'unc k2':>7s} {'same':>5s} {'shadows':>8s} {'evals':>6s} "
            f"{'IDM s':>7s} {'cert s':>7s} {'ratio':>6s}")
    print(head, file=out)
    print("-" * len(head), file=out)
    rows = []
    for name in scenes:
        m = measure(name, resolution, repeats)
        rows.append(m)
        print(f"{name:16s} {m['uncertain_k1']:7d} {m['uncertain_k2']:7d} {'yes' if m['same_set'] else 'NO':>5s} "
              f"{m['shadow_unproven']:8d} {m['evaluations']:6.1f} {m['idm_s']:7.3f} {m['certified_s']:7.3f} "
              f"{m['certified_s'] / m['idm_s']:6.2f}", file=out, flush=True)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", default=None, help="comma-separated built-in scene names (default: all)")
    p.add_argument("--resolution", type=int, default=512, help="square frame size (default 512)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs of each frame (median; default 3)")
    args = p.parse_args(argv)
    import idm

    names = sorted(idm.builtin_scenes())
    scenes = None
    if args.scenes:
        scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
        bad = [s for s in scenes if s not in names]
        if bad:
            p.error(f"--scenes: unknown built-in scene {bad[0]!r} (known: {', '.join(names)})")
    if args.resolution < 8 or args.repeats < 1:
        p.error("--resolution: expected >= 8; --repeats: expected >= 1")
    run(scenes, args.resolution, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
