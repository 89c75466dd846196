"""The HTML report: an index page, one page per scene, and extra pages.

Layout of a report folder ``DIR``::

    DIR/index.html            scenes table (thumbnails, key metrics, gate verdicts), links
    DIR/<scene>.html          one page per scene (see ``scene_page``)
    DIR/<scene>/              its images: previews (PNG + EXR), error maps (EXR, PNG,
                              annotated PNG with a colour bar), coverage, shadow and
                              flag maps, metrics.json
    DIR/<page>.html, DIR/<page>/   extra pages (``Page``), e.g. the special-cases page
    DIR/summary.json          every scene's metrics (and whatever root_files adds)
    DIR/.idm-harness-report   marker: this folder may be replaced by the next run

Every page is self-contained: CSS and JavaScript are inline, images are
relative ``<img src>`` files inside DIR, nothing refers to the network, and it
works from ``file://``.

Extension points for other commands (e.g. the special-cases page):

* ``Section`` (title + an HTML fragment): appended to a scene page via
  ``SceneResult.extra_sections``, or to the index via ``index_sections``;
* ``Page``: a whole extra page with its own files, via ``pages``.
"""

from __future__ import annotations

import json
import platform
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idm.shading import srgb_preview

from .. import metrics as M
from ..compare import jsonable, reference_limits
from ..roles import ROLE_TITLES as ENGINE_TITLES
from . import images as I
from .html import esc, fmt, gradient_legend, page, svg_histogram, swatch_legend, table
from .inspector import pack, script_tags
from .outdir import report_folder, slugify


@dataclass
class Section:
    """A titled block of trusted HTML (escape your own text with ``harness.report.esc``)."""

    title: str
    html: str
    anchor: str = ""


@dataclass
class Page:
    """An extra page: ``DIR/<slug>.html`` with ``files`` written under ``DIR/<slug>/``.

    files : {relative path: bytes | str | pathlib.Path (copied)}; refer to them from
        the sections as ``<slug>/<relative path>``.
    summary : one line shown next to the link on the index page
    scripts : extra inline JavaScript sources
    """

    slug: str
    title: str
    sections: list = field(default_factory=list)
    files: dict = field(default_factory=dict)
    summary: str = ""
    scripts: list = field(default_factory=list)


# Metrics shown in the key tables, in order (the gate may check others too).
KEY_METRICS = (
    "coverage_mismatch", "coverage_mismatch_interior", "coverage_mismatch_near_silhouette",
    "object_mismatch", "shadow_mismatch", "shadow_mismatch_interior", "shadow_mismatch_near_boundary",
    "position_error_max", "position_error_texels_p99", "position_error_texels_max", "depth_error_p99",
    "normal_angle_deg_median", "normal_angle_deg_p99", "shading_normal_angle_deg_p99",
    "blinn_vs_geometric_deg_p99", "uv_error_texels_p99", "height_error_p99", "image_error_p99",
    "image_psnr", "image_ssim", "image_flip_mean",
)
INDEX_METRICS = ("coverage_mismatch", "coverage_mismatch_interior", "position_error_texels_p99",
                 "normal_angle_deg_p99", "shadow_mismatch", "image_psnr", "image_ssim", "image_flip_mean")


# Stats keys of the engines' Frames: readable labels and units for the timings table.
_STAT_LABELS = {"steps_mean": "steps_mean (mean steps per primary ray, misses included)",
                "shadow_steps_mean": "shadow_steps_mean (mean steps per shadow ray)",
                "structure_bytes": "structure_bytes (the method's own data: the min-max pyramid)",
                "bytes": "bytes (mesh arrays)", "embree_bytes": "embree_bytes (Embree's BVH and buffers)"}
_STAT_UNITS = {"tolerance": "world", "shadow_offset": "world", "rays_per_s": "rays/s", "rays_cast": "rays",
               "primary_rays": "rays", "shadow_rays": "rays", "triangles": "triangles", "steps_mean": "steps",
               "shadow_steps_mean": "steps", "threads": "threads", "build_seconds": "s",
               "subdivisions": "steps per texel", "dicing_rate": "px"}


def _tolerance_text(result):
    """The IDM tolerance the render used, and where it came from."""
    p = result.params
    used = p.get("tolerance_used")
    if used is None:
        return "—" if p.get("tolerance") is None else f"{fmt(p['tolerance'])} world units (given)"
    if p.get("tolerance") is not None:
        return f"{fmt(used)} world units (given)"
    try:
        from idm.tolerances import TOLERANCE_REL

        rel = f"{TOLERANCE_REL:g} × scene size {fmt(result.scene.length_scale())}"
    except ImportError:
        rel = "the renderer's own"
    return f"{fmt(used)} world units (default: {rel})"


def _reference_text(result):
    """The reference mesh density the render used, where it came from, and whether hits are refined."""
    text = _reference_density_text(result)
    p = result.params
    return text + ("; facet hits (not refined)" if p.get("refine") is False
                   else "; hits refined on the exact surface")


def _reference_density_text(result):
    p = result.params
    if p.get("mesh_tolerance") is not None:
        ks = p.get("subdivisions_used")
        per = f", k per object {', '.join(str(k) for k in ks)}" if isinstance(ks, list) else ""
        return f"diced to a tolerance of {fmt(p['mesh_tolerance'])} world units (given){per}"
    if p.get("dicing_rate") is not None:
        ks = p.get("subdivisions_used")
        per = f", k per object {', '.join(str(k) for k in ks)}" if isinstance(ks, list) else ""
        return f"dicing rate {fmt(p['dicing_rate'])} px (given){per}"
    ks = p.get("subdivisions_used")
    if isinstance(ks, list) and len(set(ks)) == 1:
        ks = ks[0]
    k_text = ", ".join(str(k) for k in ks) if isinstance(ks, list) else ks
    if k_text is None:
        k_text = p.get("subdivisions", "—")
    src = "given" if p.get("subdivisions") is not None else "default"
    return f"k = {k_text} grid steps per texel ({src})"


def _index_head(name):
    return M.with_unit(M.metric_info(name)[0], M.shown_unit(name))


def _index_value(name, value):
    return M.shown_value(name, value)


def _flatten(d, prefix=""):
    out = {}
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _write_file(path, content):
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, Path):
        shutil.copyfile(content, path)
    else:
        path.write_text(str(content), encoding="utf-8")


def _pix(src, alt):
    return f'<div class="pix"><img src="{esc(src)}" alt="{esc(alt)}"><div class="mark"></div></div>'


def _figure(src, alt, caption, extra=""):
    return f"<figure>{_pix(src, alt)}{extra}<figcaption>{caption}</figcaption></figure>"


def _links(pairs):
    return '<div class="links">' + "".join(f'<a href="{esc(h)}">{esc(t)}</a>' for t, h in pairs) + "</div>"


def _px_link(x, y, text=None):
    return f'<a href="#" class="px" data-x="{x}" data-y="{y}">{esc(text or f"({x}, {y})")}</a>'


# --------------------------------------------------------------------------- scene page

def reference_fix_command(result):
    """The command that makes the reference judge this scene better (a denser bracketing mesh)."""
    from idm.scene import builtin_scenes

    k = result.params.get("subdivisions") or 2
    scene = result.scene
    name = scene.name if scene.name in builtin_scenes() else scene.source
    W, H = scene.camera.resolution
    return f"idm-harness run {name} --resolution {W}x{H} --subdivisions {2 * int(k)}"


def _reference_section(result, folder, slug):
    """The reference's own error on this page: its bound map, the pixels and shadows it could not
    prove, the share of pixels whose difference exceeds its bound, and a warning when it limits
    the comparison (with the command to fix it)."""
    cmp = result.comparison
    ref = result.frames["reference"]
    m = cmp.metrics
    unsure = np.asarray(ref.uncertain, bool)
    sh_unsure = np.asarray(ref.shadow_uncertain, bool).any(axis=-1)
    rgb = (0.35 * srgb_preview(ref.image)).astype(np.uint8)
    tangent = cmp.masks["reference_tangent"]
    rgb[sh_unsure & ~unsure] = I.UNCERTAIN_COLOURS["shadow unproven"]
    rgb[tangent] = I.UNCERTAIN_COLOURS["tangent (float64 cannot decide)"]
    rgb[unsure] = I.UNCERTAIN_COLOURS["hit unproven"]
    I.write_png(folder / "reference_uncertain.png", rgb)
    counts = {"hit unproven": int(unsure.sum()), "shadow unproven": int((sh_unsure & ~unsure).sum()),
              "tangent (float64 cannot decide)": int((tangent & ~unsure).sum())}
    cap = ("<b>pixels the reference could not prove, or proves tangent within float64</b> (left out of every "
           "metric; their shadows, of the shadow and image metrics)" + swatch_legend(I.UNCERTAIN_COLOURS, counts))
    rows = [[M.metric_info(f"{name}_attributable_share")[0], m.get(f"{name}_attributable_share", float("nan"))]
            for name in M.ATTRIBUTABLE]
    rows += [["reference bound p99 (world)", m.get("reference_bound_p99")],
             ["reference bound max (world)", m.get("reference_bound_max")],
             ["pixels unproven", m.get("reference_uncertain_pixels")],
             ["pixels tangent within float64", m.get("reference_tangent_pixels")],
             ["shadows unproven (pixel, light)", m.get("reference_uncertain_shadows")]]
    html = ['<h2 id="reference-error">The reference\'s own error</h2>']
    limits = reference_limits(m, result.scene.length_scale())
    if limits:
        html.append('<div class="warn"><b>The reference limits this comparison:</b> ' + esc("; ".join(limits))
                    + f'. To fix: <code>{esc(reference_fix_command(result))}</code></div>')
    html.append('<p class="muted">The reference refines every mesh hit on the exact surface and proves a bound '
                'on its own error per pixel (docs/reference-mesh.md); a difference larger than that bound is '
                'IDM\'s (attributable error).</p>')
    figs = [_figure(f"{slug}/reference_uncertain.png", "unproven reference pixels", cap)]
    if result.view3d is not None:
        result.view3d.write(folder / "view3d")
        vtp = _links([("reference.vtp (ParaView)", f"{slug}/view3d/reference.vtp")])
        figs.append(_figure(f"{slug}/view3d/view_error.png", "3D view: attributable error",
                            "<b>3D: the reference mesh coloured by IDM's attributable error</b> (texels, log scale; "
                            "grey: no pixel)" + vtp))
        figs.append(_figure(f"{slug}/view3d/view_bound.png", "3D view: reference bound",
                            "<b>3D: coloured by the reference's proven bound</b> (world units, log scale)" + vtp))
    html.append('<div class="figs">' + "".join(figs) + f"<div>{table(['', 'value'], rows)}</div></div>")
    return "".join(html)


def scene_page(result, root, nav, annotated=True):
    """Write the images of one scene under ``root/<slug>/`` and return the page's HTML.

    Sections: parameters; the three images side by side; IDM-vs-reference
    heatmaps of every error map (+ bump mapping's image error); coverage and
    shadow mismatch maps; the special-case overlay from ``flags`` with a per-flag
    error table; key metrics (IDM and bump mapping against the reference, gate
    thresholds); full summaries with the worst pixels; histograms; timings and
    mesh size; gate checks; extra sections.  A pixel inspector runs over every image.
    """
    slug = result.slug
    folder = root / slug
    folder.mkdir(parents=True, exist_ok=True)
    scene, cmp, bcmp = result.scene, result.comparison, result.bump_comparison
    frames = result.frames
    W, H = scene.camera.resolution
    body = []

    # ---- header
    checks = result.checks
    verdict = ""
    if checks:
        bad = [c for c in checks if not c.ok]
        verdict = (f' <span class="verdict fail">{len(bad)} breach{"es" * (len(bad) != 1)}</span>' if bad
                   else f' <span class="verdict pass">all {len(checks)} checks pass</span>')
    if result.reference_error:
        verdict += ' <span class="verdict fail">reference failed</span>'
    body.append(f"<h1>{esc(result.label)}{verdict}</h1>")
    if result.reference_error:
        body.append(f'<p class="bad" id="reference-error"><b>Error in the reference, not in IDM</b>: '
                    f'{esc(result.reference_error)}. The comparisons below measure the reference\'s failure.</p>')
    body.append(f'<p class="sub">{esc(scene.description)} — <code>{esc(scene.source)}</code></p>')
    p = result.params
    kv = [("resolution", f"{W} × {H}"), ("surfaces", ", ".join(p.get("surfaces", []))),
          ("reconstruction", ", ".join(p.get("interpolation", []))),
          ("IDM method", p.get("method")), ("IDM tolerance", _tolerance_text(result)),
          ("reference", _reference_text(result)),
          ("reference frame", "from the cache" if result.cached.get("reference") else "rendered now"),
          ("lights", len(scene.lights)), ("scene hash", scene.content_hash())]
    body.append('<table class="kv">' + "".join(f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>" for k, v in kv)
                + "</table>")

    main = []
    # ---- images
    figs = []
    for e in ("idm", "reference", "bump"):
        if e not in frames:
            continue
        rgb = srgb_preview(frames[e].image)
        I.write_png(folder / f"{e}.png", rgb)
        I.write_exr(folder / f"{e}.exr", frames[e].image)
        figs.append(_figure(f"{slug}/{e}.png", ENGINE_TITLES[e],
                            f"{esc(ENGINE_TITLES[e])} · {fmt(result.wall.get(e))} s"
                            + _links([("EXR (linear)", f"{slug}/{e}.exr")])))
    main.append('<h2 id="images">Images</h2><p class="muted">Hover any image to inspect a pixel in every '
                'engine; click to pin it.</p><div class="figs">' + "".join(figs) + "</div>")

    # ---- heatmaps
    figs, model_figs = [], []                # model_figs: shading-model differences, not errors of IDM
    maps_dir = folder / "maps"
    for name, values in cmp.maps.items():
        label, unit, desc = M.METRICS[name]
        hm = I.heatmap(values, unit=unit)
        I.write_png(maps_dir / f"{name}.png", hm.rgb)
        I.write_exr(maps_dir / f"{name}.exr", values)
        links = [("EXR", f"{slug}/maps/{name}.exr")]
        if annotated:
            I.write_legend_png(maps_dir / f"{name}.legend.png", hm, title=f"{result.label}: {label}")
            links.append(("PNG with colour bar", f"{slug}/maps/{name}.legend.png"))
        s = cmp.summaries[name]
        cap = (f"<b>{esc(label)}</b> — {esc(desc)}. mean {fmt(s['mean'])}, p99 {fmt(s['p99'])}, "
               f"max {fmt(s['max'])} {esc(unit)}"
               + _links(links))
        (model_figs if name in M.SHADING_MODEL_MAPS else figs).append(
            _figure(f"{slug}/maps/{name}.png", label, cap, gradient_legend(hm, label)))
    if bcmp is not None:
        hm = I.heatmap(bcmp.maps["image_error"], unit="sRGB")
        I.write_png(maps_dir / "bump_image_error.png", hm.rgb)
        I.write_exr(maps_dir / "bump_image_error.exr", bcmp.maps["image_error"])
        figs.append(_figure(f"{slug}/maps/bump_image_error.png", "bump image error",
                            "<b>bump mapping: image error</b> against the reference (what IDM is for): "
                            "max |difference| over RGB of the sRGB values, in sRGB units (0 to 1). "
                            f"p99 {fmt(bcmp.summaries['image_error']['p99'])}, "
                            f"max {fmt(bcmp.summaries['image_error']['max'])} sRGB"
                            + _links([("EXR", f"{slug}/maps/bump_image_error.exr")]),
                            gradient_legend(hm, "bump image error (sRGB)")))
    main.append('<h2 id="differences">Differences: IDM against the reference</h2>'
                '<div class="figs">' + "".join(figs) + "</div>")
    if model_figs:
        main.append('<h2 id="shading-model">Shading model (not an IDM error)</h2><p class="muted">How far the '
                    "Blinn normal IDM shades with (the paper's choice) lies from the displaced surface's true "
                    "geometric normal: a property of the shading model, the same for any exact "
                    'intersection.</p><div class="figs">' + "".join(model_figs) + "</div>")
    main.append(_reference_section(result, folder, slug))

    # ---- coverage and shadows
    m = cmp.masks
    cov_rgb = I.coverage_image(m["test_hit"], m["ref_hit"])
    I.write_png(folder / "coverage.png", cov_rgb)
    n_test_only = int((m["test_hit"] & ~m["ref_hit"]).sum())
    n_ref_only = int((~m["test_hit"] & m["ref_hit"]).sum())
    counts = {"both": int(m["both_hit"].sum()), "test only": n_test_only, "reference only": n_ref_only}
    cov_cap = (f"<b>coverage</b>: {fmt(cmp.metrics['coverage_mismatch_pixels'])} mismatched pixels "
               f"({fmt(100 * cmp.metrics['coverage_mismatch'])} % of the union), "
               f"{fmt(100 * cmp.metrics['coverage_mismatch_near_silhouette'])} % of them within 1 px of a "
               f"reference silhouette" + swatch_legend({k: I.COVERAGE_COLOURS[k] for k in counts}, counts))
    figs = [_figure(f"{slug}/coverage.png", "coverage mismatch", cov_cap)]
    for k in range(len(scene.lights)):
        sh = I.shadow_image(frames["idm"].shadow[..., k], frames["reference"].shadow[..., k], m["both_hit"])
        I.write_png(folder / f"shadow_{k}.png", sh)
        n = int(m["shadow_mismatch"][..., k].sum())
        near = int((m["shadow_mismatch"][..., k] & m["near_shadow_boundary"][..., k]).sum())
        light = scene.lights[k]
        figs.append(_figure(f"{slug}/shadow_{k}.png", f"shadow mismatch light {k}",
                            f"<b>shadows, light {k}</b> ({esc(light.kind)} {esc(np.round(light.vector, 3).tolist())}): "
                            f"{n} mismatched pixels, {near} within 1 px of a shadow boundary"
                            + swatch_legend(I.SHADOW_COLOURS)))
    main.append('<h2 id="coverage">Coverage and shadow mismatch</h2><div class="figs">' + "".join(figs) + "</div>")

    # ---- special cases
    ov, fcounts = I.flag_overlay(frames["idm"].flags, srgb_preview(frames["idm"].image))
    I.write_png(folder / "flags.png", ov)
    used = {k: v for k, v in I.FLAG_COLOURS.items() if k in fcounts}
    flag_cap = ("<b>special cases</b> met by IDM (its <code>flags</code>; a pixel with several shows the "
                "highest bit's colour)" + (swatch_legend(used, fcounts) if used else "<br>no flags set"))
    rows = [[r["flag"], r["pixels"], r["coverage_mismatch"], r["shadow_mismatch"],
             r["position_error_texels_mean"], r["position_error_texels_max"], r["normal_angle_deg_mean"],
             r["normal_angle_deg_max"], r["image_error_mean"]] for r in cmp.by_flag]
    ftable = table(["flag", "pixels", "coverage mismatch (pixels)", "shadow mismatch (pixels)",
                    "position error mean (texels)", "position error max (texels)", "normal angle mean (deg)",
                    "normal angle max (deg)", "image error mean (sRGB)"], rows)
    main.append('<h2 id="flags">Special cases</h2><div class="figs">'
                + _figure(f"{slug}/flags.png", "special-case flags", flag_cap)
                + f'<div><h3>Errors by flag</h3>{ftable}</div></div>')

    # ---- metric tables
    thresholds = {c.metric: c for c in checks}
    rows = []
    for name in KEY_METRICS + tuple(k for k in thresholds if k not in KEY_METRICS):
        label, unit, desc = M.metric_info(name)
        c = thresholds.get(name)
        pct = 100.0 if unit == "fraction" else 1.0          # fractions of pixels shown as % (as the CLI prints)
        thr = f"{'≥' if c.direction == 'min' else '≤'} {fmt(pct * c.threshold)}" if c else ""
        status = ("" if c is None else '<span class="ok">ok</span>' if c.ok else '<b class="bad">BREACH</b>')
        row = [f'<span title="{esc(desc)}">{esc(label)}</span> <code>{esc(name)}</code>',
               "%" if unit == "fraction" else unit, pct * cmp.metrics.get(name, float("nan")),
               pct * bcmp.metrics.get(name, float("nan")) if bcmp is not None else float("nan")]
        rows.append(row + ([thr, status] if checks else []))
    key_table = table(["metric", "unit", "IDM vs reference", "bump vs reference"]
                      + (["threshold", "gate"] if checks else []), rows, raw_cols=(0, 5))
    srows = []
    for name, s in cmp.summaries.items():
        label, unit, _ = M.METRICS[name]
        worst = " ".join(_px_link(x, y) for x, y, _ in s["worst"][:3])
        srows.append([label, unit, s["count"], s["mean"], s["median"], s["p95"], s["p99"], s["max"], worst])
    sum_table = table(["map", "unit", "pixels", "mean", "median", "p95", "p99", "max", "worst pixels"],
                      srows, raw_cols=(8,))
    main.append(f'<h2 id="metrics">Metrics</h2>{key_table}<h3>Per-pixel error summaries (IDM vs reference)</h3>'
                f'{sum_table}<p class="muted">Definitions: see <code>harness/metrics.py</code>. Over pixels hit in '
                f'both unless stated; texel units use the reference hit point; fractions of pixels are shown '
                f'as % (<code>metrics.json</code> and suite thresholds hold them as fractions).</p>')

    # ---- worst pixels
    blocks = []
    for name in ("position_error_texels", "normal_angle_deg", "uv_error_texels", "image_error"):
        s = cmp.summaries[name]
        label, unit, _ = M.METRICS[name]
        items = "".join(f"<tr><td>{_px_link(x, y)}</td><td class=num>{fmt(v)}</td></tr>" for x, y, v in s["worst"])
        blocks.append(f"<div><h3>{esc(M.with_unit(label, unit))}</h3><table><tr><th>pixel</th><th>value</th></tr>"
                      f"{items}</table></div>")
    main.append('<h2 id="worst">Worst pixels</h2><p class="muted">Click a pixel to pin it in the inspector.</p>'
                '<div class="figs">' + "".join(blocks) + "</div>")

    # ---- histograms
    hists = []
    for name, values in cmp.maps.items():
        label, unit, _ = M.METRICS[name]
        s = cmp.summaries[name]
        hists.append(svg_histogram(values, label, unit, markers={"p95": s["p95"], "p99": s["p99"]}))
    main.append('<h2 id="histograms">Histograms</h2><div class="hists">' + "".join(hists) + "</div>")

    # ---- timings and mesh
    blocks = []
    for e in sorted(frames, key=lambda k: ("idm", "reference", "bump").index(k) if k in ENGINE_TITLES else 9):
        f = frames[e]
        st = _flatten(f.stats)
        rows = [["wall time (measured by the harness)", result.wall.get(e), "s"]]
        if e == "reference":
            rows.append(["from cache", "yes" if result.cached.get("reference") else "no", ""])
        mem = result.memory.get(e) or {}
        if mem.get("peak_rss_bytes") is not None:
            rows.append(["memory added by this engine (peak RSS during its render − RSS before; the first "
                         "render in a process also loads its numba kernels)",
                         mem["extra_rss_bytes"], "bytes"])
            rows.append(["peak RSS of the process during this engine's render", mem["peak_rss_bytes"], "bytes"])
        else:
            rows.append(["memory of this engine", "not measured" + (" (frame from the cache)" if
                                                                     result.cached.get(e) else ""), ""])
        for k, v in st.items():
            if k == "peak_rss_bytes":
                continue        # the process's high-water mark so far, not this engine's: shown above
            if v is None or (e == "bump" and k in ("tolerance", "engine")):
                continue        # a knob not given (dicing_rate None), or IDM's, which bump mapping does not use
            unit = _STAT_UNITS.get(k) or ("s" if k.startswith(("timings.", "time")) else
                                          "bytes" if "bytes" in k else "")
            val = v if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) else str(v)
            rows.append([_STAT_LABELS.get(k, k), val, unit])
        if np.any(f.hit) and e != "bump":
            rows.append(["steps per hit pixel (mean over the pixels hit; steps_mean is over every primary "
                         "ray, misses included, which cost few steps)", float(np.mean(f.steps[f.hit])), "steps"])
        blocks.append(f"<div><h3>{esc(ENGINE_TITLES.get(e, e))}</h3>{table(['', 'value', 'unit'], rows)}</div>")
    main.append('<h2 id="timings">Timings and mesh size</h2><div class="figs">' + "".join(blocks) + "</div>")

    # ---- gate checks
    if checks:
        rows = [[c.metric, c.value, f"{'≥' if c.direction == 'min' else '≤'} {fmt(c.threshold)}",
                 c.note, '<span class="ok">ok</span>' if c.ok else '<b class="bad">BREACH</b>'] for c in checks]
        main.append('<h2 id="gate">Gate checks</h2>' + table(["metric", "value", "threshold", "note", ""], rows,
                                                              raw_cols=(4,)))
    for sec in result.extra_sections:
        anchor = f' id="{esc(sec.anchor)}"' if sec.anchor else ""
        main.append(f"<h2{anchor}>{esc(sec.title)}</h2>{sec.html}")

    # ---- metrics.json and the inspector
    (folder / "metrics.json").write_text(json.dumps(_scene_json(result), indent=1), encoding="utf-8")
    maps_meta = [(n, M.METRICS[n][0], M.METRICS[n][1]) for n in cmp.maps]
    manifest, blob = pack(result, maps_meta)
    inspector = ('<aside class="inspector" id="inspector"><div class="ins-head">Pixel <b class="ins-xy">—</b>'
                 '<span class="ins-state">loading pixel data…</span></div><div class="ins-body">'
                 '<p class="muted">Hover an image.</p></div></aside>')
    body.append(f'<div class="layout"><div>{"".join(main)}</div>{inspector}</div>')
    body.append(script_tags(manifest, blob))
    from .html import asset_text

    return page(f"{result.label} — idm-harness", "".join(body), nav=nav, scripts=[asset_text("inspector.js")])


def _scene_json(result):
    return {"label": result.label, "scene": result.scene.name, "source": result.scene.source,
            "hash": result.scene.content_hash(), "params": result.params, "wall_s": result.wall,
            "cached": result.cached, "memory": result.memory, "reference_error": result.reference_error,
            "idm_vs_reference": result.comparison.to_dict(),
            "bump_vs_reference": result.bump_comparison.to_dict() if result.bump_comparison else None,
            "stats": {e: jsonable(_flatten(f.stats)) for e, f in result.frames.items()},
            "checks": [c.to_dict() for c in result.checks]}


# --------------------------------------------------------------------------- index

def index_page(results, title, nav, pages=(), sections=(), gate=None, command=None, files=()):
    body = [f"<h1>{esc(title)}</h1>"]
    info = [("generated", time.strftime("%Y-%m-%d %H:%M:%S")), ("command", command or "—"),
            ("python", platform.python_version()), ("numpy", np.__version__), ("host", platform.node())]
    try:
        import idm

        info.insert(2, ("idm", getattr(idm, "__version__", "?")))
    except ImportError:
        pass
    if gate:
        n_bad = len(gate["breaches"])
        v = (f'<span class="verdict fail">{n_bad} breach{"es" * (n_bad != 1)}</span>' if n_bad
             else '<span class="verdict pass">pass</span>')
        if gate.get("calibrate"):            # measured, not judged: the exit status is 0 whatever the checks
            body.append(f'<p>Gate <b>{esc(gate["suite"])}</b>: calibration (measured, not judged; exit 0) — '
                        f'against the suite\'s current thresholds {v}, {gate["n_checks"]} checks over '
                        f'{len(results)} scenes, {esc(gate.get("wall", ""))}; suggested thresholds in '
                        f'<a href="#calibration">Calibration</a></p>')
        else:
            body.append(f'<p>Gate <b>{esc(gate["suite"])}</b>: {v} — {gate["n_checks"]} checks over '
                        f'{len(results)} scenes, {esc(gate.get("wall", ""))}</p>')
    body.append('<table class="kv">' + "".join(f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>" for k, v in info)
                + "</table>")
    rows = []
    with_gate = bool(gate) or any(r.checks for r in results)
    with_status = with_gate or any(r.reference_error for r in results)
    for r in results:
        thumb = f'<img class="thumb" src="{esc(r.slug)}/idm.png" alt="{esc(r.label)}">'
        link = f'<a href="{esc(r.slug)}.html">{esc(r.label)}</a>'
        row = [thumb, link, ", ".join(r.params.get("surfaces", [])), ", ".join(r.params.get("interpolation", [])),
               r.params.get("method"), f"{r.scene.camera.resolution[0]}×{r.scene.camera.resolution[1]}"]
        row += [_index_value(m, r.comparison.metrics.get(m)) for m in INDEX_METRICS]
        row += [r.wall.get("idm"),
                f"{fmt(r.wall.get('reference'))} (cache)" if r.cached.get("reference") else r.wall.get("reference")]
        if with_status:
            status = '<b class="bad">reference failed</b> ' if r.reference_error else ""
            if r.checks:
                status += (f'<span class="verdict fail">{len(r.breaches)} breach{"es" * (len(r.breaches) != 1)}</span>'
                           if r.breaches else '<span class="verdict pass">pass</span>')
            row.append(status or "—")
        rows.append(row)
    heads = ["", "scene", "surfaces", "reconstruction", "method", "pixels"] + \
            [_index_head(m) for m in INDEX_METRICS] + ["IDM (s)", "reference (s)"] + (["gate"] if with_status else [])
    if results:                                     # a report of extra pages only (figures) has no scenes
        body.append('<h2 id="scenes">Scenes</h2>' + table(heads, rows, raw_cols=(0, 1, len(heads) - 1)
                                                          if with_status else (0, 1)))
    if results and not with_gate:
        body.append('<p class="muted">No thresholds were judged (<code>idm-harness run</code>); '
                    '<code>idm-harness gate</code> adds a verdict per scene.</p>')
    limited = [(r, reference_limits(r.comparison.metrics, r.scene.length_scale())) for r in results]
    limited = [(r, why) for r, why in limited if why]
    if limited:
        items = "".join(f'<li><a href="{esc(r.slug)}.html">{esc(r.label)}</a>: {esc("; ".join(why))}. To fix: '
                        f'<code>{esc(reference_fix_command(r))}</code></li>' for r, why in limited)
        body.append(f'<div class="warn" id="reference-limits"><b>The reference limits {len(limited)} '
                    f'comparison{"s" * (len(limited) != 1)}</b><ul>{items}</ul></div>')
    if gate and gate["breaches"]:
        rows = [[c.scene, c.metric, c.value, f"{'≥' if c.direction == 'min' else '≤'} {fmt(c.threshold)}", c.note]
                for c in gate["breaches"]]
        body.append('<h2 id="breaches">Breaches</h2>' + table(["scene", "metric", "value", "threshold", "note"], rows))
    if pages:
        items = "".join(f'<li><a href="{esc(pg.slug)}.html">{esc(pg.title)}</a> {esc(pg.summary)}</li>' for pg in pages)
        body.append(f'<h2 id="pages">More pages</h2><ul>{items}</ul>')
    for sec in sections:
        anchor = f' id="{esc(sec.anchor)}"' if sec.anchor else ""
        body.append(f"<h2{anchor}>{esc(sec.title)}</h2>{sec.html}")
    if files:
        body.append('<h2 id="files">Files</h2><p>' + " · ".join(f'<a href="{esc(f)}">{esc(f)}</a>' for f in files)
                    + "</p>")
    return page(title, "".join(body), nav=nav)


# --------------------------------------------------------------------------- whole report

def build_report(out, results, *, title="idm-harness report", pages=(), index_sections=(), root_files=None,
                 gate=None, command=None, progress=None, annotated=True, meta=None):
    """Write a complete report folder at ``out`` (atomically; see ``outdir``).

    Parameters
    ----------
    out : report folder (created, or replaced if it is a previous report)
    results : [runner.SceneResult], one page each
    pages : [Page] extra pages (linked from every page's navigation)
    index_sections : [Section] appended to the index page
    root_files : {name: bytes | str} written at the top of the folder (junit.xml ...)
    gate : {"suite", "breaches": [Check], "n_checks", "wall"} for the index verdict
    command : the command line, shown on the index page
    progress : harness.progress.Progress or None
    annotated : also write the error maps as PNGs with a colour bar (slower)

    Returns
    -------
    Path of ``out/index.html``
    """
    out = Path(out)
    pages = list(pages)
    labels = [r.label for r in results]
    for i, r in enumerate(results):                 # two scenes with one name get distinct pages
        if [slugify(x) for x in labels].count(slugify(labels[i])) > 1:
            r.label = f"{labels[i]}-{i + 1}"
    slugs = [r.slug for r in results]
    reserved = {"index", "summary", "junit"} | set(slugs)
    for pg in pages:
        if pg.slug in reserved:
            raise ValueError(f"extra page slug {pg.slug!r} collides with another page")

    def nav(current):
        items = [("index.html", "index", current == "index")]
        items += [(f"{s}.html", r.label, current == s) for r, s in zip(results, slugs)]
        items += [(f"{pg.slug}.html", pg.title, current == pg.slug) for pg in pages]
        return items

    with report_folder(out, meta={"command": command, **(meta or {})}) as tmp:
        for r, s in zip(results, slugs):
            if progress is not None:
                progress.step(f"{r.label}: writing the report page")
            (tmp / f"{s}.html").write_text(scene_page(r, tmp, nav(s), annotated=annotated), encoding="utf-8")
        for pg in pages:
            for rel, content in pg.files.items():
                _write_file(tmp / pg.slug / rel, content)
            body = f"<h1>{esc(pg.title)}</h1>" + "".join(
                f'<h2{f" id={esc(sec.anchor)!r}" if sec.anchor else ""}>{esc(sec.title)}</h2>{sec.html}'
                for sec in pg.sections)
            (tmp / f"{pg.slug}.html").write_text(page(pg.title, body, nav=nav(pg.slug), scripts=pg.scripts),
                                                 encoding="utf-8")
        summary = {"title": title, "command": command,
                   "scenes": {s: _scene_json(r) for r, s in zip(results, slugs)}}
        files = dict(root_files or {})
        files.setdefault("summary.json", json.dumps(summary, indent=1))
        for name, content in files.items():
            _write_file(tmp / name, content)
        (tmp / "index.html").write_text(index_page(results, title, nav("index"), pages, index_sections, gate,
                                                   command, files=sorted(files)), encoding="utf-8")
    return out / "index.html"
