"""Special cases of the texture-space search: a method-independent classification of
rays, and per-case error tables (paper vs minmax vs the reference mesh and the
brute-force oracle).

Both IDM methods set ``Hits.flags`` for the cases *they* met while searching (the
bits of ``idm.hits``), and those are what the reports' flag overlays show.  To put
the two methods side by side the tables here use one classification computed from
the ray's geometry alone (``classify``): the same ray falls in the same case whichever
method is judged.  Definitions (the part of the ray considered is the part inside
the shell ``T_min <= h <= T_max`` and inside the surface's domain, up to ``t_stop``,
normally the reference's hit):

=================  ==============================================================
case               the ray ...
=================  ==============================================================
ordinary (ii)      none of the cases below (the paper's Figure 10 ii)
through-axis (i)   passes the sphere's axis within the polar texel row
turning-point      has an interior extremum of v (paper case iii: near a pole of
(iii)              the sphere; on a cone v = z_s is convex along a ray)
equator (iv)       crosses the sphere's equator
axis-plane         lies in a plane containing the axis (angle below 1e-9 rad)
silhouette         meets the outer bound but never the inner one
seam               crosses u = 0
pole               reaches the polar texel rows of the sphere (v < 1/(2H) or > 1 - 1/(2H))
grazing            has its lowest height within 1e-3 of the shell's thickness from a
                   bound, or meets the reference surface at |cos| < 0.02
inside-shell       starts inside the shell
open-end           enters or leaves through an open end / the plane's edge
=================  ==============================================================

The samples are dense (``samples`` per object per ray) and the closest approaches
are analytic where that is one line, so the classification is a description, not a
proof: borderline rays may fall on either side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idm import hits as H
from idm.search import DEFAULT_METHOD, METHODS
from idm.tolerances import GRAZING_BAND   # the methods' definition of grazing a bound

from .brute_force import ball_interval

__all__ = ["CASES", "CaseTable", "case_table", "classify", "format_table", "special_cases_page",
           "texel_length", "verify_crossing"]

# (name, bit) in table order; "ordinary" and "all" are computed
CASES = (
    ("all rays", None),
    ("ordinary (ii)", 0),
    ("through-axis (i)", H.THROUGH_AXIS),
    ("turning-point (iii)", H.TURNING_POINT),
    ("equator (iv)", H.EQUATOR),
    ("axis-plane", H.AXIS_PLANE),
    ("silhouette", H.SILHOUETTE),
    ("seam", H.SEAM),
    ("pole", H.POLE),
    ("grazing", H.GRAZING),
    ("inside-shell", H.INSIDE_SHELL),
    ("open-end", H.OPEN_END),
)
GEOMETRIC_BITS = (H.THROUGH_AXIS | H.TURNING_POINT | H.EQUATOR | H.AXIS_PLANE | H.SILHOUETTE | H.SEAM
                  | H.POLE | H.GRAZING | H.INSIDE_SHELL | H.OPEN_END)
AXIS_PLANE_ANGLE = 1e-9
GRAZING_COS = 0.02


def _classify_object(obj, o, d, t_lo, t_stop, samples):
    """Geometric flags of rays (local frame) against one object."""
    n = len(o)
    flags = np.zeros(n, np.uint32)
    surf = obj.surface
    T_lo, T_hi = obj.height_bounds
    Htex, Wtex = obj.texture.shape
    name = surf.name
    periodic = surf.periodic_u
    centre, radius = surf.bounding_ball(T_lo, T_hi)
    lo, hi = ball_interval(o, d, centre, radius * (1 + 1e-9) + 1e-300)
    lo = np.maximum(lo, t_lo)
    full_hi = hi.copy()
    hi = np.minimum(hi, t_stop)
    live = np.flatnonzero(lo < hi)
    if live.size == 0:
        return flags
    oo, dd = o[live], d[live]
    s = np.linspace(0.0, 1.0, samples)
    T = lo[live, None] + (hi[live] - lo[live])[:, None] * s[None, :]
    X = oo[:, None, :] + T[..., None] * dd[:, None, :]
    u, v, h = surf.to_uvh(X)
    band = GRAZING_BAND * (T_hi - T_lo)
    inshell = (h >= T_lo) & (h <= T_hi) & surf.in_domain(u, v)
    anyin = inshell.any(axis=1)
    f = np.zeros(len(live), np.uint32)
    pair = inshell[:, 1:] & inshell[:, :-1]
    # the whole ray (not only up to t_stop) for bound tangency / silhouettes
    T2 = lo[live, None] + (np.maximum(full_hi[live], hi[live]) - lo[live])[:, None] * s[None, :]
    X2 = oo[:, None, :] + T2[..., None] * dd[:, None, :]
    _, _, h2 = surf.to_uvh(X2)
    h_min = np.min(h2, axis=1)
    if name == "sphere":
        a = np.sum(dd * dd, axis=1)
        tc = -np.sum(oo * dd, axis=1) / a
        h_min = np.minimum(h_min, np.linalg.norm(oo + tc[:, None] * dd, axis=1) - surf.radius)
    if periodic:
        f[anyin & (h_min > T_lo)] |= H.SILHOUETTE
    f[anyin & ((np.abs(h_min - T_hi) <= band) | (np.abs(h_min - T_lo) <= band))] |= H.GRAZING
    # inside the shell at the start
    x0 = oo + lo[live, None] * dd
    u0, v0, h0 = surf.to_uvh(x0)
    started_inside = lo[live] == np.broadcast_to(t_lo, (n,))[live]
    f[started_inside & (h0 >= T_lo) & (h0 <= T_hi) & surf.in_domain(u0, v0)] |= H.INSIDE_SHELL
    if periodic:
        nz = oo[:, 0] * dd[:, 1] - oo[:, 1] * dd[:, 0]
        scale = np.hypot(oo[:, 0], oo[:, 1]) * np.hypot(dd[:, 0], dd[:, 1])
        axis_plane = (np.abs(nz) <= AXIS_PLANE_ANGLE * scale) | (np.hypot(dd[:, 0], dd[:, 1]) == 0)
        f[anyin & axis_plane] |= H.AXIS_PLANE
        # seam: y changes sign with x > 0 between in-shell samples
        y = X[..., 1]
        x = X[..., 0]
        cross = pair & (np.sign(y[:, 1:]) != np.sign(y[:, :-1])) & ((x[:, 1:] > 0) | (x[:, :-1] > 0))
        f[cross.any(axis=1)] |= H.SEAM
    if name == "sphere":
        z = X[..., 2]
        eq = pair & (np.sign(z[:, 1:]) != np.sign(z[:, :-1]))
        f[eq.any(axis=1)] |= H.EQUATOR
        polar = 0.5 / Htex
        f[(inshell & ((v <= polar) | (v >= 1 - polar))).any(axis=1)] |= H.POLE
        # through the axis within the polar row: closest approach to the axis
        axy = dd[:, 0] ** 2 + dd[:, 1] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(axy > 0, -(oo[:, 0] * dd[:, 0] + oo[:, 1] * dd[:, 1]) / axy, np.nan)
        pa = oo + np.nan_to_num(ta)[:, None] * dd
        rho_a = np.hypot(pa[:, 0], pa[:, 1])
        r_a = np.linalg.norm(pa, axis=1)
        ua, va, ha = surf.to_uvh(pa)
        ok = (np.isfinite(ta) & (ta >= lo[live]) & (ta <= hi[live]) & (ha >= T_lo) & (ha <= T_hi)
              & (rho_a <= r_a * math.sin(0.5 * math.pi / Htex)))
        f[ok] |= H.THROUGH_AXIS | H.POLE
        # a ray parallel to the axis: through it if it runs inside the polar row
        par = (axy == 0) & anyin & (np.hypot(oo[:, 0], oo[:, 1]) <= (surf.radius + T_hi) * math.sin(0.5 * math.pi / Htex))
        f[par] |= H.THROUGH_AXIS | H.POLE
        # turning point of the latitude: d/dt (z / |p|) = 0 is linear in t
        oo2 = np.sum(oo * oo, axis=1)
        b = np.sum(oo * dd, axis=1)
        a = np.sum(dd * dd, axis=1)
        den = b * dd[:, 2] - a * oo[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            te = (oo[:, 2] * b - dd[:, 2] * oo2) / den
        pe = oo + np.nan_to_num(te)[:, None] * dd
        _, _, he = surf.to_uvh(pe)
        ok = (np.isfinite(te) & (te > lo[live]) & (te < hi[live]) & (he >= T_lo) & (he <= T_hi))
        f[ok] |= H.TURNING_POINT
    elif name == "cone":
        dv = np.diff(v, axis=1)
        sig = np.where(np.abs(dv) > 1e-12, np.sign(dv), 0)
        turn = np.zeros(len(live), bool)
        for k in range(1, samples - 1):
            turn |= inshell[:, k] & pair[:, k - 1] & pair[:, k] & (sig[:, k - 1] * sig[:, k] < 0)
        f[turn] |= H.TURNING_POINT
    if name in ("cylinder", "cone", "plane"):
        dom = surf.in_domain(u, v)
        shellh = (h >= T_lo) & (h <= T_hi)
        edge = (inshell[:, 1:] & shellh[:, :-1] & ~dom[:, :-1]) | (inshell[:, :-1] & shellh[:, 1:] & ~dom[:, 1:])
        f[edge.any(axis=1)] |= H.OPEN_END
    flags[live] = f
    return flags


def classify(scene, origins, directions, t_min=0.0, t_stop=None, normals=None, samples=192, chunk=4096):
    """Geometric special-case flags (``idm.hits`` bits) of world rays, method-independent.

    Parameters
    ----------
    origins, directions : (n, 3) world rays (directions as given to the methods).
    t_min : where the rays start (scalar or (n,)).
    t_stop : (n,) where the search ends (the reference hit; inf on a miss), default inf.
    normals : (n, 3) reference geometric normals at the hits (NaN on misses), for
        grazing hits; optional.
    """
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.ascontiguousarray(directions, dtype=np.float64)
    n = len(o)
    t_min = np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,)).copy()
    t_stop = np.full(n, np.inf) if t_stop is None else np.where(np.isfinite(t_stop), t_stop, np.inf)
    flags = np.zeros(n, np.uint32)
    for obj in scene.objects:
        for s0 in range(0, n, chunk):
            sl = slice(s0, min(n, s0 + chunk))
            ol = obj.transform.to_local(o[sl])
            dl = obj.transform.vector_to_local(d[sl])
            with np.errstate(over="ignore", invalid="ignore"):     # far samples of flattened objects
                flags[sl] |= _classify_object(obj, ol, dl, t_min[sl], t_stop[sl], samples)
    if normals is not None:
        nn = np.asarray(normals, dtype=np.float64)
        du = d / np.linalg.norm(d, axis=1, keepdims=True)
        with np.errstate(invalid="ignore"):
            c = np.abs(np.sum(nn * du, axis=1))
        flags[np.isfinite(c) & (c < GRAZING_COS)] |= H.GRAZING
    return flags


def texel_length(scene):
    """The shortest texel length of any object at its widest point (world units)."""
    from .brute_force import default_step

    return 4.0 * default_step(scene)


def _g(scene, o, d, ts):
    """h - T of every object at the points o + t d (world), NaN outside an object's domain;
    (len(ts), n_objects)."""
    out = np.full((len(ts), len(scene.objects)), np.nan)
    for k, obj in enumerate(scene.objects):
        X = obj.transform.to_local(o[None, :] + ts[:, None] * d[None, :])
        u, v, h = obj.surface.to_uvh(X)
        g = h - obj.texture(u, v)
        out[:, k] = np.where(obj.surface.in_domain(u, v), g, np.nan)
    return out


def verify_crossing(scene, origin, direction, t, window, steps=4001, t_min=0.0, t_before=np.inf, sense=0):
    """Is there a sign change of h - T on the ray near ``t``?

    Two tests, for a disagreement with the oracle: a fine march over ``t +- window``
    (features thinner than the oracle's step), and sign changes among 801 samples of
    nested windows ``t +- window 4^-k`` down to 8 ulp of t (crossings confined to a
    vanishing interval, like a ray passing 1e-14 from a pole, where u sweeps half a
    turn through the fan of polar heights).  Only crossings before ``t_before`` count;
    ``sense`` +1 accepts only a change from h > T to h < T (a ray leaving a surface:
    its own starting root is the other way round), and then only the sign tests run.
    Returns the t of a verified crossing (inf if none).
    """
    from .brute_force import intersect

    o = np.asarray(origin, dtype=np.float64).reshape(3)
    dd = np.asarray(direction, dtype=np.float64).reshape(3)
    lo = max(float(t_min), float(t) - window)
    hi = min(float(t) + window, float(t_before))
    if hi > lo and sense == 0:
        hits = intersect(scene, o[None, :], dd[None, :], t_min=lo, t_max=hi,
                         step=max(2 * window / steps, 1e-300))
        if np.isfinite(hits.t[0]) and hits.t[0] < t_before:
            return float(hits.t[0])
    # nested windows t +- window * 4^-k down to a few ulp, 801 samples each: a crossing
    # confined to a vanishing interval around t shows up at some level
    scale = max(abs(float(t)), 1e-300)
    floor = 8 * np.finfo(float).eps * scale
    w = float(window)
    while w >= floor:
        ts = float(t) + np.linspace(-w, w, 801)
        ts = ts[(ts > t_min) & (ts < t_before)]
        if len(ts) > 1:
            g = _g(scene, o, dd, ts)
            ga, gb = g[:-1], g[1:]
            if sense > 0:
                flip = (ga > 0) & (gb <= 0)
            elif sense < 0:
                flip = (ga < 0) & (gb >= 0)
            else:
                flip = ((ga > 0) & (gb <= 0)) | ((ga < 0) & (gb >= 0))
            flip &= np.isfinite(ga) & np.isfinite(gb)
            if flip.any():
                k = np.argwhere(flip)[0][0]
                return float(ts[k + 1])
        w *= 0.25
    return np.inf


# --------------------------------------------------------------------------- tables

@dataclass
class CaseTable:
    """Per-case counts for several methods against the reference and the oracle.

    rows : [{"case", "rays", <method>: {"ref": {...}, "bf": {...}, "steps_mean", "budget"}}]
        with per comparison ``miss`` (the other hits, the method does not), ``extra``
        (the method hits, the other does not), ``off`` (both hit, |dt| > dt_tol),
        ``dt_p99_texels``, ``dt_max_texels``.
    """

    rows: list
    methods: list
    dt_tol: float
    texel: float
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def to_dict(self):
        return {"rows": self.rows, "methods": self.methods, "dt_tol": self.dt_tol, "texel": self.texel,
                "timings": self.timings, "notes": self.notes}


def _cmp(t_m, t_o, sel, dt_tol, texel, verified=None, unjudged=None, backed=None):
    """miss / extra / off counts of t_m against t_o on rows ``sel``.

    verified : rows whose method hit is a crossing the oracle's step skipped (``oracle_missed``)
    unjudged : rows the judge ``t_o`` abstains on (the reference's uncertain pixels): not counted,
        reported as ``unjudged``
    backed : rows where the certified reference agrees with the method (the oracle, a march, is
        believed wrong there): not counted, reported as ``reference_backed``
    """
    n = len(t_m)
    none = np.zeros(n, bool)
    ok = none if verified is None else np.asarray(verified, bool)
    skip = none if unjudged is None else np.asarray(unjudged, bool)
    back = none if backed is None else np.asarray(backed, bool)
    differs = ~_agree(t_m, t_o, dt_tol)
    back = back & differs                   # backed only where the oracle would count it against the method
    keep = sel & ~ok & ~skip & ~back
    hm, ho = np.isfinite(t_m[keep]), np.isfinite(t_o[keep])
    both = hm & ho
    dt = np.abs(t_m[keep][both] - t_o[keep][both])
    return {"miss": int((ho & ~hm).sum()), "extra": int((hm & ~ho).sum()), "off": int((dt > dt_tol).sum()),
            "oracle_missed": int((sel & ok & ~skip).sum()), "unjudged": int((sel & skip).sum()),
            "reference_backed": int((sel & back & ~ok & ~skip).sum()),
            "dt_p99_texels": float(np.percentile(dt, 99) / texel) if dt.size else 0.0,
            "dt_max_texels": float(dt.max() / texel) if dt.size else 0.0}


def _agree(t_a, t_b, tol):
    """Rows where both miss, or both hit within ``tol`` (a number or a per-row array)."""
    ha, hb = np.isfinite(t_a), np.isfinite(t_b)
    with np.errstate(invalid="ignore"):
        return (~ha & ~hb) | (ha & hb & (np.abs(np.where(ha & hb, t_a - t_b, 0.0)) <= tol))


def case_table(case_flags, method_t, ref_t=None, bf_t=None, method_flags=None, method_steps=None,
               dt_tol=None, texel=1.0, timings=None, notes=None, verified=None, ref_uncertain=None,
               ref_bound=None, ref_verified=None):
    """Build a ``CaseTable``.

    case_flags : (n,) geometric flags (``classify``).
    method_t : {method: (n,) t (inf on a miss)}; ref_t, bf_t : (n,) or None.
    method_flags, method_steps : {method: (n,)} the methods' own flags / work counters.
    dt_tol : |dt| above which a hit counts as off (default 0.01 texel).
    verified : {method: (n,) bool} hits that are crossings the oracle skipped (not counted
        against the method in the brute-force columns).
    ref_uncertain : (n,) bool, the rays the reference does not certify.  The reference judges
        the others, as in the main report; on these the brute-force oracle judges alone.
    ref_bound : (n,) the reference's proven bound on t (added to ``dt_tol`` where the reference
        backs a method against the oracle).
    ref_verified : (n,) bool, reference hits on crossings the oracle skipped ('ref vs bf').

    Which engine is believed right: against the reference, the reference wherever it certifies
    its answer; against the oracle, the oracle only where the reference does not back the method
    (``reference_backed``) and the method's hit is not a crossing the oracle's step skipped.
    """
    verified = verified or {}
    dt_tol = 0.01 * texel if dt_tol is None else float(dt_tol)
    rows = []
    n = len(case_flags)
    for name, bit in CASES:
        if bit is None:
            sel = np.ones(n, bool)
        elif bit == 0:
            sel = (case_flags & GEOMETRIC_BITS) == 0
        else:
            sel = (case_flags & bit) != 0
        row = {"case": name, "rays": int(sel.sum())}
        for m, t in method_t.items():
            entry = {}
            if ref_t is not None:
                entry["ref"] = _cmp(t, ref_t, sel, dt_tol, texel, unjudged=ref_uncertain)
            if bf_t is not None:
                backed = None
                if ref_t is not None:
                    tol = dt_tol + (0.0 if ref_bound is None else np.nan_to_num(ref_bound))
                    backed = _agree(t, ref_t, tol)
                    if ref_uncertain is not None:
                        backed &= ~np.asarray(ref_uncertain, bool)
                entry["bf"] = _cmp(t, bf_t, sel, dt_tol, texel, verified.get(m), backed=backed)
            if method_steps is not None and m in method_steps:
                st = method_steps[m][sel]
                entry["steps_mean"] = float(st.mean()) if st.size else 0.0
            if method_flags is not None and m in method_flags:
                entry["budget"] = int(((method_flags[m][sel] & H.BUDGET_EXHAUSTED) != 0).sum())
            row[m] = entry
        if ref_t is not None and bf_t is not None:
            row["ref_vs_bf"] = _cmp(ref_t, bf_t, sel, dt_tol, texel, ref_verified, unjudged=ref_uncertain)
        rows.append(row)
    return CaseTable(rows=rows, methods=list(method_t), dt_tol=dt_tol, texel=texel,
                     timings=dict(timings or {}), notes=list(notes or []))


def cell_verdict(c, against):
    """(counts text, notes, bad, verdict) of one comparison cell (``_cmp``'s dict) against ``against``:
    "ref" (the reference judges where it certifies), "bf" (the oracle judges where the reference does
    not back the method) or "ref-bf" (the reference against the oracle)."""
    bad = c["miss"] + c["extra"] + c["off"]
    notes = []
    if c.get("oracle_missed"):
        notes.append(f"+{c['oracle_missed']} the oracle's step skipped")
    if c.get("reference_backed"):
        notes.append(f"{c['reference_backed']} backed by the certified reference")
    if c.get("unjudged"):
        notes.append(f"{c['unjudged']} not judged (reference uncertain)")
    if against == "ref":
        verdict = (f"the reference is believed: it certifies its answer on these {bad} rays" if bad
                   else "agrees wherever the reference certifies")
    elif against == "bf":
        verdict = (f"the oracle is believed on these {bad} rays (the reference does not back the method there)"
                   if bad else "agrees with the oracle, or the reference backs it")
    else:
        verdict = (f"{bad} rays where the oracle contradicts the certified reference and no skipped crossing "
                   "explains it: replay them with idm-harness trace" if bad
                   else "the oracle agrees with the certified reference")
    return f"{c['miss']}/{c['extra']}/{c['off']}", notes, bad, verdict


def format_table(table, against=("ref", "bf")):
    """Plain-text rendering: one line per case, per method 'miss/extra/off' against each judge."""
    head = f"{'case':20s} {'rays':>6s}"
    with_ref_bf = all("ref_vs_bf" in r for r in table.rows)
    if with_ref_bf:
        head += f" {'ref vs bf':>16s}"
    for m in table.methods:
        for a in against:
            head += f" {m + ' vs ' + a:>22s}"
        head += f" {m + ' steps':>12s}"
    lines = [head, "-" * len(head)]

    def short(c, kind):
        text, _, _, _ = cell_verdict(c, kind)
        extra = "".join(f" {k}{c[key]}" for k, key in (("+", "oracle_missed"), ("r", "reference_backed"),
                                                          ("u", "unjudged")) if c.get(key))
        return text + extra

    for r in table.rows:
        if r["rays"] == 0 and r["case"] != "all rays":
            continue
        line = f"{r['case']:20s} {r['rays']:6d}"
        if with_ref_bf:
            line += f" {short(r['ref_vs_bf'], 'ref-bf'):>16s}"
        for m in table.methods:
            for a in against:
                c = r[m].get(a)
                line += f" {short(c, a) if c else '-':>22s}"
            line += f" {r[m].get('steps_mean', float('nan')):12.0f}"
        lines.append(line)
    lines.append(f"(miss/extra/off: rays the judge hits and the method misses / the method hits and the judge "
                 f"misses / both hit but |dt| > {table.dt_tol:.3g} = {table.dt_tol / table.texel:.3g} texel. "
                 "Against the reference only the rays it certifies count (uK: K not judged, the reference is "
                 "uncertain there, as in the main report); against the brute-force oracle, +K: hits on "
                 "crossings the oracle's step skipped, verified by a fine local march, rK: rays where the "
                 "certified reference backs the method; neither counts against it)")
    if table.timings:
        lines.append("time: " + ", ".join(f"{k} {v:.3f}s" for k, v in table.timings.items()))
    lines.extend(table.notes)
    return "\n".join(lines)


def table_html(table, against=("ref", "bf")):
    from .report.html import esc

    with_ref_bf = all("ref_vs_bf" in r for r in table.rows)
    th = ("<th rowspan=2>ref vs bf</th>" if with_ref_bf else "") + "".join(
        f"<th colspan={len(against) + 1}>{esc(m)}</th>" for m in table.methods)
    sub = "".join("".join(f"<th>vs {esc(a)}</th>" for a in against) + "<th>steps</th>" for _ in table.methods)

    def cell(c, kind):
        if c is None:
            return "<td>-</td>"
        text, notes, bad, verdict = cell_verdict(c, kind)
        cls = ' class="bad"' if bad else ""
        title = f"{verdict}; p99 |dt| {c['dt_p99_texels']:.3g} texel, max {c['dt_max_texels']:.3g} texel"
        small = "".join(f"<br><small>{esc(n)}</small>" for n in notes)
        return (f"<td{cls} title='{esc(title)}'>{esc(text.replace('/', ' / '))}{small}"
                f"<br><small class='verdict'>{esc(verdict)}</small></td>")

    body = []
    for r in table.rows:
        if r["rays"] == 0 and r["case"] != "all rays":
            continue
        cells = [f"<td>{esc(r['case'])}</td><td>{r['rays']}</td>"]
        if with_ref_bf:
            cells.append(cell(r["ref_vs_bf"], "ref-bf"))
        for m in table.methods:
            for a in against:
                cells.append(cell(r[m].get(a), a))
            cells.append(f"<td>{r[m].get('steps_mean', float('nan')):.0f}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f"<table><tr><th rowspan=2>case</th><th rowspan=2>rays</th>{th}</tr><tr>{sub}</tr>"
            + "".join(body) + "</table>"
            + f"<p>miss / extra / off: rays the judge hits and the method misses / the method hits and the "
              f"judge misses / both hit with |dt| &gt; {table.dt_tol:.3g} ({table.dt_tol / table.texel:.3g} "
              f"texel). Each cell says which engine is believed and why. <b>vs ref</b>: the certified "
              f"reference judges, exactly as the main report does: the pixels it does not certify are not "
              f"judged (counted apart). <b>vs bf</b>: the brute-force oracle judges, except on hits that are "
              f"crossings its step skipped (verified by a fine local march) and on rays where the certified "
              f"reference backs the method. <b>ref vs bf</b>: the reference's own disagreement with the "
              f"oracle under the same rules. Red: a disagreement no rule explains. Hover a cell for p99 and "
              f"max |dt|.</p>")


# --------------------------------------------------------------------------- frames and the report page

def frame_case_table(scene, frames, reference=None, brute=True, max_brute_rays=20000, bf_step=None,
                     timings=None):
    """Per-case table for the camera rays of ``scene``.

    frames : {method: Frame} (e.g. {"paper": ..., "minmax": ...}); reference : Frame or None.
    brute : also march the brute-force oracle (on at most ``max_brute_rays`` pixels, a
        regular subsample; the table then covers those pixels only).
    Returns (CaseTable, geometric flags (H, W)).
    """
    from .brute_force import intersect

    W, Hh = scene.camera.resolution
    origins, dirs = scene.camera.rays()
    n = len(origins)
    idx = np.arange(n)
    notes = []
    if brute and n > max_brute_rays:
        stride = int(math.ceil(n / max_brute_rays))
        idx = idx[::stride]
        notes.append(f"brute-force oracle and the table on every {stride}th pixel ({len(idx)} of {n})")
    ref_t = reference.t.reshape(-1)[idx] if reference is not None else None
    ref_n = reference.normal.reshape(-1, 3)[idx] if reference is not None else None
    ref_unc = ref_bound = None
    if reference is not None and getattr(reference, "uncertain", None) is not None:
        ref_unc = np.asarray(reference.uncertain, bool).reshape(-1)[idx]
    if reference is not None and getattr(reference, "bound", None) is not None:
        ref_bound = np.asarray(reference.bound, np.float64).reshape(-1)[idx]
    bf_t = None
    if brute:
        bf_t = intersect(scene, origins[idx], dirs[idx], step=bf_step).t
    stop = ref_t if ref_t is not None else bf_t
    cf_sub = classify(scene, origins[idx], dirs[idx], t_stop=stop, normals=ref_n)
    cf = np.zeros(n, np.uint32)
    cf[idx] = cf_sub
    texel = texel_length(scene)
    dt_tol = 0.01 * texel
    method_t = {m: f.t.reshape(-1)[idx] for m, f in frames.items()}
    verified, ref_verified = {}, None
    if bf_t is not None:
        step = (bf_step if bf_step is not None else texel / 4.0)

        def skipped_by_oracle(tm):
            """Rows whose hit ``tm`` is a crossing the oracle's step skipped (a fine local march)."""
            ok = np.zeros(len(idx), bool)
            hm, hb = np.isfinite(tm), np.isfinite(bf_t)
            suspect = np.flatnonzero((hm & ~hb) | (hm & hb & (tm < bf_t - dt_tol)))
            for i in suspect[:2000]:
                tv = verify_crossing(scene, origins[idx[i]], dirs[idx[i]], tm[i], max(2 * step, 0.5 * texel),
                                     t_before=bf_t[i] - dt_tol)
                ok[i] = np.isfinite(tv)
            return ok

        verified = {m: skipped_by_oracle(tm) for m, tm in method_t.items()}
        if ref_t is not None:
            ref_verified = skipped_by_oracle(ref_t)
    table = case_table(cf_sub, method_t, ref_t, bf_t,
                       {m: f.flags.reshape(-1)[idx] for m, f in frames.items()},
                       {m: f.steps.reshape(-1)[idx] for m, f in frames.items()},
                       dt_tol=dt_tol, texel=texel, timings=timings, notes=notes, verified=verified,
                       ref_uncertain=ref_unc, ref_bound=ref_bound, ref_verified=ref_verified)
    return table, cf.reshape(Hh, W)


def special_cases_page(entries, slug="special-cases", title="Special cases"):
    """A ``harness.report.Page`` with, per scene, the per-case table and the flag overlays.

    entries : [{"label", "table": CaseTable, "geometric_flags": (H, W) uint32 or None,
                "frames": {method: Frame}}]
    """
    from idm.shading import srgb_preview

    from .report import Page, Section
    from .report import images as I
    from .report.html import esc, swatch_legend

    sections, files = [], {}
    intro = ("<p>Rays are grouped by the special case their geometry meets (a method-independent "
             "classification, <code>harness.special_cases.classify</code>); per case the table counts "
             "how each IDM method disagrees with the reference mesh and with the brute-force oracle. "
             "The overlays show each method's own <code>flags</code> (the cases its search met) and the "
             "geometric classification.</p>")
    sections.append(Section("How to read this page", intro, anchor="intro"))
    for k, e in enumerate(entries):
        label = e["label"]
        parts = [table_html(e["table"])]
        if e["table"].timings:
            parts.append("<p>time: " + esc(", ".join(f"{a} {b:.3f} s" for a, b in e["table"].timings.items()))
                         + "</p>")
        for note in e["table"].notes:
            parts.append(f"<p>{esc(note)}</p>")
        figs = []
        for m, fr in (e.get("frames") or {}).items():
            ov, counts = I.flag_overlay(fr.flags, srgb_preview(fr.image))
            name = f"{k}-{m}-flags.png"
            files[name] = _png_bytes(ov)
            used = {a: b for a, b in I.FLAG_COLOURS.items() if a in counts}
            figs.append(f'<figure><img src="{slug}/{name}" alt="{esc(m)} flags"><figcaption><b>{esc(m)}</b> '
                        f'flags{swatch_legend(used, counts) if used else " (none)"}</figcaption></figure>')
        gf = e.get("geometric_flags")
        if gf is not None:
            base = next(iter((e.get("frames") or {}).values()), None)
            preview = srgb_preview(base.image) if base is not None else np.zeros(gf.shape + (3,), np.uint8)
            ov, counts = I.flag_overlay(gf, preview)
            name = f"{k}-geometric-flags.png"
            files[name] = _png_bytes(ov)
            used = {a: b for a, b in I.FLAG_COLOURS.items() if a in counts}
            figs.append(f'<figure><img src="{slug}/{name}" alt="geometric cases"><figcaption><b>geometric '
                        f'classification</b>{swatch_legend(used, counts) if used else " (none)"}'
                        f'</figcaption></figure>')
        if figs:
            parts.append('<div class="figs">' + "".join(figs) + "</div>")
        sections.append(Section(label, "".join(parts), anchor=f"case-{k}"))
    return Page(slug=slug, title=title, sections=sections, files=files,
                summary="per-case error tables: paper vs minmax vs reference and brute force")


def _png_bytes(rgb):
    from .report import png_bytes

    return png_bytes(rgb)


# --------------------------------------------------------------------------- reports of other commands

def scene_entry(scene, frames=None, reference=None, methods=tuple(METHODS), label=None, brute=True,
                max_brute_rays=20000, timings=None):
    """Everything the special-cases page shows for one scene: renders the methods (and the
    reference) that ``frames`` / ``reference`` do not already hold through the render service
    (warmed up, timed), and builds the per-case table with the brute-force oracle.  Returns the
    entry dict of ``special_cases_page``.  ``timings`` : seconds of the frames handed in."""
    from . import service

    frames = dict(frames or {})
    timings = dict(timings or {})
    for m in methods:
        if m not in frames:
            r = service.render("idm", scene, engine=m, warm_up=True, measure_memory=False)
            frames[m], timings[m] = r.frame, r.wall
    if reference is None:
        r = service.render("reference", scene, options=service.reference_options(), measure_memory=False)
        reference, timings["reference"] = r.frame, r.wall
    table, gf = frame_case_table(scene, {m: frames[m] for m in methods}, reference, brute=brute,
                                 max_brute_rays=max_brute_rays, timings=timings)
    return {"label": label or scene.name, "table": table, "geometric_flags": gf,
            "frames": {m: frames[m] for m in methods}}


def run_entries(results):
    """The special-cases entries for the scenes of a ``run`` (``run --special-cases``), made before the
    report: the method ``run`` rendered is reused, the other one and the brute-force oracle are
    computed here."""
    entries = []
    for r in results:
        method = r.params.get("method", DEFAULT_METHOD)
        frames = {method: r.frames["idm"]}
        frames.update({k: v for k, v in r.frames.items() if k in METHODS})
        timings = {method: r.wall["idm"]}
        if "reference" in r.wall and not r.cached.get("reference"):
            timings["reference"] = r.wall["reference"]
        entries.append(scene_entry(r.scene, frames, r.frames.get("reference"), label=r.label, timings=timings))
    return entries


def report_pages(entries):
    """The special-cases page of ``run_entries``'s entries (builds pages only; renders nothing)."""
    return [special_cases_page(entries)] if entries else []
