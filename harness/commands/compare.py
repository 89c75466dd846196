"""``idm-harness compare SCENE FRAME``: judge an outside renderer's frame against the reference.

FRAME is a frame file (``harness.frame_files``: ``.npz`` with the ``Frame`` field names, or
OpenEXR in this project's layout or Blender's multilayer passes).  It is read and checked
first (one line, exit 2, for a file that is not a frame of the scene's camera); then the
certified reference is rendered -- along the camera's pixel-centre rays, or along the
renderer's own rays through its hit points where the frame's points lie off the centres --
and compared with it exactly as ``run`` compares IDM: the same report, ``metrics.json`` and
printed line (``--out``, default ``reports/compare-<scene>/``).  Exit 1 where the reference
failed its oracle check, as for ``run``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError


def add_arguments(parser):
    from . import options as O

    parser.add_argument("scene", metavar="SCENE", help="scene file (format: docs/scenes.md) or built-in scene name")
    parser.add_argument("frame", metavar="FRAME", help="the outside renderer's frame (.npz or .exr)")
    parser.add_argument("--out", metavar="DIR", help="report folder (default reports/compare-<scene>/)")
    parser.add_argument("--layer", metavar="NAME", help="the view layer of a Blender multilayer EXR holding several")
    parser.add_argument("--resolution", metavar="WxH", help="override the camera resolution (must be the frame's)")
    O.add_subdivisions(parser, help="reference mesh grid steps per texel (default: reference_mesh's own)")
    parser.add_argument("--dicing-rate", type=float, default=None, metavar="PX",
                        help="reference mesh dicing rate in pixels (instead of --subdivisions)")
    parser.add_argument("--mesh-tolerance", type=float, default=None, metavar="EPS",
                        help="reference mesh diced to this certified bound, world units")
    parser.add_argument("--facet-reference", action="store_true",
                        help="judge against the reference's facet hits (no exact refinement)")
    parser.add_argument("--no-bump", action="store_true", help="skip the bump-mapping baseline")
    O.add_cache(parser, default=False, what="reference frames",
                where="$IDM_HARNESS_CACHE or ~/.cache/idm-harness; implies --cache")
    parser.add_argument("--no-annotated", action="store_true",
                        help="skip the annotated (colour bar) PNG copies of the error maps")
    O.add_quiet(parser)


def compare_frame(scene, frame_file, **options):
    """``runner.run_scene`` of a frame read by ``frame_files.read_frame`` ((frame, info, rays)): its
    shadow metrics are NaN (not measured) where the file has no shadow."""
    from ..runner import run_scene

    return run_scene(scene, frame=frame_file, **options)


def main(args):
    import idm

    from ..cache import FrameCache
    from ..frame_files import read_frame
    from ..progress import Progress
    from ..report import build_report, check_output_folder
    from ..report.outdir import slugify
    from ..runner import command_line
    from ..service import check_memory
    from .run import parse_resolution, report_failures, scene_overrides, summary_line

    from ..service import check_run_options

    try:
        check_run_options({k: getattr(args, k) for k in ("subdivisions", "dicing_rate", "mesh_tolerance")},
                          spell=lambda key: "--" + key.replace("_", "-"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    res = parse_resolution(args.resolution) if args.resolution else None
    over = scene_overrides(res)
    scene = idm.load_scene(args.scene, overrides=over or None)
    out = Path(args.out) if args.out else Path("reports") / f"compare-{slugify(scene.name)}"
    check_output_folder(out)
    check_memory(scene, args.subdivisions if args.dicing_rate is None and args.mesh_tolerance is None else 1)
    frame_file = read_frame(args.frame, scene, layer=args.layer)          # FrameFileError -> exit 2
    cache = FrameCache(args.cache_dir) if (args.cache or args.cache_dir) else None
    progress = Progress(total=2, enabled=False if args.quiet else None)
    with progress:
        result = compare_frame(scene, frame_file, subdivisions=args.subdivisions, dicing_rate=args.dicing_rate,
                               mesh_tolerance=args.mesh_tolerance, refine=not args.facet_reference,
                               bump=not args.no_bump, cache=cache, progress=progress)
        progress.advance()
        index = build_report(out, [result], title=f"idm-harness compare: {result.label} against {args.frame}",
                             command=command_line("compare", [args.scene, args.frame]), progress=progress,
                             annotated=not args.no_annotated)
    print(summary_line(result))
    print(f"rays: {frame_file[1].describe()}")
    print(f"report: {index}")
    return report_failures("compare", [result])
