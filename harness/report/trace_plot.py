"""Pictures of one ray's texture-space search, drawn from a trace entry.

A trace entry is what ``harness.tracing.trace_object`` returns for one
object: the ray's pieces inside the shell, the search method's own recorded
events (``idm.search.paper.trace_ray`` / ``idm.search.minmax.trace_ray``) and the
result.  Two kinds of axes are drawn from it, and both the ``trace`` command and
the ``figures`` gallery (Figures 9-12 of the paper) compose them:

* ``texture_space(ax, ...)``: the height map, the ray's (u, v) trajectory (solid
  up to the hit, dashed after), the searched boxes (kept / abandoned), the final
  texels, H / D / M points and the hit; ``zoom=True`` frames the searched part;
* ``profile(ax, ...)``: the ray's height h(t) above the base surface against the
  surface T(u(t), v(t)) along it, with the global bounds and the M points.

``draw(entry, obj, o, d, path, title)`` is the ``trace`` command's picture: the
whole map, the zoom and the profile side by side.
"""

from __future__ import annotations

import math

import numpy as np

LEGEND = ("cyan o: H (piece start)   magenta s: D (piece end)   white ^: M   green/red boxes: searched "
          "(kept/abandoned)   yellow/orange: final texels (root/none)   red *: hit")


def _matplotlib():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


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


def _pieces(entry):
    return np.asarray(entry["pieces"]) if entry["pieces"] else np.zeros((0, 2))


def _searched(entry, t, pieces):
    """The part of the ray the search went through: up to the hit (the rest is drawn dashed)."""
    hit = math.isfinite(entry["t"])
    t_end = entry["t"] if hit else (float(pieces[-1, 1]) if len(pieces) else 0.0)
    return t <= t_end if len(t) else np.zeros(0, bool)


def texture_space(ax, entry, obj, o, d, zoom=False, colorbar=None, title=None, whole_line=False):
    """Draw the texture-space view of one traced ray on ``ax``.

    Parameters
    ----------
    entry : a trace entry (``trace_object``); o, d : the ray in the object's local frame
    zoom : frame the searched part of the trajectory (with the sample grid when readable)
    colorbar : a matplotlib figure to put the height colour bar on (None: no bar)
    title : the axes' title (default: what the view shows)
    whole_line : also draw the projection of the whole line, far beyond the shell (dotted),
        the curve of the paper's Figure 9
    """
    A = obj.texture.heights
    Ht, Wt = A.shape
    pieces = _pieces(entry)
    t, uvh = _trajectory(obj, o, d, pieces)
    events = entry["events"]
    scans = [e for e in events if e["type"] == "scan"]
    rejected = {(e["ta"], e["tb"]) for e in events if e["type"] == "reject"}
    splits = [e for e in events if e["type"] == "split"]
    texels = [e for e in events if e["type"] == "texel"]
    hit = math.isfinite(entry["t"])
    searched = _searched(entry, t, pieces)

    def point_uv(tt):
        u, v, _ = obj.surface.to_uvh(o + tt * d)
        return float(u), float(v)

    from matplotlib.patches import Rectangle

    im = ax.imshow(A, origin="lower", extent=(0, 1, 0, 1), aspect="auto", cmap="terrain", interpolation="nearest")
    if colorbar is not None:
        colorbar.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="height T (object units)")
    if whole_line:
        dd = float(d @ d)
        if dd > 0:
            tc = -float(o @ d) / dd                        # closest approach to the base's origin
            span = 50.0 * obj.length_scale() / np.sqrt(dd)
            tl = tc + span * np.sinh(np.linspace(-6.0, 6.0, 6000)) / np.sinh(6.0)   # dense near tc
            ul, vl, _ = obj.surface.to_uvh(o[None, :] + tl[:, None] * d[None, :])
            for seg in _polyline_breaks(ul, vl, tl):
                ax.plot(ul[seg], vl[seg], ":", color="black", lw=1.0)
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
        um, vm = point_uv(e["x1"])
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
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(5))       # tick labels of a narrow panel stay apart
        ax.set_title(title or "zoom (texel edges: thin lines between sample centres)", fontsize=9)
    else:
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_title(title or "texture space: height map, the ray's (u, v) trajectory", fontsize=9)
    ax.set_xlabel("u")
    ax.set_ylabel("v")


def profile(ax, entry, obj, o, d, title=None):
    """Draw h(t) of the ray against T(u(t), v(t)) along it (the searched part) on ``ax``."""
    pieces = _pieces(entry)
    t, uvh = _trajectory(obj, o, d, pieces)
    searched = _searched(entry, t, pieces)
    splits = [e for e in entry["events"] if e["type"] == "split"]
    hit = math.isfinite(entry["t"])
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
            ax.axvline(e["x1"], color="k", lw=0.3, alpha=0.4)
        if hit:
            _, _, hh = obj.surface.to_uvh(o + entry["t"] * d)
            ax.plot([entry["t"]], [float(hh)], "*", ms=12, mfc="red", mec="k")
        ax.legend(fontsize=8, loc="best")
        if len(t) > 1 and t[-1] > t[0]:
            pad = 0.03 * (t[-1] - t[0])
            ax.set_xlim(t[0] - pad, t[-1] + pad)
    ax.set_xlabel("t (world units along the ray)")
    ax.set_ylabel("height above the base surface")
    ax.set_title(title or "profile: T_max / T_min dashed, M points as thin lines", fontsize=9)


def draw(entry, obj, o, d, path, title):
    """The ``trace`` command's picture: whole map, zoom and profile side by side, saved as PNG."""
    plt = _matplotlib()
    fig = plt.figure(figsize=(15, 5.2))
    axes = [fig.add_subplot(1, 3, k) for k in (1, 2, 3)]
    texture_space(axes[0], entry, obj, o, d, zoom=False, colorbar=fig)
    texture_space(axes[1], entry, obj, o, d, zoom=True)
    profile(axes[2], entry, obj, o, d)
    fig.suptitle(title, fontsize=10)
    fig.text(0.5, 0.01, LEGEND, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _start_text(ray):
    """Where the search of the ray starts, in words ("" for a ray searched from t = 0)."""
    if ray.get("leaving") is not None:
        return (f"the ray starts on object {ray['leaving']}'s surface and leaves it: only a crossing into "
                f"that object's solid counts there (sense +1)")
    if ray.get("t_min"):
        return f"the search starts at t = {ray['t_min']:.9g}"
    return ""


def trace_page(doc, ray_text, pictures, flag_names, command=""):
    """The ``trace`` command's ``index.html``: the result beside the reference's and the oracle's,
    then per object its picture (``pictures``: {object index: PNG name}) and every recorded event."""
    from .html import esc, fmt, page, table

    res, truth = doc["result"], doc.get("truth", {})
    o, d = doc["ray"]["origin"], doc["ray"]["direction"]

    def t_text(hit, t):
        return f"{t:.12g}" if hit else "miss"

    rows = [(f"IDM ({doc['method']})", t_text(res["hit"], res["t"]), "—", "—",
             ", ".join(res["flags"]) or "—")]
    ora = truth.get("oracle", {})
    names = {"reference": "reference mesh (certified, refined)",
             "oracle": "brute-force oracle" + (f" (from t = {ora['t_min']:.3g})" if ora.get("t_min") else "")}
    for key, v in truth.items():
        if not v.get("asked", True):
            rows.append((names.get(key, key), "not asked (below)", "—", "—", "—"))
            continue
        diff = ("disagrees: " + ("hit" if v["hit"] else "miss")) if not v["agrees"] else \
            (f"{v['t_minus_truth']:.3g}" if v["t_minus_truth"] is not None else "both miss")
        rows.append((names.get(key, key), t_text(v["hit"], v["t"]),
                     f"{v['bound']:.3g}" + (" (uncertain)" if v.get("uncertain") else "") if "bound" in v else "—",
                     diff, "—"))
    body = [f"<h1>trace: {esc(doc['scene'])}, {esc(ray_text)}, method {esc(doc['method'])}</h1>",
            f'<p class="note">origin {esc([round(x, 9) for x in o])}, direction {esc([round(x, 9) for x in d])}'
            + (f"; {esc(_start_text(doc['ray']))}" if _start_text(doc["ray"]) else "")
            + (f"; replay: <code>{esc(command)}</code>" if command else "") + "</p>",
            table(["engine", "t (world units)", "proven bound", "IDM t − this t", "flags"], rows, cls="trace-summary"),
            '<p class="note">t of the first hit along the ray; the reference\'s bound is proven (docs/reference-mesh.md); '
            'the oracle marches the exact surface (harness/brute_force.py). Data: <a href="trace.json">trace.json</a>.</p>']
    body += [f'<p class="note">{esc(names.get(k, k))} not asked: {esc(v["why"])}.</p>' for k, v in truth.items()
             if not v.get("asked", True)]
    for entry in doc["objects"]:
        k = entry["object"]
        head = (f"hit t = {entry['t']:.12g}, (u, v) = ({entry['u']:.6f}, {entry['v']:.6f})"
                if math.isfinite(entry["t"]) else "miss")
        body.append(f"<h2>object {k}: {esc(entry['surface'])} '{esc(entry['name'])}'</h2>")
        body.append(f"<p>{esc(head)}; flags {esc(', '.join(flag_names(entry['flags'])) or '—')}; work counter "
                    f"{fmt(entry['steps'])} (Hits.steps: the engine's own count of search steps); "
                    f"{len(entry['events'])} events recorded{' (truncated at --max-events)' if entry['truncated'] else ''}</p>")
        if entry["note"]:
            body.append(f'<p class="note">{esc(entry["note"])}</p>')
        if k in pictures:
            body.append(f'<figure><a href="{esc(pictures[k])}"><img src="{esc(pictures[k])}" class="trace" '
                        f'alt="trajectory of the ray over object {k}\'s height map"></a>'
                        f"<figcaption>{esc(LEGEND)}</figcaption></figure>")
        if not entry["pieces"]:
            body.append("<p>the ray does not reach the shell</p>")
        if entry["events"]:
            ev = [(i, e["type"], e["depth"], f"{e['ta']:.9g}", f"{e['tb']:.9g}", e["text"])
                  for i, e in enumerate(entry["events"])]
            body.append(table(["#", "step", "depth", "t_a", "t_b", "decision"], ev, cls="trace-events"))
    return page(f"trace {doc['scene']} {ray_text}", "".join(body))
