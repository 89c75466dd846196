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

``--method`` defaults to ``idm.search.DEFAULT_METHOD`` (minmax), the method ``run``
and ``gate`` render with, so tracing a pixel seen in a report reproduces its hit.

Output: the steps as a table on stdout (``-q``: the result line only) (``--json``: the same as JSON), and in the
``--out`` folder (default ``reports/trace/<scene>-<ray>-<method>/``) ``trace.json``
and one ``trace-object<K>.png`` per object the ray reaches.  Nothing is written
outside that folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from idm.scene import LENGTH_RANGE, unit_vector
from idm.search import DEFAULT_METHOD, METHODS
from idm.texture.reconstruction import INTERPOLATIONS

from ..errors import UsageError


def add_arguments(parser):
    parser.add_argument("scene", metavar="SCENE",
                        help="a scene file (format: docs/scenes.md) or a built-in scene name")
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--pixel", nargs=2, type=int, metavar=("X", "Y"),
                   help="the camera ray through pixel (X from the left, Y from the top)")
    g.add_argument("--ray", nargs=6, type=float, metavar=("OX", "OY", "OZ", "DX", "DY", "DZ"),
                   help="a world ray: origin and direction (normalised here)")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=tuple(METHODS),
                        help=f"search method to trace (default {DEFAULT_METHOD}, as for run and gate, so a "
                             f"pixel of a report traces to the same hit)")
    parser.add_argument("--object", type=int, default=None, metavar="K",
                        help="trace only object K (default: every object whose shell the ray reaches)")
    parser.add_argument("--resolution", metavar="WxH", help="override the camera resolution (for --pixel)")
    parser.add_argument("--interpolation", choices=INTERPOLATIONS,
                        help="override every object's reconstruction")
    parser.add_argument("--out", metavar="DIR", help="output folder (default reports/trace/<scene>-<ray>-<method>/)")
    parser.add_argument("--json", action="store_true", help="print the trace as JSON instead of a table")
    parser.add_argument("--no-picture", action="store_true", help="skip the trajectory pictures")
    parser.add_argument("--max-events", type=int, default=20000, metavar="N",
                        help="record at most N events per object (default 20000)")
    parser.add_argument("--quiet", "-q", action="store_true",
                        help="print only the result and the output folder, not every step")


# --------------------------------------------------------------------------- the trace

def _ray_from_args(scene, args):
    if args.pixel is not None:
        x, y = args.pixel
        W, H = scene.camera.resolution
        if not (0 <= x < W and 0 <= y < H):
            raise UsageError(f"--pixel: expected 0 <= X < {W} and 0 <= Y < {H} (the camera's resolution), "
                             f"got {x} {y}")
        d = scene.camera.pixel_directions(np.array([float(x)]), np.array([float(y)]))[0]
        return scene.camera.eye.copy(), d, f"px{x}-{y}", f"pixel ({x}, {y})"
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
    return o, unit_vector(d), "ray", "world ray"


def _pieces(obj, o, d):
    """The ray's pieces inside shell and domain (local frame): rows (t0, t1, code, h0, h1)."""
    from idm.search import _kernels_paper as K
    from idm.surfaces._kernels import pack_surface

    t_lo, t_hi = obj.height_bounds
    kind, g = pack_surface(obj.surface, t_lo, t_hi)
    out = np.zeros((K.MAX_PIECES, 7))
    n, _ = K._pieces(kind, g, t_lo, t_hi, o[0], o[1], o[2], d[0], d[1], d[2], 0.0, np.inf, out)
    return out[:n]


def _describe(e, split_names, piece_names):
    typ = e["type"]
    if typ == "piece":
        return f"piece of the ray inside the shell ({piece_names.get(int(e['code']), '?')})"
    if typ == "scan":
        return (f"box u [{e['a']:.6f}, {e['b']:.6f}] v [{e['c']:.6f}, {e['e']:.6f}] scanned: "
                f"{e['count']} samples, heights [{e['lo']:.6g}, {e['hi']:.6g}]")
    if typ == "reject":
        where = "above" if min(e["ha"], e["hb"]) > e["hi"] else "below"
        return f"abandoned: the ray (h {e['ha']:.6g} .. {e['hb']:.6g}) is {where} every height of the box"
    if typ == "refine":
        return (f"new bounds [{e['lo']:.6g}, {e['hi']:.6g}]: segment cut to t [{e['ta']:.9g}, {e['tb']:.9g}], "
                f"(u, v) ({e['a']:.6f}, {e['c']:.6f}) -> ({e['b']:.6f}, {e['e']:.6f})")
    if typ == "split":
        return f"M at t = {e['extra']:.9g} ({split_names.get(int(e['code']), '?')}); HM first, then MD"
    if typ == "texel":
        res = f"root at s = {e['c']:.6f}, t = {e['extra']:.9g}" if e["e"] else "no root on the chord"
        return f"final texel (row {int(e['a'])}, column {int(e['b'])}): chord solve, {res}"
    if typ == "hit":
        return f"HIT t = {e['ta']:.12g} at (u, v) = ({e['a']:.6f}, {e['c']:.6f})"
    if typ == "budget":
        return "step budget exhausted: the search stops (reported as a miss)"
    return typ


def trace_object(obj, k, o_world, d_world, method, max_events):
    """The trace of one object: dict with the method's result, events and pieces."""
    from idm.search import get_method
    from idm.search import paper as P

    tf = obj.transform
    o = np.ascontiguousarray(tf.to_local(o_world[None, :])[0])
    d = np.ascontiguousarray(tf.vector_to_local(d_world[None, :])[0])
    pieces = _pieces(obj, o, d)
    entry = {"object": k, "name": obj.name, "surface": obj.surface.name, "o_local": o.tolist(),
             "d_local": d.tolist(), "pieces": pieces[:, :2].tolist(), "height_bounds": list(obj.height_bounds)}
    if method == "paper":
        r = P.trace_ray(obj, o, d, max_events=max_events)
        for e in r["events"]:
            e["text"] = _describe(e, P.SPLIT_NAMES, P.PIECE_NAMES)
        entry.update({"t": r["t"], "u": r["u"], "v": r["v"], "flags": r["flags"], "steps": r["steps"],
                      "events": r["events"], "truncated": r["truncated"], "note": ""})
    elif method == "minmax":
        from idm.search import minmax as MM

        r = MM.trace_ray(obj, o, d, max_events=max_events)
        Ht, Wt = obj.texture.shape
        for e in r["events"]:
            if e["type"] in ("segment", "cells") and e["i1"] >= e["i0"] and e["j1"] >= e["j0"]:
                # cell (i, j) spans u in [(j + 1/2)/W, (j + 3/2)/W], v likewise (reconstruction.py)
                e["box"] = [(e["j0"] + 0.5) / Wt, (e["j1"] + 1.5) / Wt, (e["i0"] + 0.5) / Ht, (e["i1"] + 1.5) / Ht]
                e["rejected"] = e["decision_name"].startswith(("discarded", "outside", "monotone, no",
                                                               "at the tolerance, no", "root outside"))
        entry.update({"t": r["t"], "u": r["u"], "v": r["v"], "flags": r["flags"], "steps": r["steps"],
                      "events": r["events"], "truncated": r["truncated"], "note": ""})
    else:
        mod = get_method(method)
        prep = mod.prepare(obj)
        t, u, v, fl, st = mod.trace(obj, prep, o[None, :], d[None, :], np.zeros(1), np.full(1, np.inf),
                                    1e-9 * obj.length_scale(), None, np.zeros(1, np.int8))
        entry.update({"t": float(t[0]), "u": float(u[0]), "v": float(v[0]), "flags": int(fl[0]),
                      "steps": int(st[0]), "events": [], "truncated": False,
                      "note": f"the {method} method records no events: final result only"})
    return entry, o, d


def _fmt_events(entry, flag_names):
    lines = [f"object {entry['object']} ({entry['surface']} '{entry['name']}'): "
             + (f"hit t = {entry['t']:.12g}, (u, v) = ({entry['u']:.6f}, {entry['v']:.6f})"
                if math.isfinite(entry["t"]) else "miss")
             + f", flags {', '.join(flag_names(entry['flags'])) or '-'}, steps {entry['steps']}"]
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


# --------------------------------------------------------------------------- the picture

def _trajectory(obj, o, d, pieces, n=2000):
    if len(pieces) == 0:
        return np.zeros(0), np.zeros((0, 3))
    t = np.concatenate([np.linspace(a, b, max(2, n // len(pieces))) for a, b in pieces[:, :2]])
    u, v, h = obj.surface.to_uvh(o[None, :] + t[:, None] * d[None, :])
    return t, np.stack([u, v, h], axis=1)


def _polyline_breaks(u, v, t):
    """Split a (u, v) path where u jumps (seam, through the axis) or t leaves a gap (between pieces)."""
    du = np.abs(np.diff(u))
    dt = np.diff(t)
    gap = dt > 4.0 * np.median(dt) if len(dt) else np.zeros(0, bool)
    cut = np.flatnonzero((du > 0.25) | (dt <= 0) | gap)
    return np.split(np.arange(len(u)), cut + 1)


def draw(entry, obj, o, d, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    A = obj.texture.heights
    Ht, Wt = A.shape
    pieces = np.asarray(entry["pieces"]) if entry["pieces"] else np.zeros((0, 2))
    t, uvh = _trajectory(obj, o, d, pieces)
    fig = plt.figure(figsize=(15, 5.2))
    axes = [fig.add_subplot(1, 3, 1), fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)]
    events = entry["events"]
    scans = [e for e in events if e["type"] == "scan"]
    rejected = {(e["ta"], e["tb"]) for e in events if e["type"] == "reject"}
    splits = [e for e in events if e["type"] == "split"]
    texels = [e for e in events if e["type"] == "texel"]
    hit = math.isfinite(entry["t"])

    def point_uv(tt):
        u, v, _ = obj.surface.to_uvh(o + tt * d)
        return float(u), float(v)

    # the part of the ray the search went through: up to the hit (the rest is drawn dashed)
    t_end = entry["t"] if hit else (float(pieces[-1, 1]) if len(pieces) else 0.0)
    searched = t <= t_end if len(t) else np.zeros(0, bool)
    for ax, zoom in ((axes[0], False), (axes[1], True)):
        im = ax.imshow(A, origin="lower", extent=(0, 1, 0, 1), aspect="auto", cmap="terrain",
                       interpolation="nearest")
        if not zoom:
            fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="height T (object units)")
        if len(t):
            for seg in _polyline_breaks(uvh[:, 0], uvh[:, 1], t):
                on = seg[searched[seg]]
                off = seg[~searched[seg]]
                if len(on):
                    ax.plot(uvh[on, 0], uvh[on, 1], "-", color="white", lw=1.8)
                    ax.plot(uvh[on, 0], uvh[on, 1], "-", color="black", lw=0.8)
                if len(off):
                    ax.plot(uvh[off, 0], uvh[off, 1], "--", color="white", lw=0.6, alpha=0.7)
        boxes = [(e["a"], e["b"], e["c"], e["e"], (e["ta"], e["tb"]) not in rejected) for e in scans]
        boxes += [(*e["box"], not e["rejected"]) for e in events if "box" in e]      # minmax cells
        for u0, u1, v0, v1, ok in boxes:
            for shift in (-1.0, 0.0, 1.0):
                ax.add_patch(Rectangle((u0 + shift, v0), u1 - u0, v1 - v0, fill=False,
                                       lw=0.8, ec="lime" if ok else "red", alpha=0.8))
        for e in texels:
            i, j = int(e["a"]), int(e["b"])
            ax.add_patch(Rectangle(((j + 0.5) / Wt, (i + 0.5) / Ht), 1.0 / Wt, 1.0 / Ht, fill=False, lw=1.2,
                                   ec="yellow" if e["e"] else "orange"))
        for a, b in pieces:
            ua, va = point_uv(a)
            ub, vb = point_uv(b)
            ax.plot([ua], [va], "o", ms=6, mfc="cyan", mec="black")
            ax.plot([ub], [vb], "s", ms=6, mfc="magenta", mec="black")
        for e in splits:
            um, vm = point_uv(e["extra"])
            ax.plot([um], [vm], "^", ms=4, mfc="white", mec="black")
        if hit:
            ax.plot([entry["u"]], [entry["v"]], "*", ms=14, mfc="red", mec="white")
        if zoom and len(t):
            part = uvh[searched] if np.any(searched) else uvh
            if np.any(searched) and len(part) > 1 and np.max(np.abs(np.diff(part[:, 0]))) > 0.25:
                part = uvh                  # the searched part jumps across the map: keep it all
            u0, u1 = float(np.min(part[:, 0])), float(np.max(part[:, 0]))
            v0, v1 = float(np.min(part[:, 1])), float(np.max(part[:, 1]))
            if hit:
                su = max(4.0 / Wt, 0.05 * (u1 - u0))
                sv = max(4.0 / Ht, 0.05 * (v1 - v0))
                u0, u1 = min(u0, entry["u"] - su), max(u1, entry["u"] + su)
                v0, v1 = min(v0, entry["v"] - sv), max(v1, entry["v"] + sv)
            pu, pv = max(1.0 / Wt, 0.05 * (u1 - u0)), max(1.0 / Ht, 0.05 * (v1 - v0))
            ax.set_xlim(u0 - pu, u1 + pu)
            ax.set_ylim(v0 - pv, v1 + pv)
            if (u1 - u0) * Wt < 80 and (v1 - v0) * Ht < 80:     # the sample grid, when it is readable
                for j in range(int(np.floor((u0 - pu) * Wt)), int(np.ceil((u1 + pu) * Wt)) + 1):
                    ax.axvline((j + 0.5) / Wt, color="k", lw=0.2, alpha=0.4)
                for i in range(int(np.floor((v0 - pv) * Ht)), int(np.ceil((v1 + pv) * Ht)) + 1):
                    ax.axhline((i + 0.5) / Ht, color="k", lw=0.2, alpha=0.4)
            ax.set_title("zoom (texel edges: thin lines between sample centres)", fontsize=9)
        else:
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_title("texture space: height map, the ray's (u, v) trajectory", fontsize=9)
        ax.set_xlabel("u")
        ax.set_ylabel("v")
    ax = axes[2]
    if len(t):
        T = obj.texture(uvh[:, 0], uvh[:, 1])
        sel = searched if np.any(searched) else np.ones(len(t), bool)
        t, uvh, T = t[sel], uvh[sel], T[sel]
        for seg in _polyline_breaks(np.zeros(len(t)), np.zeros(len(t)), t):
            ax.plot(t[seg], uvh[seg, 2], "-", color="tab:blue", lw=1.2, label="ray height h(t)" if seg[0] == 0 else None)
            ax.plot(t[seg], T[seg], "-", color="tab:brown", lw=1.0,
                    label="surface T(u(t), v(t))" if seg[0] == 0 else None)
        lo, hi = entry["height_bounds"]
        ax.axhline(hi, color="gray", ls="--", lw=0.8)
        ax.axhline(lo, color="gray", ls="--", lw=0.8)
        for e in splits:
            ax.axvline(e["extra"], color="k", lw=0.3, alpha=0.4)
        if hit:
            _, _, hh = obj.surface.to_uvh(o + entry["t"] * d)
            ax.plot([entry["t"]], [float(hh)], "*", ms=12, mfc="red", mec="k")
        ax.legend(fontsize=8, loc="best")
        if len(t) > 1 and t[-1] > t[0]:
            pad = 0.03 * (t[-1] - t[0])
            ax.set_xlim(t[0] - pad, t[-1] + pad)
    ax.set_xlabel("t (world units along the ray)")
    ax.set_ylabel("height above the base surface")
    ax.set_title("profile: T_max / T_min dashed, M points as thin lines", fontsize=9)
    fig.suptitle(title, fontsize=10)
    legend = ("cyan o: H (piece start)   magenta s: D (piece end)   white ^: M   green/red boxes: searched "
              "(kept/abandoned)   yellow/orange: final texels (root/none)   red *: hit")
    fig.text(0.5, 0.01, legend, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- command

def main(args):
    import idm
    from idm.hits import flag_names

    from ..report import check_output_folder
    from ..report.outdir import report_folder
    from ..report.outdir import slugify
    from .run import parse_resolution, scene_overrides

    res = parse_resolution(args.resolution) if args.resolution else None
    over = scene_overrides(res, args.interpolation)
    scene = idm.load_scene(args.scene, overrides=over or None)
    if args.max_events < 1:
        raise UsageError(f"--max-events: expected a positive integer, got {args.max_events}")
    o, d, ray_name, ray_text = _ray_from_args(scene, args)
    if args.object is not None and not 0 <= args.object < len(scene.objects):
        raise UsageError(f"--object: expected 0 .. {len(scene.objects) - 1}, got {args.object}")
    out = Path(args.out) if args.out else Path("reports") / "trace" / slugify(f"{scene.name}-{ray_name}-{args.method}")
    check_output_folder(out)

    first = idm.intersect(scene, o[None, :], d[None, :], method=args.method)
    result = {"hit": bool(first.hit[0]), "t": float(first.t[0]), "object": int(first.object_id[0]),
              "uv": first.uv[0].tolist(), "position": first.position[0].tolist(),
              "flags": flag_names(first.flags[0]), "steps": int(first.steps[0])}
    ks = [args.object] if args.object is not None else range(len(scene.objects))
    entries, locals_ = [], []
    for k in ks:
        entry, ol, dl = trace_object(scene.objects[k], k, o, d, args.method, args.max_events)
        if args.object is None and not entry["pieces"]:
            continue
        entries.append(entry)
        locals_.append((k, ol, dl))
    doc = {"scene": scene.name, "method": args.method, "ray": {"origin": o.tolist(), "direction": d.tolist(),
           "pixel": list(args.pixel) if args.pixel is not None else None}, "result": result, "objects": entries}
    with report_folder(out, meta={"command": "trace"}) as tmp:
        (tmp / "trace.json").write_text(json.dumps(doc, indent=1, default=float), encoding="utf-8")
        if not args.no_picture:
            for entry, (k, ol, dl) in zip(entries, locals_):
                title = (f"{scene.name}  {ray_text}  method {args.method}  object {k}: "
                         + (f"hit t = {entry['t']:.9g}" if math.isfinite(entry['t']) else "miss"))
                draw(entry, scene.objects[k], ol, dl, tmp / f"trace-object{k}.png", title)
    if args.json:
        print(json.dumps(doc, indent=1, default=float))
    else:
        print(f"{scene.name}: {ray_text}: origin {np.round(o, 9).tolist()}, direction {np.round(d, 9).tolist()}")
        print(f"method {args.method}: " + (f"hit t = {result['t']:.12g} on object {result['object']} at (u, v) = "
                                          f"({result['uv'][0]:.6f}, {result['uv'][1]:.6f})" if result["hit"]
                                          else "miss") + f", flags {', '.join(result['flags']) or '-'}")
        for entry in ([] if args.quiet else entries):
            print(_fmt_events(entry, flag_names))
        print(f"trace: {out}")
    return 0
