"""What a sweep's table says: the Pareto front, the headline sentence, growth exponents.

Rows are dicts with at least ``series``, ``engine``, ``time_s`` and an error column
(``error_p99`` by default: p99 of the position error in scene-size units).
"""

from __future__ import annotations

import math

import numpy as np

IDM_ENGINES = ("minmax", "paper")
MESH_ENGINES = ("reference_mesh",)


def _finite(x):
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def pareto_front(rows, x="time_s", y="error_p99"):
    """Indices of the rows no other row beats on both ``x`` and ``y`` (smaller is better),
    sorted by ``x``.  A row is dominated when another is <= on both and < on one."""
    pts = [(r[x], r[y], i) for i, r in enumerate(rows) if _finite(r.get(x)) and _finite(r.get(y))]
    pts.sort(key=lambda p: (p[0], p[1]))
    front, best = [], math.inf
    for tx, ey, i in pts:
        if ey < best:
            front.append(i)
            best = ey
    return front


def fastest_within(rows, engines, error, x="time_s", y="error_p99"):
    """The fastest row of ``engines`` whose error is <= ``error`` (None if there is none)."""
    cands = [r for r in rows if r.get("engine") in engines and _finite(r.get(y)) and r[y] <= error
             and _finite(r.get(x))]
    return min(cands, key=lambda r: r[x]) if cands else None


CERTIFIED = "certified reference"
"""The sweep series of the certified reference (``harness.sweep.grid``): not part of the mesh route's
error-for-speed trade, reported beside it."""


def headline(rows, y="error_p99"):
    """The sentence a reader wants first, computed from the rows.

    The error level is the smallest p99 error the mesh reaches in the sweep (the mesh's
    best); at that level the fastest IDM point is compared with the fastest mesh point.
    Returns (sentence, figures dict) -- figures None when the sweep cannot say.
    """
    certified = [r for r in rows if r.get("series") == CERTIFIED and _finite(r.get("time_s"))]
    rows = [r for r in rows if r.get("series") != CERTIFIED]       # the mesh route: its raw facets
    mesh = [r for r in rows if r.get("engine") in MESH_ENGINES and _finite(r.get(y))]
    idm = [r for r in rows if r.get("engine") in IDM_ENGINES and _finite(r.get(y))]
    if not mesh or not idm:
        return "The sweep has no IDM or no mesh point with a measured error: no comparison.", None
    level = min(r[y] for r in mesh)
    m = fastest_within(rows, MESH_ENGINES, level, y=y)
    i = fastest_within(rows, IDM_ENGINES, level, y=y)
    if i is None:
        best = min(idm, key=lambda r: r[y])
        return (f"No IDM point reaches the mesh's best p99 error {level:.3g} (IDM's best is "
                f"{best[y]:.3g}).", None)
    speed = m["time_s"] / i["time_s"]
    mem = (m["peak_bytes"] / i["peak_bytes"]) if i.get("peak_bytes") else float("nan")
    sentence = (f"At p99 error <= {level:.3g} of the scene size (the mesh's best here), IDM "
                f"({point_label(i)}) is {speed:.1f}x faster than the mesh ({_knob(m) or m['series']}) and uses "
                f"{mem:.1f}x less memory.")
    figures = {"error_level": level, "speedup": speed, "memory_ratio": mem,
               "idm": {"series": i["series"], "value": i.get("value")},
               "mesh": {"series": m["series"], "value": m.get("value")}}
    if certified:
        c = min(certified, key=lambda r: r["time_s"])
        err = f", p99 error {c[y]:.3g}" if _finite(c.get(y)) else ""
        sentence += (f" Exactness by the mesh route, the certified reference ({_knob(c) or 'refined'}{err}), costs "
                     f"{c['time_s'] / i['time_s']:.1f}x that IDM point's time.")
        figures["certified_over_idm"] = c["time_s"] / i["time_s"]
    return sentence, figures


KNOB_TEXT = {"tolerance": "tolerance {} of the scene size", "subdivisions": "k = {}",
             "dicing_rate": "dicing rate {} px", "mesh_tolerance": "tolerance {} of the scene size",
             "texture_size": "texture {}²", "resolution": "image {}²"}
"""How a knob's setting reads in the headline, the progress lines and the report ("k = 2")."""


def _knob(r):
    """A point's setting in words: "k = 2", "tolerance 1e-09 of the scene size" ("" for a method)."""
    v = r.get("value")
    if r.get("knob") == "method" or not isinstance(v, (int, float)):
        return ""
    return KNOB_TEXT.get(r.get("knob"), f"{r.get('knob')} {{}}").format(f"{v:g}")


def point_label(r):
    """A point in words: its engine and setting, "minmax, tolerance 1e-06 of the scene size",
    "mesh, k = 2", "certified reference, k = 1", "paper"."""
    who = CERTIFIED if r.get("series") == CERTIFIED else {"reference_mesh": "mesh"}.get(r.get("engine"),
                                                                                        str(r.get("engine")))
    if r.get("kind") in ("texture", "image") and r.get("engine") == "reference_mesh":
        who = "mesh k = 1"
    knob = _knob(r)
    return f"{who}, {knob}" if knob else who


def growth_exponent(xs, ys):
    """Least-squares slope of log y against log x (y ~ x^slope); NaN with < 2 usable points."""
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    ok = np.isfinite(xs) & np.isfinite(ys) & (xs > 0) & (ys > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(xs[ok]), np.log(ys[ok]), 1)[0])


def exponents(rows, kind="texture", x="value", quantities=("primary_time_per_ray_s", "time_s", "structure_bytes",
                                                             "peak_bytes")):
    """{series: {quantity: exponent}} over the rows of one ``kind`` (texture: against the
    texel count N^2; image: against the pixel count)."""
    out = {}
    for series in sorted({r["series"] for r in rows if r.get("kind") == kind}):
        rs = [r for r in rows if r.get("kind") == kind and r["series"] == series]
        size = [float(r[x]) ** 2 for r in rs]
        out[series] = {q: growth_exponent(size, [r.get(q) for r in rs]) for q in quantities}
    return out


__all__ = ["KNOB_TEXT", "exponents", "fastest_within", "growth_exponent", "headline", "pareto_front", "point_label"]
