"""One ray's texture-space search recorded as a *trace entry* (``trace_object``).

The entry of one object holds the ray in the object's local frame, its pieces inside
the shell, the search method's own recorded events (``idm.search.paper.trace_ray`` /
``idm.search.minmax.trace_ray``: the renderer's kernels with recording on), each with
a ``text``, and the result.  ``idm-harness trace`` prints and draws entries
(``harness.report.trace_plot``); the ``figures`` gallery draws Figures 9-12 from them.
"""

from __future__ import annotations

import numpy as np


def _pieces(obj, o, d, t_min=0.0):
    """The ray's pieces inside shell and domain from ``t_min`` on (local frame): rows (t0, t1, code, h0, h1)."""
    from idm.search import _kernels_paper as K
    from idm.search._kernels_records import Ray
    from idm.surfaces._kernels import pack_surface

    t_lo, t_hi = obj.height_bounds
    kind, sp = pack_surface(obj.surface, t_lo, t_hi)
    out = np.zeros((K.MAX_PIECES, K.P_COLS))
    ray = Ray(*(float(x) for x in o), *(float(x) for x in d))
    n, _ = K._pieces(kind, sp, K.Bounds(float(t_lo), float(t_hi)), ray, float(t_min), np.inf, out)
    return out[:n]


def _describe(e, split_names, piece_names):
    typ = e["type"]
    if typ == "piece":
        return f"piece of the ray inside the shell ({piece_names.get(e['code'], '?')})"
    if typ == "scan":
        return (f"box u [{e['a']:.6f}, {e['b']:.6f}] v [{e['c']:.6f}, {e['e']:.6f}] scanned: "
                f"{int(e['x2'])} samples, heights [{e['lo']:.6g}, {e['hi']:.6g}]")
    if typ == "reject":
        where = "above" if min(e["ha"], e["hb"]) > e["hi"] else "below"
        return f"abandoned: the ray (h {e['ha']:.6g} .. {e['hb']:.6g}) is {where} every height of the box"
    if typ == "refine":
        return (f"new bounds [{e['lo']:.6g}, {e['hi']:.6g}]: segment cut to t [{e['ta']:.9g}, {e['tb']:.9g}], "
                f"(u, v) ({e['a']:.6f}, {e['c']:.6f}) -> ({e['b']:.6f}, {e['e']:.6f})")
    if typ == "split":
        return f"M at t = {e['x1']:.9g} ({split_names.get(e['code'], '?')}); HM first, then MD"
    if typ == "texel":
        res = f"root at s = {e['c']:.6f}, t = {e['x1']:.9g}" if e["e"] else "no root on the chord"
        return f"final texel (row {int(e['a'])}, column {int(e['b'])}): chord solve, {res}"
    if typ == "hit":
        return f"HIT t = {e['ta']:.12g} at (u, v) = ({e['a']:.6f}, {e['c']:.6f})"
    if typ == "budget":
        return "step budget exhausted: the search stops (reported as a miss)"
    return typ


def trace_object(obj, k, o_world, d_world, method, max_events, t_min=0.0, sense=0):
    """The trace of one object: dict with the method's result, events and pieces.

    t_min : where the search starts along the ray (``idm.intersect``'s ``t_min``).
    sense : 0, or +1 for a ray that starts on this object's surface and leaves it: only a crossing
        into the solid counts, so the originating root is not returned (the engine's
        ``leaving_hits``, as for shadow rays and the stress suite's on-surface rays)."""
    from idm.search import get_method
    from idm.search import paper as P

    tf = obj.transform
    o = np.ascontiguousarray(tf.to_local(o_world[None, :])[0])
    d = np.ascontiguousarray(tf.vector_to_local(d_world[None, :])[0])
    pieces = _pieces(obj, o, d, t_min)
    entry = {"object": k, "name": obj.name, "surface": obj.surface.name, "o_local": o.tolist(),
             "d_local": d.tolist(), "pieces": pieces[:, :2].tolist(), "height_bounds": list(obj.height_bounds),
             "t_min": float(t_min), "sense": int(sense)}
    if method == "paper":
        r = P.trace_ray(obj, o, d, t_min=t_min, sense=sense, max_events=max_events)
        for e in r["events"]:
            e["text"] = _describe(e, P.SPLIT_NAMES, P.PIECE_NAMES)
        entry.update({"t": r["t"], "u": r["u"], "v": r["v"], "flags": r["flags"], "steps": r["steps"],
                      "events": r["events"], "truncated": r["truncated"], "note": ""})
    elif method == "minmax":
        from idm.search import minmax as MM

        r = MM.trace_ray(obj, o, d, t_min=t_min, sense=sense, max_events=max_events)
        Ht, Wt = obj.texture.shape
        for e in r["events"]:
            if e["type"] in ("segment", "cells") and e["b"] >= e["a"] and e["e"] >= e["c"]:
                # cells rows a..b x columns c..e; cell (i, j) spans u in [(j + 1/2)/W, (j + 3/2)/W],
                # v likewise (reconstruction.py)
                e["box"] = [(e["c"] + 0.5) / Wt, (e["e"] + 1.5) / Wt, (e["a"] + 0.5) / Ht, (e["b"] + 1.5) / Ht]
                e["rejected"] = e["decision_name"].startswith(("discarded", "outside", "monotone, no",
                                                               "at the tolerance, no", "root outside"))
        entry.update({"t": r["t"], "u": r["u"], "v": r["v"], "flags": r["flags"], "steps": r["steps"],
                      "events": r["events"], "truncated": r["truncated"], "note": ""})
    else:
        mod = get_method(method)
        prep = mod.prepare(obj)
        t, u, v, fl, st = mod.trace(obj, prep, o[None, :], d[None, :], np.full(1, float(t_min)), np.full(1, np.inf),
                                    1e-9 * obj.length_scale(), None, np.full(1, sense, np.int8))
        entry.update({"t": float(t[0]), "u": float(u[0]), "v": float(v[0]), "flags": int(fl[0]),
                      "steps": int(st[0]), "events": [], "truncated": False,
                      "note": f"the {method} method records no events: final result only"})
    return entry, o, d
