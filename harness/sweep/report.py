"""The sweep's report: charts (PNG, for papers too), the headline, the table, CSV and JSON.

Written with the report builder (``harness.report``): one folder, completely or not at
all, opening from ``file://`` with no network.  Charts (matplotlib, Agg):

* ``pareto-<scene>.png`` -- time per frame against p99 position error, log-log, one
  series per engine and knob, the Pareto front drawn through the points no other point
  beats on both;
* ``texture-<scene>.png`` -- primary-ray time per ray against the texel count N^2 (the
  paper claims a constant time for a given texture resolution; the min-max method should
  grow like log N, the mesh's build like N^2), and memory against N^2;
* ``image-<scene>.png`` -- frame time against the pixel count.
"""

from __future__ import annotations

import csv
import io
import json
import math

from ..compare import jsonable
from .analysis import exponents, headline, pareto_front

COLUMNS = ("scene", "series", "engine", "knob", "value", "kind", "texture_size", "resolution", "time_s",
           "first_call_s", "rays_per_s", "primary_time_per_ray_s", "error_p50", "error_p99", "error_max",
           "error_texels_p99", "normal_deg_p50", "normal_deg_p99", "coverage_mismatch", "shadow_mismatch",
           "structure_bytes", "peak_bytes", "triangles", "steps_mean", "pixels_compared", "cached", "host")

_STYLE = {"minmax tolerance": ("tab:blue", "o"), "paper": ("tab:orange", "s"), "mesh k": ("tab:green", "^"),
          "mesh dicing rate": ("tab:olive", "v"), "mesh tolerance": ("tab:cyan", "D"), "bump": ("tab:red", "X"),
          "certified reference": ("black", "*"),
          "minmax texture": ("tab:blue", "o"), "paper texture": ("tab:orange", "s"),
          "mesh k=1 texture": ("tab:green", "^"), "minmax image": ("tab:blue", "o"),
          "mesh k=1 image": ("tab:green", "^"), "bump image": ("tab:red", "X")}


def _pos(x):
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def _png(fig):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _figure(width=7.0, height=4.6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width, height))
    return plt, fig, ax


def pareto_chart(rows, scene):
    """PNG bytes: time against p99 error (floor 1e-16 for exact points), Pareto front marked."""
    plt, fig, ax = _figure()
    pts = [r for r in rows if r["kind"] == "knob"]
    floor = 1e-16
    for series in dict.fromkeys(r["series"] for r in pts):
        rs = [r for r in pts if r["series"] == series and _pos(r["time_s"])]
        if not rs:
            continue
        colour, marker = _STYLE.get(series, ("tab:gray", "o"))
        # hollow markers: points of two series at the same place (the mesh's settings often reach the
        # same mesh) both stay visible
        ax.plot([max(r["error_p99"], floor) if math.isfinite(r["error_p99"]) else math.nan for r in rs],
                [r["time_s"] for r in rs], marker=marker, color=colour, linestyle="-" if len(rs) > 1 else "",
                label=series, markersize=8, markerfacecolor="none", markeredgewidth=1.6)
    front = [pts[i] for i in pareto_front(pts)]
    if front:
        ax.plot([max(r["error_p99"], floor) for r in front], [r["time_s"] for r in front], color="black",
                linestyle="--", linewidth=1.2, label="Pareto front", zorder=0)
        ax.scatter([max(r["error_p99"], floor) for r in front], [r["time_s"] for r in front], s=160,
                   facecolors="none", edgecolors="black", linewidths=1.2, zorder=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("p99 position error / scene size (vs the brute-force oracle)")
    ax.set_ylabel("time per frame, s (median)")
    ax.set_title(f"{scene}: speed against error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))    # beside the axes: it hides no point
    data = _png(fig)
    plt.close(fig)
    return data


def scaling_chart(rows, scene, kind):
    """PNG bytes: texture (kind "texture") or image ("image") scaling, two panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.4))
    pts = [r for r in rows if r["kind"] == kind]
    xlabel = "texels N^2" if kind == "texture" else "pixels"
    for series in dict.fromkeys(r["series"] for r in pts):
        rs = sorted((r for r in pts if r["series"] == series), key=lambda r: r["value"])
        colour, marker = _STYLE.get(series, ("tab:gray", "o"))
        xs = [float(r["value"]) ** 2 for r in rs]
        if kind == "texture":
            a1.plot(xs, [r["primary_time_per_ray_s"] * 1e6 for r in rs], marker=marker, color=colour, label=series)
            a2.plot(xs, [r["structure_bytes"] / 2**20 for r in rs], marker=marker, color=colour,
                    label=series + " (structure)")
            a2.plot(xs, [r["peak_bytes"] / 2**20 for r in rs], marker=marker, color=colour, linestyle=":",
                    label=series + " (peak)")
        else:
            a1.plot(xs, [r["time_s"] for r in rs], marker=marker, color=colour, label=series)
            a2.plot(xs, [r["rays_per_s"] / 1e6 for r in rs], marker=marker, color=colour, label=series)
    for ax in (a1, a2):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    if kind == "texture":
        a1.set_ylabel("primary-ray time per ray, µs")
        a2.set_ylabel("memory, MiB")
        fig.suptitle(f"{scene}: time per ray and memory against texture size")
    else:
        a1.set_ylabel("time per frame, s")
        a2.set_ylabel("rays cast per second, millions")
        fig.suptitle(f"{scene}: against image size")
    data = _png(fig)
    plt.close(fig)
    return data


def csv_text(rows):
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS + ("options",))
    for r in rows:
        w.writerow([json.dumps(r.get(c)) if isinstance(r.get(c), (list, dict)) else r.get(c) for c in COLUMNS]
                   + [json.dumps(r.get("options", {}), sort_keys=True)])
    return buf.getvalue()


CAPTIONS = {"knob": "time per frame against p99 error, every engine and knob; the line joins the Pareto front",
            "texture": "time and memory against the texture size", "image": "time against the image size"}


def mesh_note(rows):
    """What the mesh's times hold and which mesh settings the sweep tried (from the rows)."""
    tried = {}
    for r in rows:
        if r.get("engine") == "reference_mesh" and r.get("kind") == "knob":
            tried.setdefault(r["knob"], []).append(r["value"])
    from .analysis import KNOB_TEXT

    parts = [KNOB_TEXT.get(k, k + " {}").format(", ".join(f"{v:g}" for v in sorted(set(vs)))) for k, vs in tried.items()]
    return ("Mesh times are whole frames: tessellation and the BVH build included (a new mesh every frame), "
            "like IDM's pyramid. Mesh settings tried: " + ("; ".join(parts) if parts else "none") + ".")


def build(out, rows, info, command=None):
    """Write the sweep report folder; returns the index path."""
    from ..report import Page, Section, build_report, esc, table

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    files, sections, summary = {}, [], {"scenes": {}, "info": info}
    for scene in scenes:
        rs = [r for r in rows if r["scene"] == scene]
        slug = "".join(c if c.isalnum() or c in "-_." else "-" for c in str(scene).split("/")[-1])
        sentence, figures = headline([r for r in rs if r["kind"] == "knob"])
        tex = exponents(rs, "texture")
        img = exponents(rs, "image")
        summary["scenes"][scene] = {"headline": sentence, "headline_figures": figures,
                                    "texture_exponents": tex, "image_exponents": img}
        html = [f'<p class="headline"><b>{esc(sentence)}</b></p>', f"<p>{esc(mesh_note(rs))}</p>"]
        for kind, maker in (("knob", lambda: pareto_chart(rs, scene)),
                            ("texture", lambda: scaling_chart(rs, scene, "texture")),
                            ("image", lambda: scaling_chart(rs, scene, "image"))):
            if any(r["kind"] == kind for r in rs):
                name = {"knob": "pareto", "texture": "texture", "image": "image"}[kind]
                files[f"{name}-{slug}.png"] = maker()
                src = f"sweep/{name}-{slug}.png"
                html.append(f'<figure class="chart"><a href="{src}"><img src="{src}" alt="{esc(name)} chart of '
                            f'{esc(scene)}"></a><figcaption>{esc(CAPTIONS[kind])} (click for the full-size PNG)'
                            f"</figcaption></figure>")
        if tex:
            html.append("<h3>Growth exponents against the texel count N² (y ~ N^(2e))</h3>" + table(
                ["series", "time per ray", "time per frame", "structure bytes", "peak bytes"],
                [[s, e["primary_time_per_ray_s"], e["time_s"], e["structure_bytes"], e["peak_bytes"]]
                 for s, e in tex.items()]))
        knob = [r for r in rs if r["kind"] == "knob"]
        front = {id(knob[i]) for i in pareto_front(knob)}
        body = [[r["series"], r["value"], r["resolution"][0], r.get("texture_size") or "—", r["time_s"],
                 len(r.get("times_s") or []) or "—", r["first_call_s"], r["rays_per_s"] / 1e6, r["error_p99"], r["error_texels_p99"], r["normal_deg_p99"],
                 r["coverage_mismatch"] * 100, r["shadow_mismatch"] * 100, r["structure_bytes"] / 2**20,
                 r["peak_bytes"] / 2**20, "yes" if id(r) in front else "", "cache" if r["cached"] else "computed"]
                for r in rs]
        html.append("<h3>Every point</h3>" + table(
            ["series", "value", "px", "texture N", "time s", "frames timed", "first call s", "Mrays/s", "p99 err / size",
             "p99 err texels", "p99 normal °", "coverage %", "shadow %", "structure MiB", "peak MiB", "Pareto",
             "from"], body))
        sections.append(Section(f"{scene}", "".join(html), anchor=slug))
    files["points.csv"] = csv_text(rows)
    files["points.json"] = json.dumps(jsonable(rows), indent=1, default=str)
    files["summary.json"] = json.dumps(jsonable(summary), indent=1, default=str)
    intro = Section("How to read this", (
        "<p>Each point renders a whole frame with one engine at one setting; its time is the median of "
        "the timed frames (fewer once they have taken 10 s), compilation excluded (<i>first call</i>: a "
        "warm-up on a 16² copy with 8² texels). <i>Peak</i> is the most resident memory a timed frame "
        "added to its process (numpy, numba and Embree alike); <i>structure</i> the engine's own arrays. "
        "Errors are measured against the brute-force "
        "oracle on a seeded sample of pixels (position error relative to the scene size and in texels, "
        "normal angle, coverage and shadow mismatch). The reference mesh appears <i>raw</i> (its facets). "
        f"Points computed: {info['computed']}, from the cache: {info['cached']}; scheduler "
        f"{esc(info['scheduler'])}, {info['workers']} workers; code version {esc(info['version'])}. "
        "Data: <a href=\"sweep/points.csv\">points.csv</a>, <a href=\"sweep/points.json\">points.json</a>, "
        "<a href=\"sweep/summary.json\">summary.json</a>.</p>"))
    page = Page("sweep", "Speed against error", [intro] + sections, files=files,
                summary=" · ".join(summary["scenes"][s]["headline"] for s in scenes))
    return build_report(out, [], title="idm-harness sweep: " + ", ".join(map(str, scenes)), pages=[page],
                        index_sections=[Section("Headline", "".join(
                            f"<p><b>{esc(s)}</b>: {esc(summary['scenes'][s]['headline'])} "
                            f"{esc(mesh_note([r for r in rows if r['scene'] == s]))}</p>" for s in scenes))],
                        command=command)


__all__ = ["build", "csv_text", "mesh_note", "pareto_chart", "scaling_chart"]
