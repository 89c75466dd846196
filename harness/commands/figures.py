"""``idm-harness figures [--out DIR] [--only FIG...]``: the paper's figures reproduced side by
side, and its claims measured (``harness.figures``).

One panel per figure row of the paper (1-2, 3a/3b/6b, 6a, 9-12, 13-14a/b, 15-16), each with
the paper's captions, what it says, the built-in scene, our images in the paper's pairing
and the metrics of IDM (and bump mapping) against the reference mesh; a claims table with
our measurement and a verdict per claim.  ``--only 13`` renders the panel of Figure 13
(and measures only its claims).  Output (default ``reports/figures/``), written completely
or not at all: ``index.html`` (claims), ``figures.html`` (panels), ``figures/<panel>/*.png``,
``claims.json``, ``figures.json``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError
from ..figures.common import DEFAULT_RESOLUTION


def add_arguments(parser):
    from . import options as O

    O.add_out(parser, "gallery folder (default reports/figures/)")
    O.add_list(parser, "--only", metavar="FIG",
               help="render only the panels of these figures (e.g. 13, 14a, 1); default all")
    O.add_resolution(parser, help=f"camera resolution of every figure scene (default {DEFAULT_RESOLUTION[0]}x"
                                  f"{DEFAULT_RESOLUTION[1]})")
    O.add_quiet(parser)


def main(args):
    from ..figures import Context, build_gallery, select
    from ..progress import Progress
    from ..report import check_output_folder
    from ..runner import command_line
    from ..service import check_memory
    from .run import parse_resolution

    try:
        panels = select(args.only)
    except ValueError as exc:
        raise UsageError(f"--only: {exc}") from None
    res = parse_resolution(args.resolution) if args.resolution else DEFAULT_RESOLUTION
    out = Path(args.out) if args.out else Path("reports") / "figures"
    check_output_folder(out)
    ctx = Context(resolution=res)
    for panel in panels:                        # memory budget (--memory-limit), before any rendering
        for name in panel.scenes:
            check_memory(ctx.scene(name))
    progress = Progress(total=len(panels), enabled=False if args.quiet else None)
    with progress:
        ctx.progress = progress
        index, claims = build_gallery(out, panels, ctx, command=command_line("figures", args.only or []))
    for c in claims:
        if c["verdict"] != "not measured":
            print(f"{c['key']}: {c['verdict']} — {c['measurement']}")
    print(f"figures: {index.parent / 'figures.html'}")
    print(f"report: {index}")
    return 0
