"""``idm-harness gate [SUITE]``: run a suite of scenes against metric thresholds.

The suite format: ``docs/suites.md`` (read by ``harness/gate/suite.py``).
The gate writes the report (``--out``, default ``reports/gate-<suite>/``) with
``junit.xml`` and ``summary.json`` inside it, prints one line per breach (scene,
metric, value, threshold) and exits 1 on any breach.  Reference frames are
cached on disk (``harness/cache.py``; ``--no-cache`` turns that off).
``--calibrate`` prints the measured values with suggested thresholds (and
writes ``calibration.toml`` into the report) instead of judging them.
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import interrupts
from ..errors import UsageError
from ..gate.judge import fmt_number
from ..safe_text import printable
from .run import add_engine_arguments, engine_choice


def add_arguments(parser):
    from . import options as O

    parser.add_argument("suite", nargs="?", default="ci", metavar="SUITE",
                        help="suite file (format: docs/suites.md) or built-in suite name (default: ci)")
    O.add_out(parser, "report folder (default reports/gate-<suite>/)")
    O.add_cache(parser, default=True, what="reference frames")
    O.add_method(parser, help="override every scene's IDM method")
    parser.add_argument("--tolerance", type=float, help="override every scene's IDM tolerance")
    O.add_resolution(parser, help="override every scene's camera resolution, e.g. 32x32")
    add_engine_arguments(parser)
    O.add_list(parser, "--only", metavar="LABEL", help="run only the scenes with these labels")
    parser.add_argument("--calibrate", action="store_true",
                        help="measure and suggest thresholds instead of judging (exit 0)")
    parser.add_argument("--margin", type=float, default=3.0,
                        help="with --calibrate: suggested threshold = margin x measured error (default 3)")
    parser.add_argument("--no-annotated", action="store_true",
                        help="skip the annotated (colour bar) PNG copies of the error maps")
    O.add_scheduler(parser, "run the scenes as tasks on this Dask scheduler (tcp://host:port) instead of here")
    O.add_quiet(parser)


def main(args):
    started = time.perf_counter()
    from ..cache import FrameCache
    from ..gate import calibration_rows, duration, load_suite, run_suite
    from ..gate.calibrate import note
    from ..metrics import metric_info
    from ..progress import Progress
    from ..report import check_output_folder
    from ..report.outdir import slugify
    from ..runner import command_line

    engine, engine_options = engine_choice(args)
    from .run import parse_resolution

    res = parse_resolution(args.resolution) if args.resolution else None
    suite = load_suite(args.suite, resolution=res)
    from ..service import check_run_options

    try:
        check_run_options({"tolerance": args.tolerance}, spell=lambda key: "--" + key)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not args.margin >= 1.0:
        raise UsageError(f"--margin: expected a number >= 1, got {args.margin}")
    if args.only:
        known = [s.label for s in suite.scenes]
        missing = [x for x in args.only if x not in known]
        if missing:
            from idm.toml_input import did_you_mean

            raise UsageError(f"--only: expected scene labels of suite {suite.name!r} ({', '.join(known)}), "
                             f"got {', '.join(missing)}{did_you_mean(missing[0], known)}")
        suite.scenes = [s for s in suite.scenes if s.label in args.only]
    out = Path(args.out) if args.out else Path("reports") / f"gate-{slugify(suite.name)}"
    check_output_folder(out)
    from ..service import check_memory

    for entry in suite.scenes:                              # every scene's size before the first render
        check_memory(entry.scene, entry.subdivisions if entry.dicing_rate is None else 1)
    cache = FrameCache(args.cache_dir, enabled=args.cache)
    progress = Progress(total=len(suite.scenes), enabled=False if args.quiet else None)
    with progress:
        results, breaches, wall, index = run_suite(
            suite, out=out, cache=cache, progress=progress, method=args.method, tolerance=args.tolerance,
            engine=engine, engine_options=engine_options,
            annotated=not args.no_annotated, calibrate=args.calibrate, margin=args.margin,
            scheduler=args.scheduler,
            command=command_line("gate", [args.suite]))
    n_checks = sum(len(r.checks) for r in results)
    interrupts.check()                  # a Ctrl-C swallowed on the way is not a pass
    if args.calibrate:
        print(f"gate {printable(suite.name)}: calibration ({len(results)} scenes, {duration(time.perf_counter() - started)}, "
              f"margin {args.margin:g}x)")
        for label, m, direction, value, current, proposed in calibration_rows(results, suite.scenes, args.margin):
            print(f"  {printable(label, False):26s} {m:30s} {metric_info(m)[1] or '-':8s} {direction} suggested {fmt_number(proposed):>11s}  current "
                  f"{'-' if current is None else fmt_number(current):>9s}  ({note(m, value, direction, args.margin)})")
        print(f"report: {index}")
        return 0
    for c in breaches:
        print(printable(c.line(), False))
    verdict = "FAIL" if breaches else "pass"
    print(f"gate {printable(suite.name)}: {verdict}, {len(breaches)} breach{'es' * (len(breaches) != 1)} in {n_checks} "
          f"checks over {len(results)} scenes ({duration(time.perf_counter() - started)} in all, of which "
          f"{duration(wall)} rendering and comparing; reference cache {cache.hits} hits, "
          f"{cache.misses} misses{'' if cache.enabled else ', off'})")
    print(f"report: {index}")
    return 1 if breaches else 0
