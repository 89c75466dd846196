"""``idm-harness bench``: IDM against the reference mesh and bump mapping (prints figures).

On one scene (default: the Figure 13 cube, 800x400 texture, 512x512, one light)
it measures, in one run, end-to-end render times (median of ``--repeats``):

* IDM (``idm.render``, method ``minmax`` by default): pyramid build + primary
  rays + attributes + shadow rays + shading;
* the reference mesh (``reference_mesh.render``) at each ``--subdivisions`` (``-k``): tessellation +
  BVH build + primary and shadow rays + shading (a new mesh every repeat);
* bump mapping (``idm.render(shading="bump")``).

Each engine runs in a fresh process (``harness.measure.fresh``), so that its peak
resident memory can be told apart: "extra RSS" is the worker's high-water mark
minus its mark after imports and a warm-up render at 16x16 (numba kernels
loaded); "traced" is the peak of an additional run under tracemalloc (numpy
and Python allocations only, not Embree's).  For IDM, "structure" is the
min-max pyramid's bytes (the method's extra memory beyond the texture).

``--all`` instead runs IDM and the default reference mesh
(``reference_mesh.DEFAULT_SUBDIVISIONS``) end to end on every built-in scene, at
512x512 unless ``--resolution`` is given, and prints one row per scene with the
mesh / IDM ratio (the claim that IDM beats the explicit mesh everywhere); its exit
status is 1 when IDM is slower on some scene.

Targets: the ratios in ``TARGETS`` are the project's performance goals on this
scene (IDM faster than the reference mesh, a bounded cost over bump mapping, a
bounded pyramid).  Each is printed as met or NOT met, and **the exit status is 1
when a target is NOT met** (0 when every target printed is met; ratios without a
target are informational).  The figures depend on the machine and its load: read
a NOT met on a busy machine with that in mind, and rerun.  Exit 2 on bad input.

Before anything runs, ``bench`` prints its plan (engines, repeats, threads) and,
unless ``--quiet``, one line per finished repeat of each engine.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import sys
import time
import tracemalloc

TARGETS = {"mesh_k1_over_idm": (">=", 1.0), "mesh_k4_over_idm": (">=", 5.0), "idm_over_bump": ("<=", 30.0),
           "idm_structure_over_texture": ("<=", 4.0)}


def add_arguments(parser):
    from idm.search import DEFAULT_METHOD

    from . import options as O

    parser.add_argument("scene", nargs="?", default="fig13-cube",
                        help="scene file (format: docs/scenes.md) or built-in name (default: fig13-cube)")
    parser.add_argument("--repeats", type=int, default=3, metavar="N",
                        help="timed repeats per engine (median reported; default 3)")
    O.add_subdivisions(parser, several=True, help="reference mesh subdivisions (default: 1 and 4)")
    O.add_method(parser, default=DEFAULT_METHOD, help=f"IDM method (default: {DEFAULT_METHOD})")
    parser.add_argument("--threads", type=int, default=None, metavar="N",
                        help="threads for every engine (default: all cores; more than the cores are clamped)")
    O.add_resolution(parser)
    from .run import add_engine_arguments

    add_engine_arguments(parser)
    O.add_list(parser, "--engines", metavar="E", default=["idm", "bump", "mesh"],
               help="engines to time, of idm, bump, mesh (default: all)")
    O.add_json(parser, "also write the figures as JSON to PATH")
    O.add_quiet(parser, help="no per-repeat progress lines")
    parser.add_argument("--all", action="store_true", dest="all_scenes",
                        help="IDM vs the default reference mesh end to end on every built-in scene "
                             "(512x512 unless --resolution; the scene argument is then not used)")
def write_json(path, doc):
    """``--json PATH``: the figures as JSON in PATH, or on stdout for ``-``."""
    text = json.dumps(doc, indent=1, default=float)
    if path == "-":
        print(text)
        return
    with open(path, "w") as fh:
        fh.write(text + "\n")


def available_threads():
    """The most threads an engine can use here: the CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def judge_targets(ratios, targets=None):
    """[(name, value, op, bound, met)] for every ratio that has a target."""
    targets = TARGETS if targets is None else targets
    out = []
    for name, val in ratios.items():
        if name in targets:
            op, bound = targets[name]
            out.append((name, val, op, bound, val >= bound if op == ">=" else val <= bound))
    return out


# --------------------------------------------------------------------------- worker

def _rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _load(scene_name, resolution):
    import idm

    from .run import parse_resolution

    scene = idm.load_scene(scene_name)
    if resolution:
        scene = scene.with_resolution(*parse_resolution(resolution))
    return scene


def _render_fn(engine, method, threads, engine_options=None):
    """A function scene -> harness.service.Rendered for one bench engine (facet meshes for the
    reference: the bench times the mesh route itself).  ``method`` is the engine under test's
    name (an IDM method, or ``--engine``'s), ``engine_options`` its options."""
    from idm.engine import is_builtin

    from .. import service

    threads = {"threads": threads}
    if engine == "idm":
        role, name = "idm", method
        options = {**threads, **(engine_options or {})} if is_builtin(method) else dict(engine_options or {})
    elif engine == "bump":
        role, name, options = "bump", None, threads
    elif engine == "mesh-default":
        role, name, options = "reference", None, {**threads, "refine": False}
    else:
        role, name, options = "reference", None, {**threads, "refine": False,
                                                  "subdivisions": int(engine.split("-k")[1])}
    return lambda sc: service.render(role, sc, engine=name, options=options, measure_memory=False)


def worker(engine, scene_name, resolution, repeats, method, threads, engine_options=None):
    """Run one engine ``repeats`` times (in a fresh process: ``harness.measure.fresh``); its figures."""
    scene = _load(scene_name, resolution)
    render = _render_fn(engine, method, threads, engine_options)
    # warm-up at a tiny resolution: imports, numba cache loads / compiles, Embree start-up
    small = scene.with_resolution(16, 16)
    if engine.startswith("mesh"):
        # a different, tiny scene: the mesh of this one would already be the whole cost
        import idm

        tiny = idm.load_scene({"camera": {"eye": [0, -3, 2], "look_at": [0, 0, 0], "up": [0, 0, 1],
                                          "resolution": [16, 16]},
                               "objects": [{"surface": "plane", "size": [2, 2], "displacement": {
                                   "texture": "noise", "params": {"size": [8, 8], "seed": 1}, "scale": 0.1}}],
                               "lights": [{"kind": "point", "position": [2, -2, 3]}]})
        render(tiny)
    else:
        render(small)
    print("PROGRESS warm-up done (imports, kernels, start-up)", flush=True)
    base = _rss()
    totals, phases, stats = [], [], None
    n = max(1, repeats)
    for i in range(n):
        r = render(scene)
        fr = r.frame
        totals.append(r.wall)
        stats = fr.stats
        phases.append(dict(stats.get("timings", {})))
        del fr
        print(f"PROGRESS repeat {i + 1}/{n}: {totals[-1]:.2f} s", flush=True)
    peak = _rss()
    tracemalloc.start()
    fr = render(scene).frame
    traced = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del fr
    out = {"engine": engine, "totals": totals, "phases": phases, "baseline_rss": base, "peak_rss": peak,
           "traced_peak": traced, "rays": stats.get("rays_cast"),
           "structure_bytes": stats.get("structure_bytes"), "texture_bytes": stats.get("texture_bytes"),
           "triangles": stats.get("triangles"), "mesh_bytes": stats.get("bytes"),
           "embree_bytes": stats.get("embree_bytes"), "threads": stats.get("threads"),
           "steps_mean": stats.get("steps_mean")}
    return out


# --------------------------------------------------------------------------- driver

class WorkerFailed(RuntimeError):
    """A bench worker process ended without its figures."""


def _run_worker(engine, args, quiet=False):
    from ..measure.fresh import FreshProcessFailed, run

    env = {"IDM_MEMORY_LIMIT": str(args.memory_limit)} if getattr(args, "memory_limit", None) else {}
    t0 = time.perf_counter()

    def progress(text):
        if not quiet:
            print(f"  {engine:8s} {text}  ({time.perf_counter() - t0:.0f} s so far)", flush=True)

    try:
        return run(worker, engine, args.scene, args.resolution, args.repeats, args.method, args.threads,
                   getattr(args, "engine_options", None), env=env, on_progress=progress)                   # the workers' memory budget too
    except FreshProcessFailed as exc:
        raise WorkerFailed(f"bench worker {engine}: {exc}") from None


def _mb(x):
    return "-" if x is None else f"{x / 2**20:8.1f}"


def _main_all(args):
    """``--all``: IDM vs the default reference mesh on every built-in scene."""
    import copy

    import idm
    from reference_mesh import DEFAULT_SUBDIVISIONS

    from .run import parse_resolution

    res = parse_resolution(args.resolution) if args.resolution else (512, 512)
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
        a.scene, a.resolution = name, f"{res[0]}x{res[1]}"
        try:
            r_idm, r_mesh = _run_worker("idm", a, quiet=True), _run_worker("mesh-default", a, quiet=True)
        except WorkerFailed as exc:
            print(f"idm-harness bench: error: {exc}", file=sys.stderr)
            return 1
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
        write_json(args.json, {"resolution": list(res), "subdivisions": DEFAULT_SUBDIVISIONS, "rows": rows})
    return 1 if slower else 0


def main(args):
    from harness.errors import UsageError

    from .run import parse_resolution

    if args.resolution:
        parse_resolution(args.resolution)                  # UsageError -> exit 2
    if args.repeats < 1:
        raise UsageError(f"--repeats: expected a positive integer, got {args.repeats}")
    ks = args.subdivisions or [1, 4]
    for k in ks:
        if k < 1:
            raise UsageError(f"--subdivisions: expected a positive integer (reference mesh subdivisions), got {k}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads: expected a positive integer, got {args.threads}")
    from .run import engine_choice

    engine, args.engine_options = engine_choice(args)
    if engine:
        args.method = engine                  # the engine under test takes IDM's place
    wanted = list(args.engines)
    if not wanted:
        raise UsageError("--engines: expected a subset of idm,bump,mesh, got nothing")
    for e in wanted:
        if e not in ("idm", "bump", "mesh"):
            raise UsageError(f"--engines: expected a subset of idm,bump,mesh, got {e!r}")
    if args.all_scenes:
        return _main_all(args)
    scene = _load(args.scene, args.resolution)             # SceneError -> exit 2
    cores = available_threads()
    asked = args.threads
    if asked is not None and asked > cores:
        args.threads = cores
    threads_text = (f"{args.threads or cores}" + (f" (asked for {asked}, clamped to the {cores} cores)"
                                                  if asked is not None and asked > cores else
                                                  "" if asked is not None else " (all cores)"))
    engines = [e for e in ("idm", "bump") if e in wanted] + ([f"mesh-k{k}" for k in ks] if "mesh" in wanted else [])
    from harness.service import check_memory

    check_memory(scene, max(ks) if "mesh" in wanted else 1, "a smaller --subdivisions")            # before any worker starts
    W, H = scene.camera.resolution
    tex = sum(o.texture.nbytes for o in scene.objects)
    shapes = ", ".join(f"{o.texture.shape[1]}x{o.texture.shape[0]}" for o in scene.objects)
    print(f"idm-harness bench: scene {scene.name} ({W}x{H}, {len(scene.objects)} object(s), texture {shapes}, "
          f"{len(scene.lights)} light(s)); median of {args.repeats} repeat(s); threads {threads_text}")
    what = {"idm": f"IDM ({args.method})", "bump": "bump mapping"}
    plan = ", ".join(what[e] if e in what else f"reference mesh k = {e.split('-k')[1]}" for e in engines)
    print(f"plan: {plan}; each in its own process: a warm-up at 16x16, {args.repeats} timed render(s) and one "
          f"traced render (the reference mesh at large k is the slowest: its mesh grows as k^2)", flush=True)
    results = {}
    for e in engines:
        t0 = time.perf_counter()
        try:
            results[e] = r = _run_worker(e, args, quiet=args.quiet)
        except WorkerFailed as exc:
            print(f"idm-harness bench: error: {exc}", file=sys.stderr)
            return 1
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
                         f"({r['structure_bytes'] / r['texture_bytes']:.2f}x the texture's "
                         f"{r['texture_bytes'] / 2**20:.2f} MB)")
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
    judged = {name: (op, bound, met) for name, _, op, bound, met in judge_targets(ratios)}
    for name, val in ratios.items():
        mark = ""
        if name in judged:
            op, bound, met = judged[name]
            mark = f"   target {op} {bound:g}: {'met' if met else 'NOT met'}"
        else:
            mark = "   (informational, no target)"
        print(f"  {name:30s} {val:8.2f}{mark}")
    if "idm_extra_rss_over_texture" in ratios:
        print("  (extra RSS includes the Frame's per-pixel arrays; structure is the method's own data)")
    missed = [name for name, (_, _, met) in judged.items() if not met]
    if judged:
        print(f"targets: {len(judged) - len(missed)} of {len(judged)} met"
              + (f"; NOT met: {', '.join(missed)} (exit status 1)" if missed else ""))
    if args.json:
        write_json(args.json, {"scene": scene.name, "resolution": [W, H], "threads": args.threads or cores,
                               "threads_asked": asked, "results": results, "ratios": ratios,
                               "targets": {n: {"op": op, "bound": b, "met": m} for n, (op, b, m) in judged.items()}})
    return 1 if missed else 0


if __name__ == "__main__":
    from harness.cli import main as cli_main

    sys.exit(cli_main(["bench", *sys.argv[1:]]))
