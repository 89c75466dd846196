"""``idm-harness bench``: IDM against the reference mesh and bump mapping (prints figures).

On one scene (default: the Figure 13 cube, 800x400 texture, 512x512, one light)
it measures, in one run, end-to-end render times (median of ``--repeats``):

* IDM (``idm.render``, method ``minmax`` by default): pyramid build + primary
  rays + attributes + shadow rays + shading;
* the reference mesh (``reference_mesh.render``) at each ``--k``: tessellation +
  BVH build + primary and shadow rays + shading (a new mesh every repeat);
* bump mapping (``idm.render(shading="bump")``).

Each engine runs in its own worker process (``--worker``), so that its peak
resident memory can be told apart: "extra RSS" is the worker's high-water mark
minus its mark after imports and a warm-up render at 16x16 (numba kernels
loaded); "traced" is the peak of an additional run under tracemalloc (numpy
and Python allocations only, not Embree's).  For IDM, "structure" is the
min-max pyramid's bytes (the method's extra memory beyond the texture).

``--all`` instead runs IDM and the default reference mesh
(``reference_mesh.DEFAULT_SUBDIVISIONS``) end to end on every built-in scene, at
512x512 unless ``--resolution`` is given, and prints one row per scene with the
mesh / IDM ratio (the claim that IDM beats the explicit mesh everywhere).

Not a test: the figures depend on the machine and its load; targets are
printed next to the ratios for reference.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc

TARGETS = {"mesh_k1_over_idm": (">=", 1.0), "mesh_k4_over_idm": (">=", 5.0), "idm_over_bump": ("<=", 30.0),
           "idm_structure_over_texture": ("<=", 4.0)}


def add_arguments(parser):
    parser.add_argument("scene", nargs="?", default="fig13-cube",
                        help="scene file or built-in name (default: fig13-cube)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per engine (median reported)")
    parser.add_argument("--k", type=int, action="append", dest="ks",
                        help="reference mesh subdivisions (repeatable; default: 1 and 4)")
    parser.add_argument("--method", default="minmax", help="IDM method (default: minmax)")
    parser.add_argument("--threads", type=int, default=None, help="threads for every engine (default: all cores)")
    parser.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"),
                        help="override the camera resolution")
    parser.add_argument("--engines", default="idm,bump,mesh",
                        help="comma-separated subset of idm,bump,mesh (default: all)")
    parser.add_argument("--json", help="also write the figures as JSON to this path")
    parser.add_argument("--all", action="store_true", dest="all_scenes",
                        help="IDM vs the default reference mesh end to end on every built-in scene "
                             "(512x512 unless --resolution; the scene argument is then not used)")
    parser.add_argument("--worker", help=argparse_suppress())


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS


# --------------------------------------------------------------------------- worker

def _rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _load(args):
    import idm

    scene = idm.load_scene(args.scene)
    if args.resolution:
        scene = scene.with_resolution(*args.resolution)
    return scene


def _render_fn(engine, args):
    import idm

    if engine == "idm":
        return lambda sc: idm.render(sc, method=args.method, threads=args.threads)
    if engine == "bump":
        return lambda sc: idm.render(sc, shading="bump", threads=args.threads)
    import reference_mesh

    if engine == "mesh-default":
        return lambda sc: reference_mesh.render(sc, threads=args.threads)
    k = int(engine.split("-k")[1])
    return lambda sc: reference_mesh.render(sc, subdivisions=k, threads=args.threads)


def _worker(args):
    """Run one engine; print one JSON line."""
    engine = args.worker
    scene = _load(args)
    render = _render_fn(engine, args)
    # warm-up at a tiny resolution: imports, numba cache loads / compiles, Embree start-up
    small = scene.with_resolution(16, 16)
    if engine.startswith("mesh"):
        # a different, tiny scene: the mesh of this one would already be the whole cost
        import idm
        import reference_mesh

        tiny = idm.load_scene({"camera": {"eye": [0, -3, 2], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                          "resolution": [16, 16]},
                               "objects": [{"surface": "plane", "size": [2, 2], "displacement": {
                                   "texture": "noise", "params": {"size": [8, 8], "seed": 1}, "scale": 0.1}}],
                               "lights": [{"kind": "point", "position": [2, -2, 3]}]})
        reference_mesh.render(tiny, subdivisions=1, threads=args.threads)
    else:
        render(small)
    base = _rss()
    totals, phases, stats = [], [], None
    for _ in range(max(1, args.repeats)):
        t0 = time.perf_counter()
        fr = render(scene)
        totals.append(time.perf_counter() - t0)
        stats = fr.stats
        phases.append(dict(stats.get("timings", {})))
        del fr
    peak = _rss()
    tracemalloc.start()
    fr = render(scene)
    traced = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del fr
    out = {"engine": engine, "totals": totals, "phases": phases, "baseline_rss": base, "peak_rss": peak,
           "traced_peak": traced, "rays": stats.get("rays_cast"),
           "structure_bytes": stats.get("structure_bytes"), "texture_bytes": stats.get("texture_bytes"),
           "triangles": stats.get("triangles"), "mesh_bytes": stats.get("bytes"),
           "embree_bytes": stats.get("embree_bytes"), "threads": stats.get("threads"),
           "steps_mean": stats.get("steps_mean")}
    print("BENCH " + json.dumps(out, default=float))
    return 0


# --------------------------------------------------------------------------- driver

def _run_worker(engine, args):
    cmd = [sys.executable, "-m", "harness.commands.bench", args.scene, "--worker", engine,
           "--repeats", str(args.repeats), "--method", args.method]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    if args.resolution:
        cmd += ["--resolution", *map(str, args.resolution)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    for line in proc.stdout.splitlines():
        if line.startswith("BENCH "):
            return json.loads(line[6:])
    raise RuntimeError(f"bench worker {engine} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")


def _mb(x):
    return "-" if x is None else f"{x / 2**20:8.1f}"


def _main_all(args):
    """``--all``: IDM vs the default reference mesh on every built-in scene."""
    import copy

    import idm
    from reference_mesh import DEFAULT_SUBDIVISIONS

    res = tuple(args.resolution) if args.resolution else (512, 512)
    names = idm.builtin_scenes()
    print(f"idm-harness bench --all: {len(names)} built-in scenes at {res[0]}x{res[1]}; IDM ({args.method}) vs the "
          f"default reference mesh (k = {DEFAULT_SUBDIVISIONS}), end to end (preparation + primary and shadow rays "
          f"+ shading); median of {args.repeats} repeat(s); cpu cores: {os.cpu_count()}")
    hdr = f"{'scene':16s} {'IDM s':>8s} {'mesh s':>8s} {'mesh/IDM':>9s}  IDM phases (median s)"
    print(hdr)
    print("-" * (len(hdr) + 40))
    rows = []
    for name in names:
        a = copy.copy(args)
        a.scene, a.resolution = name, list(res)
        r_idm, r_mesh = _run_worker("idm", a), _run_worker("mesh-default", a)
        m_idm, m_mesh = statistics.median(r_idm["totals"]), statistics.median(r_mesh["totals"])
        ph = " ".join(f"{k}={statistics.median(p.get(k, 0.0) for p in r_idm['phases']):.3f}"
                      for k in r_idm["phases"][0] if k != "total")
        print(f"{name:16s} {m_idm:8.3f} {m_mesh:8.3f} {m_mesh / m_idm:9.2f}  {ph}", flush=True)
        rows.append({"scene": name, "idm_s": m_idm, "mesh_s": m_mesh, "mesh_over_idm": m_mesh / m_idm,
                     "idm": r_idm, "mesh": r_mesh})
    slower = [r["scene"] for r in rows if r["mesh_over_idm"] < 1.0]
    print()
    print("IDM faster than the default reference mesh on every scene" if not slower else
          f"IDM NOT faster than the default reference mesh on: {', '.join(slower)}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"resolution": list(res), "subdivisions": DEFAULT_SUBDIVISIONS, "rows": rows}, fh, indent=1,
                      default=float)
    return 0


def main(args):
    if args.worker:
        return _worker(args)
    from harness.errors import UsageError

    import idm

    if args.all_scenes:
        if args.repeats < 1:
            raise UsageError("--repeats: expected a positive integer")
        return _main_all(args)

    try:
        scene = _load(args)
    except idm.SceneError:
        raise
    if args.repeats < 1:
        raise UsageError("--repeats: expected a positive integer")
    ks = args.ks or [1, 4]
    wanted = [e.strip() for e in args.engines.split(",") if e.strip()]
    for e in wanted:
        if e not in ("idm", "bump", "mesh"):
            raise UsageError(f"--engines: expected a subset of idm,bump,mesh, got {e!r}")
    engines = [e for e in ("idm", "bump") if e in wanted] + ([f"mesh-k{k}" for k in ks] if "mesh" in wanted else [])
    W, H = scene.camera.resolution
    tex = sum(o.texture.nbytes for o in scene.objects)
    shapes = ", ".join(f"{o.texture.shape[1]}x{o.texture.shape[0]}" for o in scene.objects)
    print(f"idm-harness bench: scene {scene.name} ({W}x{H}, {len(scene.objects)} object(s), texture {shapes}, "
          f"{len(scene.lights)} light(s)); median of {args.repeats} repeat(s); cpu cores: {os.cpu_count()}")
    results = {}
    for e in engines:
        t0 = time.perf_counter()
        results[e] = r = _run_worker(e, args)
        print(f"  ran {e:8s} in {time.perf_counter() - t0:6.1f} s (threads {r.get('threads')})", flush=True)
    print()
    hdr = (f"{'engine':9s} {'median s':>9s} {'min s':>7s} {'rays':>9s} {'rays/s':>10s} {'extra RSS MB':>12s} "
           f"{'traced MB':>9s}  phases (median s)")
    print(hdr)
    print("-" * (len(hdr) + 30))
    med = {}
    for e, r in results.items():
        m = statistics.median(r["totals"])
        med[e] = m
        keys = list(r["phases"][0].keys())
        ph = " ".join(f"{k}={statistics.median(p.get(k, 0.0) for p in r['phases']):.3f}" for k in keys
                      if k != "total")
        rays = r.get("rays") or 0
        print(f"{e:9s} {m:9.3f} {min(r['totals']):7.3f} {rays:9d} {rays / m:10.0f} "
              f"{_mb(r['peak_rss'] - r['baseline_rss']):>12s} {_mb(r['traced_peak']):>9s}  {ph}")
        extra = []
        if r.get("structure_bytes"):
            extra.append(f"structure {r['structure_bytes'] / 2**20:.2f} MB "
                         f"({r['structure_bytes'] / r['texture_bytes']:.2f}x the texture's {r['texture_bytes'] / 2**20:.2f} MB)")
        if r.get("steps_mean"):
            extra.append(f"mean steps/primary ray {r['steps_mean']:.1f}")
        if r.get("triangles"):
            extra.append(f"{r['triangles']:,} triangles, mesh arrays {_mb(r['mesh_bytes']).strip()} MB, "
                         f"Embree {_mb(r.get('embree_bytes')).strip()} MB")
        if extra:
            print(f"{'':9s} " + "; ".join(extra))
    print()
    ratios = {}
    if "idm" in med:
        for k in ks:
            if f"mesh-k{k}" in med:
                ratios[f"mesh_k{k}_over_idm"] = med[f"mesh-k{k}"] / med["idm"]
        if "bump" in med:
            ratios["idm_over_bump"] = med["idm"] / med["bump"]
        r = results["idm"]
        if r.get("structure_bytes"):
            ratios["idm_structure_over_texture"] = r["structure_bytes"] / tex
        ratios["idm_extra_rss_over_texture"] = (r["peak_rss"] - r["baseline_rss"]) / tex
    print("ratios (medians):")
    for name, val in ratios.items():
        tgt = TARGETS.get(name)
        mark = ""
        if tgt:
            ok = val >= tgt[1] if tgt[0] == ">=" else val <= tgt[1]
            mark = f"   target {tgt[0]} {tgt[1]:g}: {'met' if ok else 'NOT met'}"
        print(f"  {name:30s} {val:8.2f}{mark}")
    if "idm_extra_rss_over_texture" in ratios:
        print("  (extra RSS includes the Frame's per-pixel arrays; structure is the method's own data)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scene": scene.name, "resolution": [W, H], "results": results, "ratios": ratios},
                      fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(prog="idm-harness bench")
    add_arguments(p)
    sys.exit(main(p.parse_args()))
