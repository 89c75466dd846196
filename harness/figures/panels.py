"""The gallery's panels, one per row of the paper's figures (``PANELS``).

Each panel renders its built-in scene(s) with the engines the paper's pairing needs
(IDM, the reference mesh, bump mapping), builds the pictures, compares IDM (and bump
mapping) against the reference, and leaves in ``Result.data`` what the claims
(``harness.figures.claims``) measure on it.
"""

from __future__ import annotations

import numpy as np

from idm.shading import srgb_preview

from ..report.images import coverage_image, shadow_image
from . import normals as NM
from .common import (Image, Panel, Result, crop, figure_rgb, heat, new_figure, outline, preview, project,
                     side_by_side, surface_plot)

IDM = "minmax"


def _error_images(prefix, row, scene_label):
    """Image-error heatmaps of IDM (and the baseline) against the reference, on one scale."""
    cmp, base = row["comparison"], row.get("baseline")
    vmax = max(float(np.nanmax(cmp.maps["image_error"])),
               float(np.nanmax(base.maps["image_error"])) if base is not None else 0.0) or 1.0
    rgb, hm = heat(cmp.maps["image_error"], "sRGB", vmax=vmax, scale="linear")
    out = [Image(f"{prefix}-idm-error", rgb, "IDM − reference",
                 f"{scene_label}: max |sRGB difference| per pixel, linear scale 0 … {vmax:.3g}", legend=hm)]
    if base is not None:
        rgb, hm = heat(base.maps["image_error"], "sRGB", vmax=vmax, scale="linear")
        out.append(Image(f"{prefix}-bump-error", rgb, "bump mapping − reference",
                         f"same scale as the IDM difference (0 … {vmax:.3g})", legend=hm))
    return out


# --------------------------------------------------------------------------- Figures 1, 2

def _crop_centres(scene):
    """Image positions of the visible pole, the centre of the disc and the right silhouette."""
    obj = scene.objects[0]
    cam = scene.camera
    c = obj.transform.to_world(np.zeros((1, 3)))[0]
    R = obj.surface.radius
    pole = obj.transform.to_world(np.array([[0.0, 0.0, R]]))[0]
    toward = (cam.eye - c) / np.linalg.norm(cam.eye - c)
    centre = c + R * toward
    limb = c + R * cam.right
    return {"pole": project(cam, pole)[0], "centre": project(cam, centre)[0], "silhouette": project(cam, limb)[0]}


def make_fig1_2(ctx):
    name = "fig1-spikes"
    scene = ctx.scene(name)
    row = ctx.compare(name, IDM, "IDM (Figure 2) vs reference", baseline_label="bump mapping (Figure 1) vs reference")
    idm_f, bump_f, ref_f = ctx.frame(name, IDM), ctx.frame(name, "bump"), ctx.frame(name, "reference_mesh")
    imgs = {"bump": preview(bump_f), "idm": preview(idm_f), "ref": preview(ref_f)}
    W, H = scene.camera.resolution
    size = max(16, W // 6)
    crops, boxes = [], {}
    for region, (cx, cy) in _crop_centres(scene).items():
        parts = []
        for key in ("bump", "idm", "ref"):
            c, box = crop(imgs[key], cx, cy, size)
            parts.append(c)
        boxes[region] = box
        crops.append(Image(f"fig01-02-crop-{region}", side_by_side(parts), f"{region}: bump | IDM | reference",
                           f"{size} × {size} px around the {region} at ({box[0]}, {box[1]}), enlarged 3×",
                           width=432))
    marked = imgs["idm"]
    for box in boxes.values():
        marked = outline(marked, box)
    cov = coverage_image(bump_f.hit, ref_f.hit)
    rows = [
        ("The paper's pairing: Figure 1 (bump mapping) and Figure 2 (inverse displacement mapping)", [
            Image("fig01-bump", imgs["bump"], "Figure 1 (ours): bump-mapped sphere",
                  "Blinn bump mapping of the tiled spike map on the undisplaced sphere"),
            Image("fig02-idm", imgs["idm"], "Figure 2 (ours): displacement-mapped sphere",
                  "IDM (minmax) of the same scene: the spikes break the silhouette"),
            Image("fig01-02-reference", imgs["ref"], "reference mesh", "Embree on the displaced mesh"),
        ]),
        ("Differences", _error_images("fig01-02", row, name) + [
            Image("fig01-02-bump-coverage", cov, "coverage: bump mapping against the reference",
                  "grey both, red bump only, blue reference only (the spikes outside the undisplaced disc)"),
            Image("fig01-02-crop-boxes", marked, "where the crops are", "IDM image with the three crop boxes"),
        ]),
        ("Where the paper says they differ: pole, centre and silhouette", crops),
    ]
    return Result(rows=rows, comparisons=[row], data={"scene": name, "bump": bump_f, "reference": ref_f,
                                                       "idm": idm_f})


# --------------------------------------------------------------------------- Figures 3a, 3b, 6b

def _tile_entries_image(samples):
    fig = new_figure(4.2, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    H, W = samples.shape
    ax.imshow(samples, origin="lower", cmap="Greys", vmin=0, vmax=max(float(samples.max()), 1e-300),
              extent=(0, W, 0, H))
    for i in range(H):
        for j in range(W):
            val = samples[i, j]
            ax.text(j + 0.5, i + 0.5, f"{val:g}", ha="center", va="center", fontsize=8,
                    color="white" if val > 0.5 * samples.max() else "black")
    ax.set_xticks(range(W + 1))
    ax.set_yticks(range(H + 1))
    ax.grid(True, color="#888", lw=0.5)
    ax.set_xlabel("column (u)")
    ax.set_ylabel("row (v)")
    ax.set_title(f"tile entries ({W} × {H})", fontsize=10)
    fig.tight_layout()
    return figure_rgb(fig)


def make_fig3(ctx):
    name = "fig3-spike-tile"
    scene = ctx.scene(name)
    obj = scene.objects[0]
    row = ctx.compare(name, IDM, "IDM (Figure 3b) vs reference", baseline=None)
    idm_f, ref_f = ctx.frame(name, IDM), ctx.frame(name, "reference_mesh")
    ctx.step("fig3: the tile as a surface (pyvista)")
    size = obj.surface.size
    tile = surface_plot(obj.texture.heights, (float(size[0]), float(size[1])), "perspective",
                        title="spike tile, bilinear surface", window=(640, 480))
    rows = [
        ("Figures 3a, 3b and 6b", [
            Image("fig03a-tile-entries", _tile_entries_image(obj.texture.samples), "Figure 3a (ours): tile entries",
                  "the 8 × 8 samples of the single-valued spike: one entry 1, the rest 0", width=380),
            Image("fig03b-idm", preview(idm_f), "Figure 3b (ours): shaded image of the spike tile",
                  f"IDM (minmax) of the tile on a {size[0]:g} × {size[1]:g} square, heights × "
                  f"{obj.texture.scale:g}"),
            Image("fig03b-reference", preview(ref_f), "reference mesh", "the same tile, Embree on the mesh"),
            Image("fig06b-tile-surface", tile, "Figure 6b (ours): tile for spike",
                  "the tile's bilinear height surface, smooth-shaded (pyvista, off-screen)", width=384),
        ]),
        ("Differences", _error_images("fig03b", row, name)),
    ]
    return Result(rows=rows, comparisons=[row])


# --------------------------------------------------------------------------- Figure 6a

def make_fig6a(ctx):
    name = "fig6-spikes"
    row = ctx.compare(name, IDM, "IDM minmax (Figure 6a) vs reference", baseline_label="bump mapping vs reference")
    prow = ctx.compare(name, "paper", "the paper's method vs reference", baseline=None)
    idm_f, ref_f, pap_f = ctx.frame(name, IDM), ctx.frame(name, "reference_mesh"), ctx.frame(name, "paper")
    both = row["comparison"].masks["both_hit"]
    sh = shadow_image(idm_f.shadow[..., 0], ref_f.shadow[..., 0], both)
    shp = shadow_image(pap_f.shadow[..., 0], ref_f.shadow[..., 0], prow["comparison"].masks["both_hit"])
    rows = [
        ("Figure 6a: displacement map with shadows", [
            Image("fig06a-idm", preview(idm_f), "Figure 6a (ours): IDM (minmax) with shadows",
                  "shadow rays are traced through the displaced surface (one point light)"),
            Image("fig06a-reference", preview(ref_f), "reference mesh", "shadows from Embree on the mesh"),
            Image("fig06a-paper", preview(pap_f), "the paper's method", "the 1991 search, same scene"),
        ]),
        ("Shadow mismatch and differences", [
            Image("fig06a-shadow-mismatch", sh, "shadow mismatch: IDM against the reference",
                  "grey lit in both, dark shadow in both, red shadow in IDM only, blue in the reference only"),
            Image("fig06a-paper-shadow-mismatch", shp, "shadow mismatch: the paper's method", "same colours"),
        ] + _error_images("fig06a", row, name)),
    ]
    return Result(rows=rows, comparisons=[row, prow])


# --------------------------------------------------------------------------- Figures 9-12

# Rays in the local frame of the fig9-trace sphere (unit radius, shell [1, 1.2]) chosen
# for the four cases of Figure 10: (label, origin, direction)
TRACE_RAYS = (
    ("i", "the ray passes through the axis of the sphere", (2.0, 0.0, 1.08), (-1.0, 0.0, 0.0)),
    ("ii", "the unexceptional case", (-0.274, -3.0, -0.204), (1.073, 3.0, -0.097)),
    ("iii", "the ray passes near the pole", (1.5, 0.1, 2.5), (-1.0, 0.0, -1.0)),
    ("iv", "the ray crosses the equator", (1.05, -3.0, 1.0), (0.0, 3.0, -1.2)),
)
# Figure 9: an inclined ray grazing the shell (the line passes 1.1 from the centre)
FIG9_RAY = ((1.1, -2.0, 2.0), (0.0, 2.0, -2.0))


def _trace(obj, o, d, method):
    from ..tracing import trace_object

    o_w = obj.transform.to_world(np.asarray(o, dtype=np.float64)[None, :])[0]
    d_w = obj.transform.vector_to_world(np.asarray(d, dtype=np.float64)[None, :])[0]
    d_w = d_w / np.linalg.norm(d_w)
    return trace_object(obj, 0, o_w, d_w, method, 20000)


def make_fig9_12(ctx):
    from idm.hits import flag_names

    from ..report.trace_plot import LEGEND, profile, texture_space

    name = "fig9-trace"
    scene = ctx.scene(name)
    obj = scene.objects[0]
    row = ctx.compare(name, IDM, "IDM vs reference (the traced scene)", baseline=None)
    ctx.step("fig9-12: tracing the four rays (paper's method, minmax)")
    traces = {label: _trace(obj, o, d, "paper") for label, _, o, d in TRACE_RAYS}
    mm = _trace(obj, TRACE_RAYS[1][2], TRACE_RAYS[1][3], "minmax")
    what = {label: text for label, text, _, _ in TRACE_RAYS}

    def flags_text(entry):
        return ", ".join(flag_names(entry["flags"])) or "no flag"

    def result_text(entry):
        return (f"hit at t = {entry['t']:.6g}" if np.isfinite(entry["t"]) else "miss") + f"; {entry['steps']} steps"

    entry, ol, dl = traces["ii"]
    g9, o9, d9 = _trace(obj, *FIG9_RAY, "paper")
    fig = new_figure(6.4, 5.2)
    texture_space(fig.add_subplot(1, 1, 1), g9, obj, o9, d9, colorbar=fig, whole_line=True,
                  title="a ray's projection into texture space (dotted: the whole line; solid: in the shell)")
    fig.tight_layout()
    fig9 = figure_rgb(fig)

    fig = new_figure(16, 4.6)
    for k, (label, _, _, _) in enumerate(TRACE_RAYS):
        e, o2, d2 = traces[label]
        texture_space(fig.add_subplot(1, 4, k + 1), e, obj, o2, d2, zoom=True,
                      title=f"{label}: {what[label]}\n({flags_text(e)})")
    fig.text(0.5, 0.01, LEGEND, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig10 = figure_rgb(fig)

    fig = new_figure(6.4, 4.6)
    profile(fig.add_subplot(1, 1, 1), entry, obj, ol, dl,
            title="case ii: ray height against the bounds T_max, T_min (dashed) and the M surfaces")
    fig.tight_layout()
    fig11 = figure_rgb(fig)

    fig = new_figure(12, 5.0)
    texture_space(fig.add_subplot(1, 2, 1), entry, obj, ol, dl, zoom=True,
                  title="the paper's method: rectangles searched between H, M, D")
    e2, o3, d3 = mm
    texture_space(fig.add_subplot(1, 2, 2), e2, obj, o3, d3, zoom=True,
                  title="minmax (beyond the paper): pyramid nodes and cells searched")
    fig.text(0.5, 0.01, LEGEND, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig12 = figure_rgb(fig)

    rows = [("Figures 9 to 12, drawn from the paper method's own event recording (idm.search.paper.trace_ray)", [
        Image("fig09-projection", fig9, "Figure 9 (ours): a typical projection of a ray into texture space",
              f"the ray from {FIG9_RAY[0]} along {FIG9_RAY[1]} (local frame) over the 64 × 32 height map: "
              f"{result_text(g9)} ({flags_text(g9)})", width=480),
        Image("fig11-bounding-volumes", fig11, "Figure 11 (ours): ray intersections with bounding volumes",
              "h(t) of case ii against T along its trajectory; the M surfaces as thin lines", width=480),
        Image("fig10-cases", fig10, "Figure 10 (ours): projections of the ray onto the plane u, v, cases i–iv",
              " · ".join(f"{lb}: {result_text(traces[lb][0])}" for lb, _, _, _ in TRACE_RAYS), width=1100),
        Image("fig12-search-fields", fig12, "Figure 12 (ours): texture fields for bounding-volume calculations",
              f"case ii searched by the paper's method (left, {entry['steps']} steps) and by minmax (right, "
              f"{e2['steps']} steps)", width=1000),
    ])]
    cases = {lb: {"flags": flag_names(traces[lb][0]["flags"]), "hit": bool(np.isfinite(traces[lb][0]["t"])),
                  "steps": traces[lb][0]["steps"], "events": len(traces[lb][0]["events"])} for lb in traces}
    notes = ["The rays (local frame of the sphere): " + "; ".join(
        f"{lb}: origin {tuple(o)}, direction {tuple(d)} — {', '.join(cases[lb]['flags']) or 'no flag'}"
        for lb, _, o, d in TRACE_RAYS) + "."]
    return Result(rows=rows, comparisons=[row], notes=notes, data={"cases": cases})


# --------------------------------------------------------------------------- Figures 13, 14

def flat_cells(shape):
    """(H + 1, W) bool per reconstruction cell (rows -1 .. H-1 below/above the sample rows as
    in ``cell_bounds``): True where every sample a bicubic (4 x 4) reconstruction of the cell
    reads lies on one cube face, i.e. the cell is inside a flat face for every reconstruction."""
    H, W = shape
    u = (np.arange(W) + 0.5) / W
    v = (np.arange(H) + 0.5) / H
    U, V = np.meshgrid(u, v)
    k, sign, _ = NM.cube_face(U, V)
    lab = (2 * k + (sign > 0)).astype(np.int64)
    rows = np.clip(np.arange(-2, H + 2), 0, H - 1)
    P = lab[rows][:, np.arange(-1, W + 3) % W]                        # sample rows -2 .. H+1, cols -1 .. W+2
    lo = hi = None
    for a in range(4):
        for b in range(4):
            # cell (i, j) lies between sample rows i-1, i and columns j, j+1: rows i-2..i+1, cols j-1..j+2
            win = P[a:a + H + 1, b:b + W]
            lo = win if lo is None else np.minimum(lo, win)
            hi = win if hi is None else np.maximum(hi, win)
    return lo == hi


def on_flat_face(u, v, shape):
    """True where (u, v) lies in a cell of ``flat_cells``."""
    H, W = shape
    flat = flat_cells(shape)
    i = np.clip(np.floor(np.asarray(v) * H - 0.5).astype(np.int64) + 1, 0, H)
    j = np.floor(np.asarray(u) * W - 0.5).astype(np.int64) % W
    return flat[i, j]


def cube_normal_error(scene, frame, which="normal"):
    """(H, W) angle (degrees) between a frame's ``which`` normal and the exact cube normal
    at its hit's (u, v), NaN off the flat faces and on misses."""
    obj = scene.objects[0]
    uv = frame.uv.reshape(-1, 2)
    hit = frame.hit.ravel() & np.all(np.isfinite(uv), axis=1)
    out = np.full(hit.shape, np.nan)
    u, v = uv[hit, 0], uv[hit, 1]
    exact = obj.transform.normal_to_world(NM.cube_normal(u, v))
    n = getattr(frame, which).reshape(-1, 3)[hit]
    err = NM.angle_deg(n, exact)
    err[~on_flat_face(u, v, obj.texture.shape)] = np.nan
    out[hit] = err
    return out.reshape(frame.hit.shape)


def shaded_with(scene, frame, normals):
    """The frame's image shaded again with other (H, W, 3) world normals (``idm.shading.shade``)."""
    from dataclasses import fields

    from idm.hits import Hits
    from idm.shading import shade

    n = frame.hit.size
    hits = Hits(**{f.name: getattr(frame, f.name).reshape((n,) + getattr(frame, f.name).shape[2:])
                   for f in fields(Hits)})
    _, d = scene.camera.rays()
    img = shade(scene, hits, d, frame.shadow.reshape(n, -1), shading_normal=normals.reshape(n, 3))
    return srgb_preview(img.reshape(frame.image.shape))


def make_fig13_14(ctx):
    name = "fig13-cube"
    scene = ctx.scene(name)
    obj = scene.objects[0]
    row = ctx.compare(name, IDM, "IDM (Figure 13) vs reference", baseline_label="bump mapping vs reference")
    idm_f, ref_f = ctx.frame(name, IDM), ctx.frame(name, "reference_mesh")
    cub_f = ctx.frame(name, IDM, "bicubic")
    errs = {"geo-bilinear": cube_normal_error(scene, idm_f, "normal"),
            "blinn-bilinear": cube_normal_error(scene, idm_f, "shading_normal"),
            "geo-bicubic": cube_normal_error(scene, cub_f, "normal")}
    tops = [float(np.nanmax(e)) for e in errs.values() if np.isfinite(e).any()]
    vmax = max(tops) if tops else 1.0            # one colour scale for the three maps
    stats = {k: {"median": float(np.nanmedian(e)), "p99": float(np.nanpercentile(e, 99)),
                 "max": float(np.nanmax(e)), "pixels": int(np.isfinite(e).sum())}
             for k, e in errs.items() if np.isfinite(e).any()}

    def cap(k, text):
        s = stats.get(k)
        return text + (f": median {s['median']:.3g}°, p99 {s['p99']:.3g}°, max {s['max']:.3g}° over "
                       f"{s['pixels']} flat-face pixels" if s else ": no flat-face pixel")

    ctx.step("fig14: the 800 x 400 texture as a surface (pyvista)")
    A = obj.texture.heights
    Ht, Wt = A.shape
    ext = (2.0, 2.0 * Ht / Wt)
    z = 1.0
    fig14a = surface_plot(A, ext, "perspective", z_scale=z, title="cube texture, perspective")
    fig14b = surface_plot(A, ext, "plan", z_scale=z, title="cube texture, plan perspective")
    heats = {k: heat(e, "degrees", vmax=vmax, scale="linear") for k, e in errs.items()}
    heat_rgb = {k: h[0] for k, h in heats.items()}
    rows = [
        ("Figure 13: the cube-texture sphere", [
            Image("fig13-idm", preview(idm_f), "Figure 13 (ours): IDM, bilinear",
                  "the 800 × 400 cube texture on the unit sphere (minmax)"),
            Image("fig13-reference", preview(ref_f), "reference mesh", "Embree on the displaced mesh"),
            Image("fig13-idm-bicubic", preview(cub_f), "IDM, bicubic reconstruction",
                  "the paper's proposed cure: cubic interpolation of the same samples"),
            Image("fig13-idm-exact-normal", shaded_with(scene, idm_f, idm_f.normal),
                  "IDM shaded with the surface's exact normal",
                  "the same hits shaded with normalize(P_u × P_v) instead of Blinn's normal: the faces' "
                  "shading then varies only with the light direction"),
        ] + _error_images("fig13", row, name)),
        ("The flat faces: normal error against the exact cube normal (same scale 0 … "
         f"{vmax:.3g}°; grey: edges and misses)", [
            Image("fig13-normal-error-geometric-bilinear", heat_rgb["geo-bilinear"],
                  "exact normal of the bilinear surface", cap("geo-bilinear", "normalize(P_u × P_v) of the "
                                                                              "reconstruction"),
                  legend=heats["geo-bilinear"][1]),
            Image("fig13-normal-error-blinn-bilinear", heat_rgb["blinn-bilinear"],
                  "Blinn's normal (what the image is shaded with)", cap("blinn-bilinear", "Blinn's formula"),
                  legend=heats["blinn-bilinear"][1]),
            Image("fig13-normal-error-geometric-bicubic", heat_rgb["geo-bicubic"],
                  "exact normal of the bicubic surface", cap("geo-bicubic", "normalize(P_u × P_v), bicubic"),
                  legend=heats["geo-bicubic"][1]),
        ]),
        ("Figures 14a and 14b: the texture map as a smooth-shaded surface (pyvista, off-screen)", [
            Image("fig14a-texture-perspective", fig14a, "Figure 14a (ours): perspective view of the texture map",
                  f"{Wt} × {Ht} samples, heights T = h / max|N_i| − R in object units", width=450),
            Image("fig14b-texture-plan", fig14b, "Figure 14b (ours): plan perspective view of the texture map",
                  "looking down on the same surface, in perspective", width=450),
        ]),
    ]
    return Result(rows=rows, comparisons=[row], data={"normal_errors": stats})


# --------------------------------------------------------------------------- Figures 15, 16

def face_labels(scene, frame):
    """(H, W) int: the cube face (0 .. 5) of each hit's (u, v), -1 on misses."""
    uv = frame.uv.reshape(-1, 2)
    hit = frame.hit.ravel() & np.all(np.isfinite(uv), axis=1)
    lab = np.full(hit.shape, -1, np.int64)
    k, sign, _ = NM.cube_face(uv[hit, 0], uv[hit, 1])
    lab[hit] = 2 * k + (sign > 0)
    return lab.reshape(frame.hit.shape)


def edge_pixels(labels):
    """{(a, b): (n, 2) pixel centres (x, y)} where the face label changes between two hit
    neighbours (right or below), a < b."""
    out = {}
    for dy, dx in ((0, 1), (1, 0)):
        a = labels[: labels.shape[0] - dy, : labels.shape[1] - dx]
        b = labels[dy:, dx:]
        sel = (a >= 0) & (b >= 0) & (a != b)
        ys, xs = np.nonzero(sel)
        for y, x in zip(ys, xs):
            key = (int(min(a[y, x], b[y, x])), int(max(a[y, x], b[y, x])))
            out.setdefault(key, []).append((x + 0.5 + dx / 2, y + 0.5 + dy / 2))
    return {k: np.asarray(v) for k, v in out.items()}


def edge_bow(points, centre):
    """Straightness of one edge's pixels: (bow, rms) in pixels.  The chord joins the two
    extreme points along the principal axis; bow is the signed mean offset from the chord of
    the fifth of the points nearest its middle, positive away from ``centre`` (toward the silhouette)."""
    p = np.asarray(points, dtype=np.float64)
    m = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - m, full_matrices=False)
    axis = vt[0]
    s = (p - m) @ axis
    a, b = p[np.argmin(s)], p[np.argmax(s)]
    chord = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-chord[1], chord[0]])
    off = (p - a) @ normal
    mid = 0.5 * (a + b)
    if (mid - centre) @ normal < 0:
        normal, off = -normal, -off
    t = (p - a) @ chord / np.linalg.norm(b - a)
    near = np.argsort(np.abs(t - 0.5))[:max(3, len(p) // 5)]          # the fifth of the points nearest the middle
    bow = float(off[near].mean())
    return bow, float(np.sqrt(np.mean(off ** 2))), float(np.linalg.norm(b - a))


def make_fig15_16(ctx):
    name = "fig15-cube-int"
    scene = ctx.scene(name)
    row = ctx.compare(name, IDM, "IDM (Figure 15) vs reference",
                     baseline_label="bump mapping (Figure 16) vs reference")
    idm_f, bump_f, ref_f = ctx.frame(name, IDM), ctx.frame(name, "bump"), ctx.frame(name, "reference_mesh")
    lab_ref, lab_bump = face_labels(scene, ref_f), face_labels(scene, bump_f)
    e_ref, e_bump = edge_pixels(lab_ref), edge_pixels(lab_bump)
    over = (0.55 * preview(bump_f)).astype(np.uint8)
    for pts, colour in ((e_ref, (255, 255, 255)), (e_bump, (255, 60, 40))):
        for p in pts.values():
            xs = np.clip(p[:, 0].astype(int), 0, over.shape[1] - 1)
            ys = np.clip(p[:, 1].astype(int), 0, over.shape[0] - 1)
            over[ys, xs] = colour
    cov = coverage_image(bump_f.hit, ref_f.hit)
    rows = [
        ("Figures 15 and 16: truncated-integer cube texture, IDM against bump mapping", [
            Image("fig15-idm", preview(idm_f), "Figure 15 (ours): IDM", "the cube texture truncated to multiples "
                                                                       "of 0.05 (minmax)"),
            Image("fig16-bump", preview(bump_f), "Figure 16 (ours): bump-mapped sphere, same map",
                  "Blinn bump mapping on the undisplaced unit sphere"),
            Image("fig15-16-reference", preview(ref_f), "reference mesh", "Embree on the displaced mesh"),
        ]),
        ("Differences, and the cube's edges", _error_images("fig15-16", row, name) + [
            Image("fig16-coverage", cov, "coverage: bump mapping against the reference",
                  "red: bump only (the undisplaced sphere where the cube is not), blue: reference only "
                  "(the cube's corners beyond the unit sphere)"),
            Image("fig16-edges", over, "cube edges: reference (white) and bump mapping (red)",
                  "pixels where the face of the hit's (u, v) changes, over the bump image"),
        ]),
    ]
    return Result(rows=rows, comparisons=[row],
                  data={"scene": name, "edges_ref": e_ref, "edges_bump": e_bump, "bump": bump_f,
                        "reference": ref_f})


PANELS = (
    Panel("fig1-2", ("1", "2"),
          (("Figure 1", "Bump-mapped sphere"), ("Figure 2", "Displacement-mapped sphere")),
          "“The viewer would expect the spikes near the sides of the sphere to break the silhouette yet this "
          "does not happen.” … “the spikes in the vicinity of the pole and the silhouette edge of the mapped "
          "surface have a quite different appearance in each image. Close examination reveals that even the "
          "spikes near the centre do not have quite the same appearance.”",
          "Section 1, Introduction", ("fig1-spikes",), make_fig1_2),
    Panel("fig3-6b", ("3", "3a", "3b", "6b"),
          (("Figure 3a", "Tile entries for single-valued spike"), ("Figure 3b", "Shaded image of spike tile"),
           ("Figure 6b", "Tile for spike")),
          "“a sphere tiled with copies of a spike specified by the small bump map shown in Figure 3” … "
          "“The spike tile used is visualized in Figure 6b.”",
          "Sections 1 and 2", ("fig3-spike-tile",), make_fig3),
    Panel("fig6a", ("6", "6a"), (("Figure 6a", "Displacement map with shadows"),),
          "“Shadows can also be determined by mapping a probe from the intersection point towards the light "
          "source into texture space and seeing if an intersection results.” … “An example of a sphere with "
          "displacement-mapped spikes with shadows calculated for a single light source can be seen in "
          "Figure 6a.”",
          "Abstract and Section 2, Principles", ("fig6-spikes",), make_fig6a),
    Panel("fig9-12", ("9", "10", "11", "12"),
          (("Figure 9", "Appearance of a typical projection of a ray into texture space"),
           ("Figure 10", "Projections of the ray onto the plane u, v"),
           ("Figure 11", "Ray intersections with bounding volumes"),
           ("Figure 12", "Texture fields for bounding volume calculations")),
          "“there are four cases … i: when the ray passes through the axis of the sphere, ii: in the "
          "unexceptional case …, iii: when the ray passes near the pole, and iv: when the ray crosses the "
          "equator.” … “These points H, M, D are now projected into texture space as shown in Figure 12”",
          "Sections 3 and 4", ("fig9-trace",), make_fig9_12),
    Panel("fig13-14", ("13", "14", "14a", "14b"),
          (("Figure 13", "Another inverse displacement mapped sphere"),
           ("Figure 14a", "Perspective view of texture map for Figure 13"),
           ("Figure 14b", "Plan perspective view of texture map for Figure 13")),
          "“In Figure 13 the entries are all real numbers calculated by reverse-engineering a cube. … The "
          "sharp edges and corners have been retained only by virtue of the fact that the texture is a "
          "high-resolution texture of 800 x 400 texels.” … “The slight bending of the large flat areas is "
          "caused by the use of linear interpolation”",
          "Section 5, Conclusion", ("fig13-cube",), make_fig13_14),
    Panel("fig15-16", ("15", "16"),
          (("Figure 15", "Sphere mapped with cube texture with truncated integer heights"),
           ("Figure 16", "Bump-mapped sphere using same map as Figure 15")),
          "“The attractive patterns on the surface are caused entirely by truncation error” … “the visible "
          "parts of the ‘edges’ of the cube can be seen to be curving towards the edges of the (unperturbed) "
          "silhouette.”",
          "Section 5, Conclusion", ("fig15-cube-int",), make_fig15_16),
)
