"""Small HTML building blocks: escaping, number formatting, tables, inline SVG
histograms, legends and the page shell (CSS inlined, no external resources)."""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
import re
from importlib import resources

import numpy as np


def esc(x):
    return html.escape(str(x), quote=True)


def fmt(v, digits=4):
    """A number for a table: 4 significant digits, '—' for NaN/None, '∞' for inf."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}".replace(",", "\u2009")
    try:
        v = float(v)
    except (TypeError, ValueError):
        return esc(v)
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if v == 0:
        return "0"
    if v == int(v) and abs(v) < 1e9:
        return f"{int(v):,}".replace(",", "\u2009")
    a = abs(v)
    if 1e-3 <= a < 1e5:
        return f"{v:.{digits}g}"
    return f"{v:.{digits - 1}e}"


def table(headers, rows, cls="", raw_cols=()):
    """An HTML table; cells are escaped unless their column index is in raw_cols.
    Numbers are formatted with ``fmt``."""
    out = [f'<table class="{esc(cls)}"><thead><tr>']
    out += [f"<th>{esc(h)}</th>" for h in headers]
    out.append("</tr></thead><tbody>")
    for row in rows:
        cells = []
        for k, c in enumerate(row):
            if k in raw_cols:
                cells.append(f"<td>{c}</td>")
            elif isinstance(c, (int, float, np.integer, np.floating)) and not isinstance(c, bool):
                cells.append(f'<td class="num">{fmt(c)}</td>')
            else:
                cells.append(f"<td>{esc(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def svg_histogram(values, label="", unit="", bins=40, width=360, height=150, markers=None):
    """Inline SVG histogram of the finite values, log-count bars.

    The x axis is logarithmic when the positive values span more than three
    decades.  ``markers``: {name: value} drawn as vertical lines (p95, p99 ...).
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    from ..metrics import with_unit

    title = esc(with_unit(label, unit))
    if v.size == 0:
        return f'<div class="hist empty">{title}: no pixels</div>'
    pos = v[v > 0]
    log_x = pos.size > 0 and pos.max() / max(pos.min(), 1e-300) > 1e3
    if log_x:
        lo, hi = math.log10(max(pos.min(), pos.max() * 1e-8)), math.log10(pos.max())
        if hi <= lo:
            hi = lo + 1
        x = np.log10(np.clip(v, 10 ** lo, None))
    else:
        lo, hi = float(v.min()), float(v.max())
        if hi <= lo:
            hi = lo + (abs(lo) if lo else 1.0)
        x = v
    counts, edges = np.histogram(x, bins=bins, range=(lo, hi))
    pad_l, pad_b, pad_t = 34, 28, 18
    pw, ph = width - pad_l - 8, height - pad_b - pad_t
    cmax = math.log10(counts.max() + 1)
    bw = pw / bins
    parts = [f'<svg class="hist" viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
             f'xmlns="http://www.w3.org/2000/svg" role="img"><title>{title}</title>',
             f'<text x="{pad_l}" y="12" class="ht">{title}, {v.size} px</text>']
    for k, c in enumerate(counts):
        if c == 0:
            continue
        h = ph * math.log10(c + 1) / cmax
        parts.append(f'<rect x="{pad_l + k * bw:.1f}" y="{pad_t + ph - h:.1f}" width="{max(bw - 1, 1):.1f}" '
                     f'height="{h:.1f}"><title>{fmt(10 ** edges[k] if log_x else edges[k])} … '
                     f'{fmt(10 ** edges[k + 1] if log_x else edges[k + 1])}: {c} px</title></rect>')
    parts.append(f'<line x1="{pad_l}" y1="{pad_t + ph}" x2="{pad_l + pw}" y2="{pad_t + ph}" class="ax"/>')
    for f in (0.0, 0.5, 1.0):
        xv = lo + (hi - lo) * f
        lab = fmt(10 ** xv if log_x else xv, 3)
        anchor = "start" if f == 0 else "end" if f == 1 else "middle"
        parts.append(f'<text x="{pad_l + pw * f:.1f}" y="{height - 14}" text-anchor="{anchor}" class="tk">{lab}</text>')
    parts.append(f'<text x="{pad_l + pw / 2:.1f}" y="{height - 2}" text-anchor="middle" class="tk">'
                 f'{"log scale" if log_x else "linear"}{", " + esc(unit) if unit else ""}</text>')
    parts.append(f'<text x="2" y="{pad_t + 8}" class="tk">{counts.max()}</text>'
                 f'<text x="2" y="{pad_t + ph}" class="tk">1</text>')
    placed = []                     # (x of the label's left end, right end, row): labels never overlap
    for name, mv in sorted((markers or {}).items(), key=lambda kv: (kv[1] is None or not np.isfinite(kv[1]),
                                                                     kv[1] if kv[1] is not None else 0.0)):
        if mv is None or not np.isfinite(mv) or (log_x and mv <= 0):
            continue
        xv = math.log10(mv) if log_x else mv
        if not lo <= xv <= hi:
            continue
        px = pad_l + pw * (xv - lo) / (hi - lo)
        text_w = 6.0 * len(name) + 4                      # 10 px font: about 6 px a character
        right = px + 2 + text_w <= width                  # label right of the line, else left of it
        x0, x1 = (px + 2, px + 2 + text_w) if right else (px - 2 - text_w, px - 2)
        row = 0
        while any(r == row and x0 < b and a < x1 for a, b, r in placed):
            row += 1
        placed.append((x0, x1, row))
        parts.append(f'<line x1="{px:.1f}" y1="{pad_t}" x2="{px:.1f}" y2="{pad_t + ph}" class="mk"/>'
                     f'<text x="{px + 2 if right else px - 2:.1f}" y="{pad_t + 9 + 11 * row}" '
                     f'text-anchor="{"start" if right else "end"}" class="mkt">{esc(name)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def gradient_legend(hm, label=""):
    """HTML colour bar for a Heatmap: gradient, ticks, unit and scale."""
    ticks = "".join(f'<span style="left:{100 * f:.1f}%">{fmt(v, 2)}</span>' for f, v in hm.ticks(4))
    return (f'<div class="legend"><div class="bar" style="background:{hm.css_gradient()}"></div>'
            f'<div class="ticks">{ticks}</div><div class="lu">{esc(label)} · {esc(hm.unit) or "—"} · '
            f'{hm.scale} scale{" (values below the left end drawn at it)" if hm.scale == "log" else ""}'
            f' · <span class="sw" style="background:rgb(40,40,48)"></span> undefined</div></div>')


def swatch_legend(colours, counts=None):
    """HTML legend of categorical colours {name: (r, g, b)} with optional pixel counts; special-case
    flags (names of ``images.FLAG_MEANINGS``) also say what each means, and that flags describe rays."""
    from .images import FLAG_MEANINGS

    flags = bool(colours) and set(colours) <= set(FLAG_MEANINGS)
    items = []
    for name, (r, g, b) in colours.items():
        c = f" ({fmt(counts[name])})" if counts and name in counts else ""
        meaning = f": {esc(FLAG_MEANINGS[name])}" if flags else ""
        items.append(f'<span class="item"><span class="sw" style="background:rgb({r},{g},{b})"></span>'
                     f'<b>{esc(name)}</b>{c}{meaning}</span>' if flags else
                     f'<span class="item"><span class="sw" style="background:rgb({r},{g},{b})"></span>'
                     f'{esc(name)}{c}</span>')
    note = ('<span class="item note">flags describe the ray, hit or miss: a flagged pixel need not show the '
            'object; counts are pixels</span>' if flags else "")
    return f'<div class="swatches{" flags" if flags else ""}">{"".join(items)}{note}</div>'


def asset_text(name):
    """Text of a file shipped in harness/report/ (CSS, JS)."""
    return (resources.files("harness.report") / name).read_text(encoding="utf-8")


def script_hash(source):
    """The CSP source expression ``'sha256-…'`` that allows exactly this inline script text."""
    return "'sha256-" + base64.b64encode(hashlib.sha256(source.encode("utf-8")).digest()).decode("ascii") + "'"


def content_security_policy(script_sources=()):
    """The page's CSP: nothing from the network; scripts only the page's own inline scripts, by
    hash (no 'unsafe-inline': a name that slips past escaping still cannot run); styles inline
    (the report's colour swatches are style attributes); images from the report folder."""
    scripts = " ".join(script_hash(s) for s in script_sources) or "'none'"
    return (f"default-src 'none'; img-src 'self' file: data: blob:; style-src 'unsafe-inline'; "
            f"script-src {scripts}; connect-src data: blob:")


def json_for_script(obj):
    """JSON text safe inside a ``<script type="application/json">`` element: ``<``, ``>`` and
    ``&`` as ``\\u`` escapes, so no name (``</script>``, ``<!--<script>``) can end the element or
    switch the HTML parser into its double-escaped script state."""
    text = json.dumps(obj, separators=(",", ":"), default=str)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def page(title, body, nav=(), scripts=(), head_extra=""):
    """A complete self-contained HTML page: inline CSS and scripts, no external URLs.

    nav : [(href, text, is_current)] links shown at the top
    scripts : inline script sources appended at the end of the body
    """
    nav_html = " · ".join(
        f'<a href="{esc(h)}"{" class=cur" if cur else ""}>{esc(t)}</a>' for h, t, cur in nav)
    sources = [f"\n{src}\n" for src in scripts]
    for src in sources:
        if re.search(r"</script|<!--", src, re.IGNORECASE):
            raise ValueError("page: an inline script holds '</script' or '<!--' (escape it)")
    js = "".join(f"<script>{src}</script>" for src in sources)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<meta http-equiv=\"Content-Security-Policy\" content=\"{content_security_policy(sources)}\">"
            f"<title>{esc(title)}</title><style>\n{asset_text('style.css')}\n</style>{head_extra}</head>"
            f'<body><nav class="top">{nav_html}</nav><main>{body}</main>{js}</body></html>\n')
