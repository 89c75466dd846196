"""The ``minmax`` method: robust inverse displacement mapping by min-max subdivision.

"Beyond the paper" (``docs/design.md``, Engines and methods; ``docs/renderer.md``): per object, a min-max pyramid over the texture's
cells (built on ``idm.texture.reconstruction.cell_bounds``, so valid for every
reconstruction, bicubic overshoot included); per ray, front-to-back subdivision
of the ray's t interval inside the shell with an explicit stack, exact
conservative (u, v) extents and height intervals of every segment, and a
bracketed root solve of h_ray(t) = T(u(t), v(t)) once a segment is proven
monotone inside a single cell.  The kernels are in ``_kernels_minmax``; the
surface math in ``idm.surfaces._kernels``.  Interface: see ``idm.search``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idm._numba_config import interleaved_workers, parallel_region

from idm.surfaces import _kernels as geo
from idm.texture._kernels import INTERP_CODES, cell_bounds_float32, coarse_levels
from idm.tolerances import MAX_STEPS, PAD_T_REL, TOLERANCE_REL   # budget, T-bound pad (derived there)

from ._kernels_records import EVENT_FIELDS, event_dicts



@dataclass
class MinMaxPrepared:
    """Per-object data of the minmax method.

    kind, sp : the surface encoding of ``idm.surfaces._kernels``.
    heights : (H, W) float64 texture heights (shared with the texture, not copied).
    interp, periodic : reconstruction code, column wrap.
    lo, hi : flat float32 min-max pyramid over the (H + 1) x Wc cells (the two columns
        of one (nodes, 2) array: a node's bounds share a cache line); level L at
        ``offsets[L]``, shaped ``(rows[L], cols[L])``; level 0 = ``cell_bounds``
        rounded outward to float32 (``outward_float32``), so every node still bounds
        its cells and the structure is about 4/3 of one float64 texture's bytes.
    pad_T : the padding added to T bounds.
    """

    kind: int
    sp: np.ndarray
    heights: np.ndarray
    interp: int
    periodic: bool
    lo: np.ndarray
    hi: np.ndarray
    offsets: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    pad_T: float

    @property
    def nbytes(self):
        """Extra memory of the method for this object (the pyramid and small arrays)."""
        return int(self.lo.nbytes + self.hi.nbytes + self.offsets.nbytes + self.rows.nbytes
                   + self.cols.nbytes + self.sp.nbytes)

    @property
    def texture(self):
        """The heights, reconstruction and wrap as the kernels' ``Texture`` record."""
        from ._kernels_records import Texture

        return Texture(self.heights, self.interp, self.periodic)

    @property
    def pyramid(self):
        """The pyramid as the kernels' ``Pyramid`` record."""
        from ._kernels_minmax import Pyramid

        return Pyramid(self.lo, self.hi, self.offsets, self.rows, self.cols)

    def level(self, L):
        """(lo, hi) of pyramid level L as 2-D arrays (views)."""
        o, r, c = int(self.offsets[L]), int(self.rows[L]), int(self.cols[L])
        return self.lo[o:o + r * c].reshape(r, c), self.hi[o:o + r * c].reshape(r, c)


def outward_float32(lo, hi):
    """(lo, hi) float64 bounds as float32 rounded outward: lo32 <= lo and hi32 >= hi
    elementwise (one float32 step down / up where the nearest float32 lies inside)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    with np.errstate(over="ignore"):     # beyond float32: +-inf, stepped back inward below only where still outward
        lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    down = lo32.astype(np.float64) > lo
    up = hi32.astype(np.float64) < hi
    lo32[down] = np.nextafter(lo32[down], np.float32(-np.inf))
    hi32[up] = np.nextafter(hi32[up], np.float32(np.inf))
    return lo32, hi32


def _level_shapes(r, c):
    """Shapes of the pyramid's levels over an r x c level 0 (halving, odd edges rounded up)."""
    shapes = [(r, c)]
    while r > 1 or c > 1:
        r, c = (r + 1) // 2, (c + 1) // 2
        shapes.append((r, c))
    return shapes


def _pyramid_buffers(shape):
    """Empty flat float32 (lo, hi) for every level over a level 0 of ``shape``, and the
    level table (offsets, rows, cols).  lo and hi are the two columns of one (nodes, 2)
    array, so a node's bounds share a cache line (the search reads both of every node
    it visits)."""
    shapes = _level_shapes(*shape)
    rows = np.array([r for r, _ in shapes], dtype=np.int64)
    cols = np.array([c for _, c in shapes], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(rows * cols)[:-1]]).astype(np.int64)
    total = int(np.sum(rows * cols))
    nodes = np.empty((total, 2), np.float32)
    return nodes[:, 0], nodes[:, 1], offsets, rows, cols


def build_pyramid(lo0, hi0):
    """Min-max pyramid: level 0 is (lo0, hi0) rounded outward to float32; level L+1
    holds the min / max of 2 x 2 nodes of level L (odd edges: the last node alone).
    Returns (lo, hi, offsets, rows, cols); lo and hi are flat float32 arrays."""
    lo32, hi32 = outward_float32(lo0, hi0)
    lo, hi, offsets, rows, cols = _pyramid_buffers(lo32.shape)
    n0 = lo32.size
    lo[:n0], hi[:n0] = lo32.ravel(), hi32.ravel()
    coarse_levels(lo, hi, offsets, rows, cols)
    return lo, hi, offsets, rows, cols


def _texture_pyramid(tex):
    """``build_pyramid(*tex.cell_bounds())`` and the bounds' (min, max), the same numbers:
    level 0 straight from the samples in float32 (``cell_bounds_float32``: no float64
    bounds or temporaries are ever held for the whole texture), then the coarse levels."""
    H, W = tex.heights.shape
    shape = (H + 1, W if tex.periodic_u else W + 1)
    lo, hi, offsets, rows, cols = _pyramid_buffers(shape)
    n0 = shape[0] * shape[1]
    A = np.ascontiguousarray(tex.heights, dtype=np.float64)
    lo0, hi0 = lo[:n0].reshape(shape), hi[:n0].reshape(shape)   # views (a 1-D slice always reshapes in place)
    t_min, t_max = cell_bounds_float32(A, INTERP_CODES[tex.interpolation], bool(tex.periodic_u), lo0, hi0)
    coarse_levels(lo, hi, offsets, rows, cols)
    return (lo, hi, offsets, rows, cols), float(t_min), float(t_max)


def prepare(obj):
    """Build the per-object data (min-max pyramid over the cell bounds)."""
    tex = obj.texture
    (lo, hi, offsets, rows, cols), t_min, t_max = _texture_pyramid(tex)
    kind, sp = geo.pack_surface(obj.surface, t_min, t_max)
    heights = np.ascontiguousarray(tex.heights, dtype=np.float64)
    mag = max(-float(heights.min()), float(heights.max())) + float(sp[geo.SP_SCALE])   # max |h|, no temporary
    return MinMaxPrepared(kind=kind, sp=sp, heights=heights, interp=INTERP_CODES[tex.interpolation],
                          periodic=bool(tex.periodic_u), lo=lo, hi=hi, offsets=offsets, rows=rows,
                          cols=cols, pad_T=PAD_T_REL * mag)


def trace(obj, prepared, o_local, d_local, t_min, t_max, tolerance, threads=None, sense=None, any_hit=False):
    """First root of g on each ray (interface: ``idm.search``; ``any_hit``: whether a
    root exists only, see ``_kernels_minmax._trace_ray``)."""
    from ._kernels_minmax import Search, trace_batch
    from ._kernels_records import Rays, Results

    p = prepared
    o = np.ascontiguousarray(o_local, dtype=np.float64)
    d = np.ascontiguousarray(d_local, dtype=np.float64)
    n = len(o)
    t_lo = np.ascontiguousarray(np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,)))
    t_hi = np.ascontiguousarray(np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n,)))
    if sense is None:
        sense = np.zeros(n, np.int8)
    sense = np.ascontiguousarray(sense, dtype=np.int8)
    out = Results(np.empty(n), np.empty(n), np.empty(n), np.zeros(n, np.uint32), np.zeros(n, np.int64))
    with parallel_region(threads):
        trace_batch(p.kind, p.sp, p.texture, p.pyramid, p.pad_T, Search(float(tolerance), MAX_STEPS, bool(any_hit)),
                    Rays(o, d, t_lo, t_hi, sense), interleaved_workers(n), out)
    return tuple(out)


# events: the one format of both methods (``EVENT_FIELDS``, ``_kernels_records``); here
# code = the decision, (a, b, c, e) = the cells rows a..b x columns c..e, (lo, hi) = T's bounds,
# (ha, hb) = the ray's height range, (x1, x2) = g' bounds, g at the ends, the hit's (u, v)
EVENT_NAMES = {0: "piece", 1: "segment", 2: "cells", 3: "solve", 4: "hit", 5: "budget"}
DECISION_NAMES = {0: "", 1: "outside the domain", 2: "discarded: heights miss the texture's bounds",
                  3: "split", 4: "discarded: the slope envelope of g excludes a root",
                  5: "monotone, no sign change", 6: "at the tolerance, no sign change",
                  7: "sign change: root solve", 8: "root outside the domain"}


def _describe(e):
    typ, dec = e["type"], e["decision_name"]
    if typ == "piece":
        return f"piece {int(e['x1']) + 1} of {int(e['x2'])} of the ray inside the shell and the domain"
    if typ == "budget":
        return "step budget exhausted: the search stops (reported as a miss)"
    if typ == "hit":
        return f"HIT t = {e['ta']:.12g} at (u, v) = ({e['x1']:.6f}, {e['x2']:.6f})"
    if typ == "solve":
        return f"root at t = {e['ta']:.12g} has (u, v) = ({e['x1']:.6f}, {e['x2']:.6f}): {dec}"
    cells = (f"cells rows {int(e['a'])}..{int(e['b'])} x cols {int(e['c'])}..{int(e['e'])}"
             if typ in ("segment", "cells") and e["code"] != 1 else "")
    txt = f"{'pyramid' if typ == 'segment' else 'sub-rectangles'}: h [{e['ha']:.6g}, {e['hb']:.6g}]"
    if e["code"] != 1:
        txt += f", T [{e['lo']:.6g}, {e['hi']:.6g}], {cells}"
    txt += f": {dec}"
    if e["code"] in (4,) or (typ == "cells" and e["code"] == 3 and abs(e["x1"]) < float("inf")):
        txt += f" (g' in [{e['x1']:.3g}, {e['x2']:.3g}])"
    if e["code"] in (5, 6, 7):
        txt += f" (g {e['x1']:.3g} -> {e['x2']:.3g})"
    return txt


def trace_ray(obj, o_local, d_local, t_min=0.0, t_max=np.inf, sense=0, prepared=None, tolerance=None,
              max_events=20000):
    """One ray's search with every step recorded (for ``idm-harness trace``).

    Returns a dict: ``t, u, v, flags, steps`` (as ``trace``), ``events`` (a list of
    dicts with the fields ``EVENT_FIELDS``, ``type`` named, ``decision_name`` the
    decision (``code``) in words, and a ``text`` describing the step) and ``truncated``
    (more events than ``max_events``).
    """
    from ._kernels_minmax import N_EV, Search, trace_one

    p = prepared if prepared is not None else prepare(obj)
    tol = TOLERANCE_REL * obj.length_scale() if tolerance is None else float(tolerance)
    ev = np.zeros((int(max_events), N_EV))
    o = np.ascontiguousarray(o_local, dtype=np.float64).reshape(3)
    d = np.ascontiguousarray(d_local, dtype=np.float64).reshape(3)
    t, u, v, flags, steps, nev = trace_one(p.kind, p.sp, p.texture, p.pyramid, p.pad_T, Search(tol, MAX_STEPS, False),
                                           o, d, float(t_min), float(t_max), int(sense), ev)
    events = event_dicts(ev, nev)
    for e in events:
        e["type"] = EVENT_NAMES.get(e["type"], str(e["type"]))
        e["decision_name"] = DECISION_NAMES.get(e["code"], "")
        e["text"] = _describe(e)
    return {"t": float(t), "u": float(u), "v": float(v), "flags": int(flags), "steps": int(steps),
            "events": events, "truncated": nev > len(ev)}
