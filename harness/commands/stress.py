"""``idm-harness stress``: the hard-case suite for every IDM method (``harness/stress.py``).

Per case: finite outputs, bitwise-identical repeats (and one-thread runs), agreement
with the brute-force oracle (disagreements adjudicated by a fine local march), time
and work per method; a per-case table on stdout, ``stress.json`` and an HTML page in
``--out`` (default ``reports/stress/``).

``--scenes SCENE…`` adds the per-case error tables of whole scenes (the camera's
rays; paper vs minmax vs the reference mesh and the oracle) and their flag overlays
on a "special cases" page, e.g. ``idm-harness stress --quick --scenes fig6-spikes
fig13-cube``.

Exit status (the policy is explicit): 1 when a method named in ``--fail-on``
(default ``minmax``) fails any check; the paper method's failures are expected and
reported, not fatal, unless ``--fail-on paper`` (or ``all``).  2 on bad input.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from idm.search import DEFAULT_METHOD, METHODS

from ..errors import UsageError


def add_arguments(parser):
    from . import options as O

    O.add_quick(parser, help="the CI subset (fewer cases and rays)")
    O.add_method(parser, several=True, default=list(METHODS),
                 help=f"IDM methods to check (default {','.join(METHODS)})")
    parser.add_argument("--fail-on", default=DEFAULT_METHOD, metavar="M[,M]|all|none",
                        help=f"methods whose failures make the exit status 1 (default {DEFAULT_METHOD}: the "
                             "other methods' failures are reported, not fatal)")
    O.add_list(parser, "--case", metavar="TEXT", help="run only the cases whose name contains TEXT")
    parser.add_argument("--seed", type=O.count, default=0, help="random seed of the ray sets (default 0)")
    O.add_list(parser, "--scenes", metavar="SCENE", default=[],
               help="also build per-case tables for these scenes' camera rays")
    O.add_resolution(parser, help="camera resolution for --scenes (default: the scene's)")
    O.add_interpolation(parser, help="override the reconstruction of the --scenes")
    O.add_out(parser, "report folder (default reports/stress/)")
    parser.add_argument("--no-report", action="store_true", help="print only; write no files")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    O.add_quiet(parser, help="no per-case progress lines")
    from .run import add_engine_arguments

    add_engine_arguments(parser)


def _methods(text, name):
    if text in ("none", ""):
        return ()
    if text == "all":
        return tuple(METHODS)
    out = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in out if m not in METHODS]
    if bad:
        raise UsageError(f"{name}: unknown method {bad[0]!r} (registered: {', '.join(METHODS)})")
    return out


def scene_file(case):
    """Where a case's scene is written inside the report (``trace`` replays its rays from it)."""
    from ..report.outdir import slugify

    return f"scenes/{slugify(case.name)}.toml"


def replay_command(out, case, method, i):
    """The full ``idm-harness trace`` command that replays ray ``i`` of ``case`` with ``method``: the
    ray searched as the suite searched it (``harness/stress.py``, ``_method_hits``), i.e. from the
    case's ``t_min``, or for a ray that starts on the surface with ``--leaving 0`` (the engine's
    ``leaving_hits``, which searches from the origin)."""
    import shlex

    import numpy as np

    o = " ".join(f"{v:.17g}" for v in case.origins[i])
    d = " ".join(f"{v:.17g}" for v in case.directions[i])
    cmd = f"idm-harness trace {shlex.quote(str(Path(out) / scene_file(case)))} --ray {o} {d} --method {method}"
    if case.on_surface:
        return cmd + " --leaving 0"
    t_min = float(np.broadcast_to(np.asarray(case.t_min, dtype=np.float64), (case.n,))[i])
    return cmd + (f" --t-min {t_min:.17g}" if t_min != 0 else "")


def _worst(results, methods, n=5):
    return [(r, m, i, kind, tm, to) for r in results for m in methods for i, kind, tm, to in r.methods[m].worst[:n]]


def _legend(approx_texels):
    """What the columns of the page's case table count (the text table's legend is ``format_results``')."""
    return ("finite: no NaN or inf on a hit, unit normals; repeat: a second run and a one-thread run give "
            "bitwise-identical results; miss: the oracle hits, the method misses; false: the method hits where "
            "no crossing is; early / late: a hit before / after the oracle's; approx: within "
            f"{approx_texels:g} texel of the oracle's t but beyond the tolerance; oracle missed: thin crossings "
            "the oracle's step skipped, found by the method and verified by a fine local march (not failures); "
            "max |dt|: the largest |t method − t oracle| where both hit, in texels; time: one run of the "
            "case's rays, the method's preparation included; steps: the method's work counter (Hits.steps) "
            "per ray. Bold red: failures.")


def _t(t):
    """A ray's t for the worst-rays table: enough digits to tell the method's from the oracle's."""
    return f"{t:.9g}" if math.isfinite(t) else "miss"


def _code(cmd):
    """A command as HTML code whose line breaks fall only between its words (not after the hyphens
    of its options); copying it gives the command as it is."""
    from ..report import esc

    return "<code>" + " ".join(f'<span style="white-space: nowrap">{esc(w)}</span>' for w in cmd.split(" ")) + \
        "</code>"


def _stress_page(results, methods, totals_, policy, out=None):
    from .. import stress as S
    from ..report import Page, Section, esc, table
    from ..special_cases import texel_length

    from ..report import fmt

    cols = ["finite", "repeat", "miss", "false", "early / late", "approx", "oracle missed",
            "max |dt| (texels)", "time (ms)", "steps (mean)"]
    n_cols = 3 + len(cols) * len(methods)
    # two header rows: the method over its columns; each case's description on a full-width row
    # under its figures, so the table fits a 1440 px window and the descriptions stay readable
    head = ('<thead><tr><th rowspan="2">case</th><th rowspan="2">rays</th><th rowspan="2">oracle hits</th>'
            + "".join(f'<th colspan="{len(cols)}" class="grp">{esc(m)}</th>' for m in methods) + "</tr><tr>"
            + "".join(f"<th>{esc(c)}</th>" for _ in methods for c in cols) + "</tr></thead>")
    body = []
    for r in results:
        cells = [f"<td><b>{esc(r.case.name)}</b></td>", f'<td class="num">{fmt(r.case.n)}</td>',
                 f'<td class="num">{fmt(r.oracle_hits)}</td>']
        for m in methods:
            x = r.methods[m]
            c = x.counts

            def bad(v):
                return f'<td class="num"><b class="bad">{fmt(v)}</b></td>' if v else '<td class="num">0</td>'

            ok = lambda flag: "<td>ok</td>" if flag else '<td><b class="bad">NO</b></td>'     # noqa: E731
            cells += [ok(x.finite), ok(x.repeat), bad(c["miss"]), bad(c["false"]), bad(c["early"] + c["late"]),
                      bad(c["approx"])]
            cells += [f'<td class="num">{fmt(v)}</td>' for v in (c["oracle_missed"], x.dt_max_texels,
                                                                  round(1000 * x.seconds, 1), round(x.steps_mean, 1))]
        body.append('<tr class="case">' + "".join(cells) + "</tr>")
        body.append(f'<tr class="desc"><td colspan="{n_cols}">{esc(r.case.description)}</td></tr>')
    html = f'<table class="stress">{head}<tbody>{"".join(body)}</tbody></table>'
    tot = "".join(f"<li><b>{esc(m)}</b>: {t['rays']} rays, {t['failures']} failing checks/rays, "
                  f"{t['seconds']:.3f} s</li>" for m, t in totals_.items())
    sections = [Section("Policy", f"<p>{esc(policy)}</p><ul>{tot}</ul>"),
                Section("Cases", html + f'<p class="note">{esc(_legend(S.APPROX_TEXELS))}</p>')]
    worst = []
    for r, m, i, kind, tm, to in _worst(results, methods):
        texel = texel_length(r.case.scene)
        dt = (tm - to) / texel if math.isfinite(tm) and math.isfinite(to) else None
        worst.append([r.case.name, m, i, kind, _t(tm), _t(to), dt, _code(replay_command(out, r.case, m, i))])
    if worst:
        sections.append(Section("Worst rays", "<p>The rays of each case and method that fail a check, or "
                                "are farthest from the oracle (up to five). Each replays with the command beside it "
                                "(run from the folder the stress command ran in): the case's scene is written to "
                                "<code>scenes/</code> in this report.</p>" + table(
            ["case", "method", "ray", "outcome", "t method", "t oracle", "t method − t oracle (texels)", "replay"],
            worst, raw_cols=(7,))))
    return Page(slug="stress", title="Stress: hard cases", sections=sections,
                summary="per-case checks of every method (finite, repeatable, against the oracle)")


def main(args):
    import idm

    from .. import special_cases as SC
    from ..engine_check import EngineError
    from .. import stress as S
    from ..report import build_report, check_output_folder
    from ..runner import command_line
    from .run import parse_resolution, scene_overrides

    methods = tuple(dict.fromkeys(args.method))
    if not methods:
        raise UsageError("--method: expected at least one method")
    fail_on = _methods(args.fail_on, "--fail-on")
    from .run import engine_choice

    engine, engine_options = engine_choice(args)
    outside = {}
    if engine and engine not in methods:     # the engine under test: checked like the methods, and fatal
        methods, fail_on = methods + (engine,), fail_on + (engine,)
        outside = {engine: engine_options}
    scenes = []
    if args.scenes:
        res = parse_resolution(args.resolution) if args.resolution else None
        over = scene_overrides(res, args.interpolation)
        scenes = [idm.load_scene(n, overrides=over or None) for n in args.scenes]  # SceneError -> exit 2
    out = Path(args.out) if args.out else Path("reports") / "stress"
    if not args.no_report and not args.list:
        check_output_folder(out)
    cases = S.build_cases(fast=args.quick, seed=args.seed, only=args.case)
    if args.list:
        for c in cases:
            print(f"{c.name:26s} {c.n:5d} rays  {c.description}")
        return 0
    if not cases and not scenes:
        raise UsageError("--case: no case matches " + ", ".join(args.case or []))
    from ..progress import Progress

    t0 = time.perf_counter()
    results = []
    with Progress(len(cases), enabled=not args.quiet) as progress:    # on stderr, before each case: the first
        for k, c in enumerate(cases):                               # run's numba compile is not silent
            progress.step(f"{c.name}: the oracle and {', '.join(methods)} on {c.n} rays"
                          + (" (the first run in a checkout compiles the kernels first: a minute or two)"
                             if k == 0 else ""))
            try:
                r = S.run_case(c, methods, engine_options=outside)
            except EngineError as exc:
                progress.close()
                print(f"idm-harness stress: error: {c.name}: {exc}", file=sys.stderr)
                return 1
            progress.advance()
            results.append(r)
            if not args.quiet:
                progress.close()
                fails = ", ".join(f"{m} {r.methods[m].failures}" for m in methods)
                print(f"  {c.name}: {c.n} rays, failures: {fails}", flush=True)
    text = S.format_results(results, methods) if results else ""
    totals_ = S.totals(results, methods)
    policy = (f"exit status 1 when a method in --fail-on ({', '.join(fail_on) or 'none'}) fails a check; "
              f"failures of the others ({', '.join(m for m in methods if m not in fail_on) or 'none'}) are "
              f"reported, not fatal")
    if results:
        print(text)
    for m, t in (totals_.items() if results else ()):
        print(f"{m}: {t['rays']} rays, {t['failures']} failures (miss {t.get('miss', 0)}, false "
              f"{t.get('false', 0)}, early {t.get('early', 0)}, late {t.get('late', 0)}, approx "
              f"{t.get('approx', 0)}), oracle missed {t.get('oracle_missed', 0)}, {t['seconds']:.3f} s")
    entries = []
    for sc in scenes:
        e = SC.scene_entry(sc, methods=tuple(m for m in methods if m not in outside))   # the project's methods
        entries.append(e)
        print(f"\nspecial cases of {sc.name} ({sc.camera.resolution[0]}x{sc.camera.resolution[1]}):")
        print(SC.format_table(e["table"]))
    print(f"policy: {policy}")
    failed = [m for m in fail_on if m in totals_ and totals_[m]["failures"] > 0]
    doc = {"quick": args.quick, "seed": args.seed, "methods": list(methods), "fail_on": list(fail_on),
           "failed": failed, "wall_seconds": time.perf_counter() - t0, "totals": totals_,
           "cases": [r.to_dict() for r in results],
           "scenes": [{"label": e["label"], **e["table"].to_dict()} for e in entries]}
    if not args.no_report:
        from ..report import Section, esc

        pages = [_stress_page(results, methods, totals_, policy, out)] if results else []
        if entries:
            pages.append(SC.special_cases_page(entries))
        files = {"stress.json": json.dumps(doc, indent=1, default=float), "stress.txt": text + "\n" + policy + "\n"}
        worst = _worst(results, methods)
        files.update({scene_file(r.case): r.case.scene.to_toml() for r, *_ in worst})
        verdict = (f"FAILED: {', '.join(failed)}" if failed else "pass")
        summary = ("<p><b>" + esc(verdict) + "</b>: " + esc(f"{len(results)} cases") + "; "
                   + "; ".join(esc(f"{m}: {t['rays']} rays, {t['failures']} failures, {t['seconds']:.2f} s")
                               for m, t in totals_.items())
                   + (f'; <a href="stress.html">every case</a>' if results else "") + "</p><p>" + esc(policy) + "</p>")
        index = build_report(out, [], title="idm-harness stress", pages=pages, root_files=files,
                             index_sections=[Section("Summary", summary)],
                             command=command_line("stress", ["--quick"] if args.quick else []))
        if worst and not args.quiet:
            first = [w for k, w in enumerate(worst) if k == 0 or (w[0].case.name, w[1]) != (worst[k - 1][0].case.name,
                                                                                            worst[k - 1][1])]
            print(f"worst rays, to replay (the worst of each case and method; all {len(worst)} with their "
                  f"commands in {out / 'stress.html'}):")
            for r, m, i, kind, tm, to in first:
                print(f"  {r.case.name} {m} ray {i} ({kind}): {replay_command(out, r.case, m, i)}")
        print(f"report: {index}")
    if failed:
        print(f"FAILED: {', '.join(failed)}")
        return 1
    return 0
