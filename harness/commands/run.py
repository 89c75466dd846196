"""``idm-harness run [SCENE…]``: render IDM, the reference mesh and bump mapping,
compare them pixel by pixel and write an HTML report.

With no SCENE the built-in ``default`` scene is used.  The report goes to
``--out`` (default ``reports/<scene>/`` for one scene, ``reports/run/`` for
several), written completely or not at all; an existing folder that is not a
previous report is refused (exit 2).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError
from ..safe_text import printable


def add_arguments(parser):
    from idm.search import DEFAULT_METHOD

    from . import options as O

    parser.add_argument("scenes", nargs="*", metavar="SCENE",
                        help="scene files (format: docs/scenes.md) or built-in scene names "
                             "(default: the built-in 'default')")
    O.add_out(parser, "report folder (default reports/<scene>/)")
    O.add_method(parser, default=DEFAULT_METHOD, help=f"IDM method (default {DEFAULT_METHOD})")
    add_engine_arguments(parser)
    parser.add_argument("--tolerance", type=float, default=None,
                        help="IDM tolerance on t, world units (default: 1e-9 x the scene's size)")
    O.add_subdivisions(parser, help="reference mesh grid steps per texel (default: reference_mesh's own)")
    parser.add_argument("--dicing-rate", type=float, default=None, metavar="PX",
                        help="reference mesh dicing rate in pixels (instead of --subdivisions)")
    parser.add_argument("--mesh-tolerance", type=float, default=None, metavar="EPS",
                        help="reference mesh diced until every triangle rays can meet is within EPS world "
                             "units of the exact surface (instead of --subdivisions / --dicing-rate)")
    parser.add_argument("--facet-reference", action="store_true",
                        help="judge against the reference's facet hits (no exact refinement, no per-pixel "
                             "bound; faster, and its own error is unknown)")
    O.add_resolution(parser)
    O.add_interpolation(parser)
    parser.add_argument("--no-bump", action="store_true", help="skip the bump-mapping baseline")
    O.add_cache(parser, default=False, what="reference frames",
                where="$IDM_HARNESS_CACHE or ~/.cache/idm-harness; implies --cache")
    parser.add_argument("--no-annotated", action="store_true",
                        help="skip the annotated (colour bar) PNG copies of the error maps")
    parser.add_argument("--special-cases", action="store_true",
                        help="add the 'special cases' page: per-case error tables of paper vs minmax vs "
                             "the reference and the brute-force oracle (renders the other method too)")
    O.add_quiet(parser)


def add_engine_arguments(parser):
    """``--engine NAME`` and ``--engine-option KEY=VALUE`` (the engine under test, docs/engines.md)."""
    parser.add_argument("--engine", metavar="NAME",
                        help="the engine under test instead of IDM's --method: a built-in engine, an installed "
                             "one (entry point group idm_harness.engines) or MODULE:ATTR (docs/engines.md)")
    from . import options as O

    O.add_pairs(parser, "--engine-option", metavar="KEY=VALUE",
                help="an option of --engine, VALUE a TOML scalar (1e-6, 42, true, \"text\")")


def engine_choice(args):
    """(engine name or None, its options) from ``--engine`` / ``--engine-option``, checked before
    any rendering (UsageError: an unknown engine lists the known ones)."""
    from idm.engine import get_engine

    from ..engine_check import parse_engine_options

    try:
        options = parse_engine_options(args.engine_option)
        if args.engine_option and not args.engine:
            raise ValueError("--engine-option: expected --engine NAME with it")
        if args.engine:
            get_engine(args.engine)
    except ValueError as exc:
        raise UsageError(f"--engine: {exc}" if not str(exc).startswith("--engine") else str(exc)) from None
    return args.engine, options


def summary_line(result):
    """The one line of metrics ``run`` (and ``compare``) print per scene."""
    m = result.comparison.metrics
    return (f"{printable(result.label, False)}: coverage mismatch {m['coverage_mismatch']:.4%} "
            f"({m['coverage_mismatch_interior']:.4%} away from silhouettes), "
            f"position error p99 {m['position_error_texels_p99']:.3g} texels, "
            f"normal p99 {m['normal_angle_deg_p99']:.3g} deg, shadow mismatch {m['shadow_mismatch']:.4%}, "
            f"PSNR {m['image_psnr']:.2f} dB, SSIM {m['image_ssim']:.4f}, ꟻLIP mean {m['image_flip_mean']:.4f}")


def report_failures(command, results):
    """Print each scene's engine or reference failure as one line on stderr; 1 if any, else 0."""
    failed = 0
    for r in results:
        for error in (r.engine_error, r.reference_error):
            if error:
                print(f"idm-harness {command}: error: {printable(r.label, False)}: {printable(error, False)}",
                      file=sys.stderr)
                failed = 1
    return failed


def parse_resolution(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w < 1 or h < 1:
            raise ValueError
    except ValueError:
        raise UsageError(f"--resolution: expected WIDTHxHEIGHT with positive integers (e.g. 128x128), "
                         f"got {text!r}") from None
    return w, h


def scene_overrides(resolution=None, interpolation=None, extra=None):
    over = dict(extra or {})
    if resolution:
        over.setdefault("camera", {})["resolution"] = [int(resolution[0]), int(resolution[1])]
    if interpolation:
        over.setdefault("objects", {}).setdefault("displacement", {})["interpolation"] = interpolation
    return over


def main(args):
    import idm

    from ..cache import FrameCache
    from ..progress import Progress
    from ..report import build_report, check_output_folder
    from ..report.outdir import slugify
    from .. import service
    from ..runner import command_line, run_scene

    names = args.scenes or ["default"]
    knobs = {"tolerance": args.tolerance, "subdivisions": args.subdivisions, "dicing_rate": args.dicing_rate,
             "mesh_tolerance": args.mesh_tolerance}
    try:
        service.check_run_options(knobs, spell=lambda key: "--" + key.replace("_", "-"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    engine, engine_options = engine_choice(args)
    res = parse_resolution(args.resolution) if args.resolution else None
    over = scene_overrides(res, args.interpolation)
    scenes = [idm.load_scene(n, overrides=over or None) for n in names]      # SceneError -> exit 2
    out = Path(args.out) if args.out else Path("reports") / (slugify(scenes[0].name) if len(scenes) == 1 else "run")
    check_output_folder(out)                                                 # before any long work
    for scene in scenes:                                # every scene's size before the first render
        service.check_memory(scene, args.subdivisions if args.dicing_rate is None and args.mesh_tolerance is None else 1)
    cache = None
    if args.cache or args.cache_dir:
        cache = FrameCache(args.cache_dir)

    progress = Progress(total=len(scenes) + 1, enabled=False if args.quiet else None)
    results = []
    with progress:
        for scene in scenes:
            results.append(run_scene(scene, method=args.method, tolerance=args.tolerance,
                                     subdivisions=args.subdivisions, dicing_rate=args.dicing_rate,
                                     mesh_tolerance=args.mesh_tolerance, refine=not args.facet_reference,
                                     bump=not args.no_bump, cache=cache, progress=progress,
                                     engine=engine, engine_options=engine_options))
            progress.advance()
        command = command_line("run", names)
        pages = []
        if args.special_cases:
            from .. import special_cases

            progress.step("special cases: rendering the other method and the brute-force oracle")
            pages = special_cases.report_pages(special_cases.run_entries(results))
        index = build_report(out, results, title="idm-harness run: " + ", ".join(r.label for r in results),
                             command=command, progress=progress, annotated=not args.no_annotated, pages=pages)
    for r in results:
        if not r.engine_error:
            print(summary_line(r))
    print(f"report: {index}")
    return report_failures("run", results)
