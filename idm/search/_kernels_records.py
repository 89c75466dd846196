"""Named records shared by the search kernels of both methods (private).

numba passes a named tuple as its fields (a tuple argument is flattened into the
callee's arguments, and an inlined callee sees the caller's values), so grouping
costs no time; it keeps every kernel's argument list short and its parts named.

* ``Texture(A, interp, periodic)``: the (H, W) float64 heights, the reconstruction
  code (``idm.texture._kernels``) and whether columns wrap.
* ``Ray(ox, oy, oz, dx, dy, dz)``: a ray's origin and (unnormalised) direction in the
  object's local frame, ``X(t) = o + t d``.
* ``Rays(O, D, t_lo, t_hi, sense)``: a batch: (n, 3) origins and directions, (n,) t
  limits and (n,) int8 senses (``idm.search``).
* ``Results(t, u, v, flags, steps)``: the (n,) output arrays of a batch.

The event log of one ray's search (``idm-harness trace``) has one format for both
methods: rows of ``N_EV`` float64, columns named by ``EVENT_FIELDS`` (the ``EV_*``
column indices), written by ``record``:

type, code
    the event type (each method's ``EV_*`` type codes) and a method-specific code
    (minmax: the decision; paper: the split reason, the hit's path, the box flags).
depth, piece
    the stack depth and the shell piece being searched.
ta, tb
    the segment's ends (t, world units along the ray).
a, b, c, e
    four numbers of the event's place: minmax's texel cells (rows a..b, columns c..e);
    the paper's (u, v) box (u in [a, b], v in [c, e]), the segment's end points
    (u_a, u_b, v_a, v_b), the final texel (row, column, s, found).
lo, hi
    the bounds of T (a pyramid node's, a sub-rectangle's, a scanned box's).
ha, hb
    the ray's heights on the segment (minmax: their range; paper: at its two ends).
x1, x2
    two extras (minmax: g' bounds, g at the ends, the hit's (u, v), piece k of n;
    paper: M's t, the hit's t or s, the count of samples read).
"""

from __future__ import annotations

from collections import namedtuple

from idm._numba_config import kernel

Texture = namedtuple("Texture", "A interp periodic")
Ray = namedtuple("Ray", "ox oy oz dx dy dz")
Rays = namedtuple("Rays", "O D t_lo t_hi sense")
Results = namedtuple("Results", "t u v flags steps")

EVENT_FIELDS = ("type", "code", "depth", "piece", "ta", "tb", "a", "b", "c", "e",
                "lo", "hi", "ha", "hb", "x1", "x2")
N_EV = len(EVENT_FIELDS)
(EV_TYPE, EV_CODE, EV_DEPTH, EV_PIECE_NO, EV_TA, EV_TB, EV_A, EV_B, EV_C, EV_E,
 EV_LO, EV_HI, EV_HA, EV_HB, EV_X1, EV_X2) = range(N_EV)


@kernel(inline="always")
def record(ev, nev, typ, code, depth, piece, ta, tb, place, bounds, heights, extra):
    """Write one event row into ``ev`` ((m, N_EV) float64) if there is room; returns the
    new event count (rows beyond m are counted, not written).  ``place`` = (a, b, c, e),
    ``bounds`` = (lo, hi), ``heights`` = (ha, hb), ``extra`` = (x1, x2)."""
    if nev < ev.shape[0]:
        r = ev[nev]
        r[EV_TYPE] = typ
        r[EV_CODE] = code
        r[EV_DEPTH] = depth
        r[EV_PIECE_NO] = piece
        r[EV_TA] = ta
        r[EV_TB] = tb
        r[EV_A] = place[0]
        r[EV_B] = place[1]
        r[EV_C] = place[2]
        r[EV_E] = place[3]
        r[EV_LO] = bounds[0]
        r[EV_HI] = bounds[1]
        r[EV_HA] = heights[0]
        r[EV_HB] = heights[1]
        r[EV_X1] = extra[0]
        r[EV_X2] = extra[1]
    return nev + 1


def event_dicts(ev, nev):
    """The first ``min(nev, len(ev))`` rows of an event log as dicts keyed by
    ``EVENT_FIELDS`` (type, code, depth and piece as ints, the rest floats)."""
    out = []
    for r in ev[:min(nev, len(ev))]:
        e = dict(zip(EVENT_FIELDS, (float(x) for x in r)))
        for k in ("type", "code", "depth", "piece"):
            e[k] = int(r[EVENT_FIELDS.index(k)])
        out.append(e)
    return out
