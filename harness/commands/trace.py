"""``idm-harness trace SCENE --pixel X Y`` (or ``--ray OX OY OZ DX DY DZ``): every step
of the texture-space search for one ray, and a picture of the ray's trajectory in
texture space over the height map (like the paper's Figures 9 and 10).

For ``--method paper`` the paper's kernel runs with event recording (the same code
as the renderer, ``idm.search.paper.trace_ray``): the pieces of the ray inside the
shell, every searched box with its min/max, the decisions (abandon, new bounds,
where M was taken), each final texel solve and the root.  ``--method minmax``
runs the minmax kernel with event recording (``idm.search.minmax.trace_ray``, the
renderer's own search): the shell pieces, every segment popped from the stack
with its height interval, the cells its (u, v) extent covers and their T bounds,
the decision (discarded, split, root solve) and the root.

``--t-min T`` starts the search at t = T (``idm.intersect``'s ``t_min``); ``--leaving K`` says the
``--ray`` starts on object K's surface and leaves it: that object is searched with sense +1 (only a
crossing into its solid counts), as the engine's ``leaving_hits`` does for shadow rays and the
stress suite's on-surface rays, so the origin's own root is not returned.  For either, the
reference mesh, which traces whole rays from t = 0, is not asked; the oracle starts at T, or (as the
stress suite's does) one of its sixteenth-of-a-texel steps past the origin.

``--method`` defaults to ``idm.search.DEFAULT_METHOD`` (minmax), the method ``run``
and ``gate`` render with, so tracing a pixel seen in a report reproduces its hit.

Output: the steps as a table on stdout (``-q``: the result line only) (``--json``: the same as JSON), and in the
``--out`` folder (default ``reports/trace/<scene>-<ray>-<method>/``) ``trace.json``
and one ``trace-object<K>.png`` per object the ray reaches (drawn by
``harness/report/trace_plot.py``, which the ``figures`` gallery's Figures 9-12 share).  Nothing is written
outside that folder.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from idm.scene import LENGTH_RANGE, unit_vector
from idm.search import DEFAULT_METHOD

from ..errors import UsageError
from ..report.trace_plot import draw, trace_page
from ..tracing import trace_object


def add_arguments(parser):
    from . import options as O

    parser.add_argument("scene", metavar="SCENE",
                        help="a scene file (format: docs/scenes.md) or a built-in scene name")
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--pixel", nargs=2, type=int, metavar=("X", "Y"),
                   help="the camera ray through pixel (X from the left, Y from the top)")
    g.add_argument("--ray", nargs=6, type=float, metavar=("OX", "OY", "OZ", "DX", "DY", "DZ"),
                   help="a world ray: origin and direction (normalised here unless it is already)")
    O.add_method(parser, default=DEFAULT_METHOD,
                 help=f"search method to trace (default {DEFAULT_METHOD}, as for run and gate, so a pixel of a "
                      f"report traces to the same hit)")
    parser.add_argument("--object", type=int, default=None, metavar="K",
                        help="trace only object K (default: every object whose shell the ray reaches)")
    parser.add_argument("--t-min", type=float, default=0.0, metavar="T",
                        help="the search starts at t = T along the ray (default 0; idm.intersect's t_min)")
    parser.add_argument("--leaving", type=int, default=None, metavar="K",
                        help="the --ray starts on object K's surface and leaves it: only a crossing into that "
                             "object's solid counts there (sense +1), so its own root at the origin is not "
                             "returned, as for shadow rays and the stress suite's on-surface rays")
    O.add_resolution(parser, help="override the camera resolution (for --pixel)")
    O.add_interpolation(parser)
    O.add_out(parser, "output folder (default reports/trace/<scene>-<ray>-<method>/, one per ray)")
    O.add_json(parser, "write the trace as JSON to PATH too")
    parser.add_argument("--no-picture", action="store_true", help="skip the trajectory pictures")
    parser.add_argument("--max-events", type=int, default=20000, metavar="N",
                        help="record at most N events per object (default 20000)")
    O.add_quiet(parser, help="print only the result and the output folder, not every step")


# --------------------------------------------------------------------------- the trace

def _ray_from_args(scene, args):
    if args.pixel is not None:
        x, y = args.pixel
        W, H = scene.camera.resolution
        if not (0 <= x < W and 0 <= y < H):
            raise UsageError(f"--pixel: expected 0 <= X < {W} and 0 <= Y < {H} (the camera's resolution), "
                             f"got {x} {y}")
        d = scene.camera.pixel_directions(np.array([float(x)]), np.array([float(y)]))[0]
        return scene.camera.eye.copy(), d, f"px{x}-{y}-{W}x{H}", f"pixel ({x}, {y})"
    vals = np.asarray(args.ray, dtype=np.float64)
    if not np.all(np.isfinite(vals)):
        raise UsageError("--ray: expected six finite numbers")
    o, d = vals[:3], vals[3:]
    hi = LENGTH_RANGE[1]
    if not np.max(np.abs(o)) <= hi:
        raise UsageError(f"--ray: expected an origin with coordinates within +-{hi:g} world units "
                         f"(idm.scene.LENGTH_RANGE), got {o.tolist()}")
    if not np.max(np.abs(d)) > 0:
        raise UsageError("--ray: expected a non-zero direction")
    # A direction already normalised elsewhere (a stress case's, a report's) is used as given, so the
    # replay is bit for bit the ray that was cast: normalising v / |v| in float64 leaves |d| within
    # about 3 ulps of 1 (the norm's sum of 3 squares and sqrt, then the division), so 4 eps decides.
    if not abs(float(np.linalg.norm(d)) - 1.0) <= 4 * np.finfo(np.float64).eps:
        d = unit_vector(d)
    start = [] if args.t_min == 0 and args.leaving is None else \
        [args.t_min, -1.0 if args.leaving is None else float(args.leaving)]
    digest = hashlib.sha256(np.concatenate([o, d, start]).astype("<f8").tobytes()).hexdigest()[:10]
    name, text = f"ray-{digest}", "world ray"                 # a folder of its own per ray (and start)
    if args.leaving is not None:
        name, text = f"{name}-leaving{args.leaving}", f"world ray leaving object {args.leaving}"
    elif args.t_min != 0:
        text = f"world ray from t = {args.t_min:.9g}"
    return o, d, name, text


def _check_start(args):
    """--t-min and --leaving against each other and --pixel (one-line errors, before the scene loads)."""
    if not (math.isfinite(args.t_min) and args.t_min >= 0):
        raise UsageError(f"--t-min: expected a finite number >= 0 (where the search starts along the ray), "
                         f"got {args.t_min:g}")
    if args.leaving is None:
        return
    if args.pixel is not None:
        raise UsageError("--leaving: expected a --ray that starts on the object's surface, not --pixel (a camera "
                         "ray starts at the eye)")
    if args.t_min != 0:
        raise UsageError(f"--leaving: a ray leaving a surface is searched from its origin (t = 0), as shadow rays "
                         f"are; expected no --t-min with it, got --t-min {args.t_min:g}")


def _fmt_events(entry, flag_names):
    lines = [f"object {entry['object']} ({entry['surface']} '{entry['name']}'): "
             + (f"hit t = {entry['t']:.12g}, (u, v) = ({entry['u']:.6f}, {entry['v']:.6f})"
                if math.isfinite(entry["t"]) else "miss")
             + f", flags {', '.join(flag_names(entry['flags'])) or '-'}, work counter {entry['steps']} "
               f"(Hits.steps), {len(entry['events'])} events recorded"]
    if entry["note"]:
        lines.append("  " + entry["note"])
    if not entry["pieces"]:
        lines.append("  the ray does not reach the shell")
    if entry["events"]:
        lines.append(f"  {'#':>4s} {'step':7s} {'depth':>5s} {'t_a':>14s} {'t_b':>14s}  decision")
        for i, e in enumerate(entry["events"]):
            lines.append(f"  {i:4d} {e['type']:7s} {e['depth']:5d} {e['ta']:14.9g} {e['tb']:14.9g}  {e['text']}")
        if entry["truncated"]:
            lines.append("  ... more events than --max-events were recorded")
    return "\n".join(lines)


def ground_truth(scene, o, d, result, t_min=0.0, leaving=None):
    """The same ray through the certified reference mesh and the brute-force oracle (independent of IDM).

    The oracle searches from ``t_min``, or for a ray ``leaving`` an object's surface as the stress
    suite's oracle does (``harness/stress.py``): at the suite's step (a sixteenth of a texel, fine
    enough for a re-entry near the origin) from one step past the origin (it cannot tell the origin's
    own root).  The reference traces whole rays from t = 0 only, so for those rays it is not asked."""
    import reference_mesh

    from .. import brute_force

    if leaving is not None:
        from ..special_cases import texel_length
        from ..stress import StressCase

        step = texel_length(scene) * StressCase.bf_step_texels
    else:
        step = brute_force.default_step(scene)
    ora_t_min = step if leaving is not None else float(t_min)
    ora = brute_force.intersect(scene, o[None, :], d[None, :], t_min=ora_t_min, step=step)
    if leaving is not None:
        why = (f"the ray starts on object {leaving}'s surface, and reference_mesh.intersect traces whole rays "
               f"from t = 0, where it would answer the origin's own root")
    elif t_min != 0:
        why = (f"reference_mesh.intersect traces whole rays from t = 0 only, and this one starts at "
               f"t = {t_min:.9g}")
    else:
        why = None
    if why is None:
        ref = reference_mesh.intersect(scene, o[None, :], d[None, :], refine=True)
        reference = {"asked": True, "hit": bool(ref.hit[0]), "t": float(ref.t[0]), "bound": float(ref.bound[0]),
                     "uncertain": bool(ref.uncertain[0]), "object": int(ref.object_id[0]),
                     "subdivisions": reference_mesh.DEFAULT_SUBDIVISIONS}
    else:
        reference = {"asked": False, "why": why}
    out = {"reference": reference,
           "oracle": {"hit": bool(ora.hit[0]), "t": float(ora.t[0]), "object": int(ora.object_id[0]),
                      "t_min": ora_t_min, "step": step}}
    for v in out.values():
        if v.get("asked", True):
            v["agrees"] = v["hit"] == result["hit"]
            v["t_minus_truth"] = result["t"] - v["t"] if v["hit"] and result["hit"] else None
    return out


def truth_lines(result, truth):
    ref, ora = truth["reference"], truth["oracle"]

    def diff(v):
        if not v["agrees"]:
            return "DISAGREES (" + ("hit" if v["hit"] else "miss") + " where the method " + \
                ("hits" if result["hit"] else "misses") + ")"
        return f"method - it = {v['t_minus_truth']:.3g}" if v["t_minus_truth"] is not None else "both miss"

    if ref.get("asked", True):
        r = (f"hit t = {ref['t']:.12g} +- {ref['bound']:.3g}" + (" (uncertain: no proof)" if ref["uncertain"] else "")
             if ref["hit"] else "miss")
        ref_line = f"reference (certified mesh, k = {ref['subdivisions']}): {r}; {diff(ref)}"
    else:
        ref_line = f"reference (certified mesh): not asked: {ref['why']}"
    o = f"hit t = {ora['t']:.12g}" if ora["hit"] else "miss"
    start = f", from t = {ora['t_min']:.3g}" if ora.get("t_min") else ""
    return [ref_line, f"oracle (brute-force march{start}): {o}; {diff(ora)}"]


def _command(args):
    ray = (f"--pixel {args.pixel[0]} {args.pixel[1]}" if args.pixel is not None
           else "--ray " + " ".join(f"{x:.17g}" for x in args.ray))
    extra = [f"--method {args.method}"]
    if args.resolution:
        extra.append(f"--resolution {args.resolution}")
    if args.interpolation:
        extra.append(f"--interpolation {args.interpolation}")
    if args.object is not None:
        extra.append(f"--object {args.object}")
    if args.t_min != 0:
        extra.append(f"--t-min {args.t_min:.17g}")
    if args.leaving is not None:
        extra.append(f"--leaving {args.leaving}")
    import shlex

    return f"idm-harness trace {shlex.quote(args.scene)} {ray} " + " ".join(extra)


# --------------------------------------------------------------------------- command

def main(args):
    import idm
    from idm.hits import flag_names

    from ..report import check_output_folder
    from ..report.outdir import report_folder
    from ..report.outdir import slugify
    from .run import parse_resolution, scene_overrides

    _check_start(args)
    res = parse_resolution(args.resolution) if args.resolution else None
    over = scene_overrides(res, args.interpolation)
    scene = idm.load_scene(args.scene, overrides=over or None)
    if args.max_events < 1:
        raise UsageError(f"--max-events: expected a positive integer, got {args.max_events}")
    o, d, ray_name, ray_text = _ray_from_args(scene, args)
    if args.object is not None and not 0 <= args.object < len(scene.objects):
        raise UsageError(f"--object: expected 0 .. {len(scene.objects) - 1}, got {args.object}")
    if args.leaving is not None and not 0 <= args.leaving < len(scene.objects):
        raise UsageError(f"--leaving: expected an object index 0 .. {len(scene.objects) - 1}, got {args.leaving}")
    out = Path(args.out) if args.out else Path("reports") / "trace" / slugify(f"{scene.name}-{ray_name}-{args.method}")
    check_output_folder(out)

    if args.leaving is None:
        first = idm.intersect(scene, o[None, :], d[None, :], t_min=args.t_min, method=args.method)
    else:          # the engine's own search for rays leaving a surface (shadow rays, stress on-surface)
        from idm.engine import get_engine

        first = get_engine(args.method)(scene).leaving_hits(o[None, :], d[None, :], np.array([args.leaving]),
                                                             np.ones(1, np.int8))
    result = {"hit": bool(first.hit[0]), "t": float(first.t[0]), "object": int(first.object_id[0]),
              "uv": first.uv[0].tolist(), "position": first.position[0].tolist(),
              "flags": flag_names(first.flags[0]), "steps": int(first.steps[0])}
    ks = [args.object] if args.object is not None else range(len(scene.objects))
    entries, locals_ = [], []
    for k in ks:
        entry, ol, dl = trace_object(scene.objects[k], k, o, d, args.method, args.max_events, t_min=args.t_min,
                                     sense=1 if k == args.leaving else 0)
        if args.object is None and not entry["pieces"]:
            continue
        entries.append(entry)
        locals_.append((k, ol, dl))
    truth = ground_truth(scene, o, d, result, t_min=args.t_min, leaving=args.leaving)
    doc = {"scene": scene.name, "method": args.method, "ray": {"origin": o.tolist(), "direction": d.tolist(),
           "pixel": list(args.pixel) if args.pixel is not None else None, "t_min": args.t_min,
           "leaving": args.leaving}, "result": result, "truth": truth,
           "objects": entries}
    json_text = json.dumps(doc, indent=1, default=float)
    with report_folder(out, meta={"command": "trace"}) as tmp:
        (tmp / "trace.json").write_text(json_text, encoding="utf-8")
        pictures = {}
        if not args.no_picture:
            for entry, (k, ol, dl) in zip(entries, locals_):
                title = (f"{scene.name}  {ray_text}  method {args.method}  object {k}: "
                         + (f"hit t = {entry['t']:.9g}" if math.isfinite(entry['t']) else "miss"))
                pictures[k] = f"trace-object{k}.png"
                draw(entry, scene.objects[k], ol, dl, tmp / pictures[k], title)
        (tmp / "index.html").write_text(trace_page(doc, ray_text, pictures, flag_names,
                                                   command=_command(args)), encoding="utf-8")
    if args.json not in (None, "-"):
        Path(args.json).write_text(json_text + "\n", encoding="utf-8")
    if args.json == "-":
        print(json_text)
    else:
        print(f"{scene.name}: {ray_text}: origin {np.round(o, 9).tolist()}, direction {np.round(d, 9).tolist()}")
        print(f"method {args.method}: " + (f"hit t = {result['t']:.12g} on object {result['object']} at (u, v) = "
                                          f"({result['uv'][0]:.6f}, {result['uv'][1]:.6f})" if result["hit"]
                                          else "miss") + f", flags {', '.join(result['flags']) or '-'}")
        for line in truth_lines(result, truth):
            print(line)
        for entry in ([] if args.quiet else entries):
            print(_fmt_events(entry, flag_names))
        print(f"trace: {out / 'index.html'}")
    return 0
