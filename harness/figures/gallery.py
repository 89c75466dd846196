"""The gallery: every selected panel rendered, its claims measured, written as one report.

``build_gallery(out, keys)`` writes ``out/`` with the report builder
(``harness.report.build_report``): ``index.html`` (the claims table and the list of
figures), ``figures.html`` (one panel per figure row), ``figures/<panel>/*.png``
(every picture, for use in papers, and ``<panel>.png``: the panel's first row, the
paper's pairing, in one picture), ``claims.json`` and ``figures.json``.
"""

from __future__ import annotations

import json
import math
import time

from ..compare import jsonable
from ..report import Page, Section, build_report, esc, fmt, table
from ..report.html import gradient_legend
from .claims import CLAIMS
from .common import PANEL_METRICS, pairing, png
from .panels import PANELS

VERDICT_CLASS = {"holds": "ok", "does not hold": "bad", "holds in part": "", "not measured": "muted"}


def figure_labels():
    """Every figure label ``--only`` accepts, in order."""
    return [f for p in PANELS for f in p.figures]


def select(only):
    """The panels standing for the figure labels ``only`` (None: all); ValueError on an unknown label."""
    if not only:
        return list(PANELS)
    known = figure_labels()
    picked = []
    for label in only:
        lab = str(label).lower().removeprefix("fig").removeprefix("ure").strip()
        match = [p for p in PANELS if lab in p.figures]
        if not match:
            raise ValueError(f"{label!r}: expected a figure of the paper ({', '.join(known)})")
        if match[0] not in picked:
            picked.append(match[0])
    return [p for p in PANELS if p in picked]


def _metric_table(rows):
    from .. import metrics as M

    heads = ["metric", "unit"] + [r["label"] for r in rows] + \
            [r["baseline_label"] for r in rows if r.get("baseline") is not None]
    body = []
    for name in PANEL_METRICS:
        label, unit, desc = M.metric_info(name)
        cells = [f'<span title="{esc(desc)}">{esc(label)}</span> <code>{esc(name)}</code>', M.shown_unit(name)]
        cells += [M.shown_value(name, r["comparison"].metrics.get(name, math.nan)) for r in rows]
        cells += [M.shown_value(name, r["baseline"].metrics.get(name, math.nan)) for r in rows
                  if r.get("baseline") is not None]
        body.append(cells)
    return table(heads, body, raw_cols=(0,))


def _reference_note(rows):
    """The reference's size and times, and why it limits a comparison (``reference_limits``), if it does."""
    from ..compare import reference_limits

    parts, warn = [], []
    for r in rows:
        st = r["reference"].stats
        m = r["comparison"].metrics
        parts.append(f"{esc(r['scene'])}: {fmt(st.get('triangles'))} triangles, subdivisions "
                     f"{esc(st.get('subdivisions'))}, rendered in {fmt(r['wall']['reference_mesh'])} s; IDM "
                     f"{fmt(r['wall'][r['engine']])} s; proven bound p99 {fmt(m.get('reference_bound_p99'))}, max "
                     f"{fmt(m.get('reference_bound_max'))} (world units)")
        why = reference_limits(m, r["scene_obj"].length_scale())
        if why:
            warn.append(f"<li>{esc(r['label'])}: {esc('; '.join(why))}</li>")
    html = ('<p class="muted">Reference: the displaced surface tessellated, ray-cast with Embree and refined '
            'to a proven per-pixel bound on its own hit error (<code>reference_mesh</code>, '
            'docs/reference-mesh.md); pixels it cannot prove are left out of every metric. '
            + "; ".join(parts) + ".</p>")
    if warn:
        html += f'<div class="warn"><b>The reference limits this comparison</b><ul>{"".join(warn)}</ul></div>'
    return html


def _panel_section(panel, result, claims):
    html = []
    caps = "".join(f"<li><b>{esc(lab)}.</b> {esc(cap)}</li>" for lab, cap in panel.captions)
    html.append(f'<ul class="captions">{caps}</ul>')
    html.append(f'<blockquote>{esc(panel.quote)} <span class="muted">— {esc(panel.section)}</span></blockquote>')
    scenes = ", ".join(f"<code>{esc(s)}</code> (<code>idm/scenes/{esc(s)}.toml</code>)" for s in panel.scenes)
    html.append(f'<p>Scene: {scenes}. The pairing in one picture: <a href="figures/{esc(panel.key)}/'
                f'{esc(panel.key)}.png">{esc(panel.key)}.png</a>.</p>')
    for title, images in result.rows:
        figs = []
        for im in images:
            src = f"figures/{panel.key}/{im.name}.png"
            bar = gradient_legend(im.legend, im.title) if im.legend is not None else ""
            figs.append(f'<figure><img src="{esc(src)}" alt="{esc(im.title)}" style="width:{im.width}px">{bar}'
                        f'<figcaption style="max-width:{max(im.width, 240)}px"><b>{esc(im.title)}</b>'
                        + (f"<br>{esc(im.caption)}" if im.caption else "")
                        + f' · <a href="{esc(src)}">PNG</a></figcaption></figure>')
        html.append(f"<h3>{esc(title)}</h3><div class=\"figs\">{''.join(figs)}</div>")
    if result.comparisons:
        html.append("<h3>Measured against the reference</h3>" + _metric_table(result.comparisons)
                    + _reference_note(result.comparisons))
    for note in result.notes:
        html.append(f'<p class="muted">{esc(note)}</p>')
    if claims:
        html.append("<h3>Claims measured on this figure</h3>" + claims_table(claims, link=False))
    return Section(title=" · ".join(lab for lab, _ in panel.captions) + " — " + panel.captions[0][1]
                   if len(panel.captions) == 1 else " · ".join(lab for lab, _ in panel.captions),
                   html="".join(html), anchor=panel.key)


def claims_table(claims, link=True):
    rows = []
    for c in claims:
        v = c["verdict"]
        cls = VERDICT_CLASS.get(v, "")
        fig = f'<a href="figures.html#{esc(c["panel"])}">{esc(c["panel"])}</a>' if link else esc(c["panel"])
        rows.append([f"{esc(c['quote'])} <span class=\"muted\">({esc(c['section'])})</span>", fig,
                     esc(c["measurement"]) + (f'<br><span class="muted">criterion: {esc(c["criterion"])}</span>'
                                              if c.get("criterion") else ""),
                     f'<b class="{cls}">{esc(v)}</b>'])
    return table(["the paper says", "figure", "our measurement", "verdict"], rows, raw_cols=(0, 1, 2, 3))


def run_panels(panels, ctx):
    """Render the panels and measure their claims: ([(panel, result)], [claim dict])."""
    done, claims = [], []
    chosen = {p.key for p in panels}
    for panel in panels:
        t0 = time.perf_counter()
        result = panel.make(ctx)
        result.data["seconds"] = time.perf_counter() - t0
        done.append((panel, result))
        if ctx.progress is not None:
            ctx.progress.advance()
        for claim in CLAIMS:
            if claim.panel != panel.key:
                continue
            t1 = time.perf_counter()
            out = claim.measure(ctx, result)
            claims.append({"key": claim.key, "quote": claim.quote, "section": claim.section, "panel": claim.panel,
                           "seconds": time.perf_counter() - t1, **out})
    for claim in CLAIMS:
        if claim.panel not in chosen:
            claims.append({"key": claim.key, "quote": claim.quote, "section": claim.section, "panel": claim.panel,
                           "measurement": f"not measured: its figure ({claim.panel}) was not selected",
                           "numbers": {}, "verdict": "not measured", "criterion": ""})
    order = [c.key for c in CLAIMS]
    claims.sort(key=lambda c: order.index(c["key"]))
    return done, claims


def build_gallery(out, panels, ctx, command=None):
    """Render ``panels`` and write the gallery at ``out``; returns (index path, claims)."""
    done, claims = run_panels(panels, ctx)
    files, sections, summary = {}, [], {}
    for panel, result in done:
        for _, images in result.rows:
            for im in images:
                files[f"{panel.key}/{im.name}.png"] = png(im.rgb)
        title, first = result.rows[0]
        files[f"{panel.key}/{panel.key}.png"] = png(pairing(first, title))
        mine = [c for c in claims if c["panel"] == panel.key]
        sections.append(_panel_section(panel, result, mine))
        summary[panel.key] = {
            "figures": list(panel.figures), "scenes": list(panel.scenes), "seconds": result.data["seconds"],
            "images": [f"figures/{panel.key}/{im.name}.png" for _, ims in result.rows for im in ims],
            "comparisons": [{"label": r["label"], "scene": r["scene"], "engine": r["engine"],
                             "metrics": {k: r["comparison"].metrics.get(k) for k in PANEL_METRICS},
                             "bump_metrics": ({k: r["baseline"].metrics.get(k) for k in PANEL_METRICS}
                                              if r.get("baseline") is not None else None),
                             "wall": r["wall"]} for r in result.comparisons]}
    page = Page(slug="figures", title="The paper's figures", sections=sections, files=files,
                summary=f"{len(done)} panels: " + ", ".join(p.key for p, _ in done))
    verdicts = {}
    for c in claims:
        verdicts[c["verdict"]] = verdicts.get(c["verdict"], 0) + 1
    intro = ("<p>Patterson, Hoggar &amp; Logie (1991), <i>Inverse Displacement Mapping</i>: each figure reproduced "
             "by this project's renderers from a built-in scene, and each claim measured. Figures: "
             + " · ".join(f'<a href="figures.html#{esc(p.key)}">{esc(", ".join(p.figures))}</a>' for p, _ in done)
             + "</p>")
    index_sections = [Section("Figures", intro, anchor="figures"),
                      Section("Claims", f"<p>{esc(', '.join(f'{n} {v}' for v, n in verdicts.items()))}. Timings "
                              "are medians measured side by side in one process (the machine may be shared): read "
                              "the ratios.</p>" + claims_table(claims), anchor="claims")]
    root = {"claims.json": json.dumps(jsonable({c["key"]: c for c in claims}), indent=1),
            "figures.json": json.dumps(jsonable(summary), indent=1)}
    index = build_report(out, [], title="idm-harness figures: the paper reproduced", pages=[page],
                         index_sections=index_sections, root_files=root, command=command,
                         meta={"command": "figures"})
    return index, claims
