"""``method="paper"``: Patterson, Hoggar & Logie's inverse displacement mapping (1991),
implemented as the paper describes it (``docs/design.md``, Engines and methods; ``docs/paper-method.md``), for sphere, cylinder, cone and plane.

The method interface is that of ``idm.search`` (``prepare``, ``trace``); the kernels
are in ``idm.search._kernels_paper``, whose docstring walks through the algorithm
section by section.  ``trace_ray`` runs the same kernel for one ray and returns every
step of its search (for ``idm-harness trace``).

Choices where the paper is ambiguous (each marked ``CHOICE: (n)`` in the kernels)
--------------------------------------------------------------------------------
1. *Texture space.*  The paper's ``u`` runs over a full turn with range 2 ("u
   coordinates differ by exactly 1" at a pole); here ``u`` is in [0, 1) per turn, so
   the jump at a pole is 1/2.  The final texel is a *cell* of the reconstruction
   (bounded by four samples, the paper's "texel").
2. *Order of the two halves.*  The paper searches HM before MD.  On the rising half
   of a silhouette ray (after the closest approach) H, the outer-bound end, is the
   *far* end; we always search the half nearer the ray's origin first, which is HM on
   every descending segment (the paper's case) and keeps "first hit" on the rising one.
3. *The test.*  The paper tests "the height at M not greater than the max" of the
   rectangle.  We test whether the ray's height interval on the segment overlaps
   [min, max]: identical on descending segments (the ray starts at or above the
   rectangle's max), and it also rejects segments wholly below the rectangle (rising
   segments, rays starting inside the shell).
4. *New bounds.*  "min/max become the new bounding volumes": the segment is cut to the
   part where the ray's height lies in [min, max], never extended beyond the segment.
5. *Middle surface.*  M is at the height half-way between the segment's end heights
   ("typically midway"); where the ray's height is constant along the segment
   (a ray parallel to a cylinder's axis or to the plane) M is half-way in t.
6. *Tangent test.*  Signs of dv/du at the ends, computed from the analytic rates
   (du/dt, dv/dt) of the ray (u is monotone along a line that misses the axis, so
   the sign of dv/dt decides).  If the tangents are parallel or their intersection
   lies behind the first end point, the box is extended to the map's edge in the
   direction the trajectory turns.  The test is applied on the cone as well (its
   v = z_s is convex along a ray, so it can turn); the cylinder and plane cannot turn.
7. *Axis plane.*  "Slopes infinite (or close to it)" is taken as: the sign of
   (o x d)_z is not determined by the arithmetic (within 4 ulp of its products).
   Such rays get single-column boxes and are split at the pole they pass.
8. *Seam.*  u is unwrapped next to the segment's first end point the shorter way
   round (a line subtends less than half a turn), with sign((o x d)_z) deciding within
   rounding of half a turn.
9. *Reconstructions.*  The paper's final step is exact for ``midpoint4`` (its own
   four-triangle reconstruction).  For ``bilinear`` and ``bicubic`` scenes the same
   chord is intersected with that reconstruction inside the texel (bilinear: split at
   the chord's quadratic vertex, bisection; bicubic: 16 sub-intervals, bisection), and
   bicubic rectangles are scanned through per-cell bounds because Catmull-Rom
   overshoots its samples.
10. *Open ends and the plane's edges.*  The search runs on the ray's parts inside the
    shell *and* inside the surface's domain; an intersection is any sign change of
    h - T there (the surface is an open sheet), so a ray can also hit a cylinder from
    inside.
11. *Termination.*  An explicit stack, at most ``MAX_DEPTH`` = 60 levels (each level
    halves the height range) and a budget of nodes per ray; either limit sets
    ``BUDGET_EXHAUSTED`` (at the depth limit the chord is solved in the first end
    point's texel).  ``tolerance`` is not used: the paper stops at one texel.
12. *Shadows* use the same probe with the caller's ``sense`` (only a crossing into the
    solid counts), which excludes the probe's own starting point without an epsilon.
13. *Neighbouring texels.*  Taken literally, a segment whose end points lie in two
    neighbouring texels is split at M again and again: the half straddling the shared
    edge never lies in one texel, so the recursion halves the height range ~50 times
    onto the edge and stops only at float resolution.  We take M on the texel edge
    instead (as the paper does with the equator), so each part lies in one texel.  The
    final chords then span the whole part of the segment inside a texel (the literal
    recursion's chords near the edge would be shorter).
14. *Exact bounds.*  End points on a bounding volume carry the bound's height exactly,
    and the sign of h - T at the search's frontier decides crossings that rounding puts
    exactly on a segment's end (see the kernels' docstring).  Without this, rays onto
    the flat faces of Figure 15's integer-truncated cube (heights exactly at a bound)
    are missed.

Known, measured weaknesses of the method (``idm-harness stress``, the per-case tables):
the chord in the final texel is not the ray's curved projection, and its height is
linear in t although the ray's is not (worst near a silhouette's closest approach and
in coarse textures): hits up to about half a texel off, and occasionally a shallow
crossing missed or a hit late; the tangent-intersection box is only guaranteed where
the trajectory is concave or convex (the sphere's hemispheres); the scan is
O(rectangle area) per step (about 3x minmax's time on Figure 13's 800 x 400 texture).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idm._numba_config import interleaved_workers, set_threads

from idm.surfaces._kernels import pack_surface
from idm.texture._kernels import INTERP_CODES
from idm.tolerances import DEFAULT_MAX_NODES

from . import _kernels_paper as K
from ._kernels_records import EVENT_FIELDS, Rays, Results, Texture, event_dicts

__all__ = ["EVENT_FIELDS", "EVENT_NAMES", "PaperPrepared", "prepare", "trace", "trace_ray"]


# events: the one format of both methods (``EVENT_FIELDS``, ``_kernels_records``); here
# code = the piece's code (PIECE_NAMES), the box flags (scan), the split reason (SPLIT_NAMES),
# or the path of a hit at a segment's start (1 a sign marker, 2 a rejected box, 3 a cut);
# (a, b, c, e) = the box u [a, b] x v [c, e] (scan), (u_a, u_b, v_a, v_b) (refine),
# (row, column, s, found) (texel), (u, u, v, v) (hit); (lo, hi) = the bounds of T;
# (ha, hb) = the ray's heights at the segment's ends; x1 = M's t (split), the hit's t
# (texel) or s (hit); x2 = the samples read (scan).
EVENT_NAMES = {K.EV_PIECE: "piece", K.EV_SCAN: "scan", K.EV_REJECT: "reject", K.EV_REFINE: "refine",
               K.EV_SPLIT: "split", K.EV_FINAL: "texel", K.EV_HIT: "hit", K.EV_BUDGET: "budget"}
SPLIT_NAMES = {K.SPLIT_MIDDLE: "middle surface", K.SPLIT_EQUATOR: "equator",
               K.SPLIT_POLE: "pole (axis plane)", K.SPLIT_T: "half-way in t (constant height)",
               K.SPLIT_TEXEL: "texel edge (neighbouring texels)"}
PIECE_NAMES = {0: "bounds", 1: "front half (to closest approach)", 2: "back half (from closest approach)"}


@dataclass
class PaperPrepared:
    """What the paper's method needs per object: no precomputed search structure.

    ``t_lo``/``t_hi`` are the global T_min/T_max found a priori by scanning the whole
    texture (§4); ``cell_lo``/``cell_hi`` are only filled for bicubic (see choice 9).
    """

    kind: int
    sp: np.ndarray                # ``idm.surfaces._kernels.pack_surface``'s vector
    heights: np.ndarray
    cell_lo: np.ndarray
    cell_hi: np.ndarray
    interp: int
    periodic: bool
    t_lo: float
    t_hi: float
    max_nodes: int = DEFAULT_MAX_NODES

    @property
    def nbytes(self):
        """Extra memory beyond the texture itself (the bicubic per-cell bounds only)."""
        return int(self.cell_lo.nbytes + self.cell_hi.nbytes) if self.interp == K.BICUBIC else 0

    def records(self):
        """The kernels' records: (``Texture``, ``CellBounds``, ``Bounds``)."""
        return (Texture(self.heights, self.interp, self.periodic), K.CellBounds(self.cell_lo, self.cell_hi),
                K.Bounds(self.t_lo, self.t_hi))


def prepare(obj, max_nodes=DEFAULT_MAX_NODES):
    """Per-object data of the paper's method (idm.search interface)."""
    tex = obj.texture
    t_lo, t_hi = tex.bounds()
    kind, sp = pack_surface(obj.surface, t_lo, t_hi)
    interp = INTERP_CODES[tex.interpolation]
    heights = np.ascontiguousarray(tex.heights, dtype=np.float64)
    if interp == K.BICUBIC:
        lo, hi = tex.cell_bounds()
        lo, hi = np.ascontiguousarray(lo), np.ascontiguousarray(hi)
    else:
        lo = hi = np.zeros((1, 1))
    return PaperPrepared(kind, sp, heights, lo, hi, interp, bool(tex.periodic_u),
                         float(t_lo), float(t_hi), int(max_nodes))


def _as_rows(x, n, name, dtype=np.float64):
    a = np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=dtype), (n,)))
    return a


def trace(obj, prepared, o_local, d_local, t_min, t_max, tolerance=None, threads=None, sense=None, any_hit=False):
    """First root of h(X(t)) - T(u, v) on each ray, by the paper's search (idm.search interface).

    o_local, d_local : (n, 3) float64 local-frame origins and (unnormalised) directions.
    t_min, t_max : (n,) float64.  sense : (n,) int8 or None (0 for every ray).

    Returns t (n,) (inf on a miss), u, v (n,) (NaN on a miss), flags (n,) uint32,
    steps (n,) int64 (nodes visited + samples read).
    """
    P = prepared if prepared is not None else prepare(obj)
    O = np.ascontiguousarray(o_local, dtype=np.float64)
    D = np.ascontiguousarray(d_local, dtype=np.float64)
    if O.ndim != 2 or O.shape[1] != 3 or D.shape != O.shape:
        raise ValueError(f"o_local, d_local: expected two (n, 3) arrays, got {O.shape} and {D.shape}")
    n = len(O)
    t_min = _as_rows(t_min, n, "t_min")
    t_max = _as_rows(np.inf if t_max is None else t_max, n, "t_max")
    sense = _as_rows(0 if sense is None else sense, n, "sense", np.int8)
    out = Results(np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.uint32), np.empty(n, np.int64))
    if n:
        prev = set_threads(threads)
        try:
            K.trace_batch(P.kind, P.sp, *P.records(), Rays(O, D, t_min, t_max, sense), P.max_nodes,
                          interleaved_workers(n), out)
        finally:
            set_threads(prev)
    return tuple(out)


def trace_ray(obj, o_local, d_local, t_min=0.0, t_max=np.inf, sense=0, prepared=None,
              max_events=20000):
    """One ray's search with every step recorded.

    Returns a dict: ``t, u, v, flags, steps`` (as ``trace``) and ``events``, a list of
    dicts (fields ``EVENT_FIELDS``, ``type`` named by ``EVENT_NAMES``), and
    ``truncated`` (more events happened than ``max_events``).
    """
    P = prepared if prepared is not None else prepare(obj)
    ev = np.zeros((int(max_events), K.N_EV))
    o = np.ascontiguousarray(o_local, dtype=np.float64).reshape(3)
    d = np.ascontiguousarray(d_local, dtype=np.float64).reshape(3)
    t, u, v, flags, steps, nev = K.trace_one(P.kind, P.sp, *P.records(), o, d, float(t_min), float(t_max),
                                             int(sense), P.max_nodes, ev)
    events = event_dicts(ev, nev)
    for e in events:
        e["type"] = EVENT_NAMES.get(e["type"], str(e["type"]))
    return {"t": float(t), "u": float(u), "v": float(v), "flags": int(flags), "steps": int(steps),
            "events": events, "truncated": bool(nev > len(ev)), "t_bounds": (P.t_lo, P.t_hi)}
