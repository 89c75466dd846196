"""``idm-harness sweep [SCENE…]``: speed against error, and how time and memory grow.

For each scene (default ``fig13-cube``) it measures a grid of points (see
``harness/sweep/grid.py``): IDM ``minmax`` over its tolerance, the ``paper``
method, the reference mesh raw over ``subdivisions`` and ``dicing_rate``, bump
mapping, and texture-size and image-size series.  Each point records the median
frame time (compilation excluded and reported apart), rays/s, structure and peak
memory, and errors against the brute-force oracle on a pixel sample.  Points run as
Dask tasks on a local cluster, or on a running one with ``--scheduler``; results are
cached per point, so a rerun computes only what is missing.  The report (HTML with
log-log charts, the Pareto front and a computed headline; CSV, JSON, PNG) goes to
``--out`` (default ``reports/sweep/``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError


def add_arguments(parser):
    from . import options as O

    parser.add_argument("scenes", nargs="*", metavar="SCENE",
                        help="scene files or built-in scene names (default: fig13-cube)")
    O.add_quick(parser, help="a small grid (4 tolerances, k = 1, 2, 256x256, textures up to 1024^2)")
    O.add_resolution(parser, help="camera resolution of the knob and texture-size points (default 512x512, "
                                  "256x256 with --quick; the image-size series keeps its own sizes)")
    O.add_scheduler(parser, "a running Dask scheduler (tcp://host:port) instead of a local cluster")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="workers of the local cluster (default: min(2, CPUs))")
    parser.add_argument("--repeats", type=int, default=None, metavar="N",
                        help="timed repeats per point (default 3; fewer once a point's frames have taken 10 s)")
    parser.add_argument("--truth-rays", type=int, default=None, metavar="N",
                        help="pixels sampled for the oracle's truth per scene variant (default 1500)")
    O.add_out(parser, "report folder (default reports/sweep/)")
    O.add_cache(parser, default=True, what="points", where="$IDM_HARNESS_CACHE/sweep or ~/.cache/idm-harness/sweep")
    parser.add_argument("--list", action="store_true", help="print the points and exit")
    from .run import add_engine_arguments

    add_engine_arguments(parser)
    O.add_quiet(parser)


def engine_point(template, engine, options):
    """A knob point of ``engine`` (with ``options``) at the template point's scene, resolution and
    repeats; an outside engine's point carries the digest of its source (``engine_code``), so the
    point cache never serves a result of other code."""
    from idm.engine import is_builtin

    from ..engine_check import outside_code_digest

    point = dict(template, series=engine, engine=engine, options=dict(options), knob="engine", value=engine,
                 kind="knob", texture_size=None)
    if not is_builtin(engine):
        point["engine_code"] = outside_code_digest(engine)
    return point


def main(args):
    import idm

    from ..engine_check import EngineError

    from ..cache import default_cache_dir
    from ..progress import Progress
    from ..report import check_output_folder
    from ..runner import command_line
    from ..sweep import PointCache, grid, run_points
    from ..sweep.report import build

    names = args.scenes or ["fig13-cube"]
    for opt, lo in (("workers", 1), ("repeats", 1), ("truth_rays", 1)):
        v = getattr(args, opt)
        if v is not None and v < lo:
            raise UsageError(f"--{opt.replace('_', '-')}: expected a positive integer, got {v}")
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--scheduler and --workers: expected at most one of them (the cluster has its own)")
    from .run import engine_choice, parse_resolution

    engine, engine_options = engine_choice(args)
    res = parse_resolution(args.resolution) if args.resolution else None
    points = []
    for n in names:
        scene = idm.load_scene(n)                                    # SceneError -> exit 2, before any work
        points += grid(n, quick=args.quick, length_scale=scene.length_scale(), repeats=args.repeats,
                       resolution=res)
        if engine:                           # the engine under test as one more point on the chart
            points.append(engine_point(points[-1], engine, engine_options))
    if args.list:
        for p in points:
            print(f"{p['scene']:16s} {p['series']:20s} {p['knob']:13s} {p['value']!s:>8s} "
                  f"{p['resolution'][0]}x{p['resolution'][1]} {p['engine']} {p['options']}")
        print(f"{len(points)} points")
        return 0
    out = Path(args.out) if args.out else Path("reports") / "sweep"
    check_output_folder(out)
    root = Path(args.cache_dir) if args.cache_dir else default_cache_dir() / "sweep"
    cache = PointCache(root, enabled=args.cache)
    progress = Progress(total=len(points), enabled=False if args.quiet else None)
    if not args.quiet:
        print(f"sweep: {len(points)} points over {len(names)} scene(s) on "
              f"{args.scheduler or 'a local Dask cluster'}; cache {root if args.cache else 'off'}")
    with progress:
        try:
            rows, info = run_points(points, scheduler=args.scheduler, workers=args.workers, cache=cache,
                                    progress=progress, truth_rays=args.truth_rays)
        except EngineError as exc:
            print(f"idm-harness sweep: error: {exc}", file=sys.stderr)
            return 1
        index = build(out, rows, info, command=command_line("sweep", names))
    from ..sweep.analysis import headline

    for n in names:
        sentence, _ = headline([r for r in rows if r["scene"] == n and r["kind"] == "knob"])
        print(f"{n}: {sentence}")
    print(f"sweep: {info['computed']} points computed, {info['cached']} from the cache, {info['wall_s']:.1f} s")
    print(f"report: {index}")
    return 0
