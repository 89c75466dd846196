"""``harness.compare(test, ref)``: pixel-by-pixel comparison of two Frames (``docs/design.md``, Metrics).

The result, a ``Comparison``, holds

* ``metrics`` — a flat ``dict`` of floats, the names of ``harness.metrics``
  (``coverage_mismatch``, ``position_error_texels_p99``, ``image_psnr`` ...);
* ``maps`` — the per-pixel error maps, (H, W) float, NaN where undefined;
* ``masks`` — the coverage / shadow mismatch masks and the silhouette and
  shadow-boundary neighbourhoods they are judged against;
* ``summaries`` — per map: count, mean, median, p95, p99, max and the worst
  pixels as (x, y, value), x from the left, y from the top;
* ``by_flag`` — the same errors broken down by the test frame's special-case
  flags, which is where "why do they differ" usually starts.

``Comparison.write_images(folder)`` writes the maps as float EXR and as PNG
heatmaps with a legend (OpenImageIO).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idm.hits import FLAG_NAMES, TANGENT

from . import metrics as M

__all__ = ["Comparison", "compare", "reference_limits"]

UNCERTAIN_WARN = 0.002
"""Share of the union of hit pixels the reference may leave unproven before the report warns (the CI
gate's ``reference_uncertain`` threshold: the certified reference leaves no pixel of the built-in scenes uncertain)."""

BOUND_WARN_RELATIVE = 1e-9
"""A reference bound (p99) above this fraction of the scene size that also exceeds IDM's
difference (p99) limits what the comparison can see: the report warns."""


@dataclass
class Comparison:
    metrics: dict
    maps: dict
    masks: dict
    summaries: dict
    by_flag: list = field(default_factory=list)
    resolution: tuple = (0, 0)

    def worst_pixels(self, name, n=10):
        """The n worst pixels of map ``name`` as (x, y, value), largest first."""
        return self.summaries[name]["worst"][:n]

    def to_dict(self):
        """JSON-ready: metrics, summaries (with worst pixels) and the flag breakdown."""
        return {"metrics": jsonable(self.metrics), "summaries": jsonable(self.summaries),
                "by_flag": jsonable(self.by_flag), "resolution": list(self.resolution)}

    def write_images(self, folder, prefix=""):
        """Error maps as float EXR plus PNG heatmaps with a legend; returns the paths written."""
        from .report import images

        return images.write_comparison_images(self, folder, prefix=prefix)


def jsonable(x):
    """``x`` with numpy scalars made Python ones, NaN as None and infinities as "inf"/"-inf"
    (the one JSON convention of every file the harness writes)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _check_frames(test, ref):
    if test.hit.shape != ref.hit.shape:
        raise ValueError(f"compare: frames differ in resolution: test {test.resolution}, ref {ref.resolution}")
    if test.shadow.shape[-1] != ref.shadow.shape[-1]:
        raise ValueError(f"compare: frames differ in the number of lights: test {test.shadow.shape[-1]}, "
                         f"ref {ref.shadow.shape[-1]}")


def compare(test, ref, scene=None, worst=10):
    """Compare frame ``test`` against the reference frame ``ref``, pixel by pixel.

    Parameters
    ----------
    test, ref : idm.Frame of the same resolution and lights
    scene : the idm.Scene both were rendered from; needed for texel units (position
        and uv errors in texels) and for the pixel footprint of the silhouette test.
        Without it those metrics are NaN (uv error falls back to uv-domain units).
    worst : how many worst pixels to keep per map

    Returns
    -------
    Comparison
    """
    _check_frames(test, ref)
    H, W = test.hit.shape
    pixel_angle = M.pixel_angle(scene) if scene is not None else None

    th, rh = np.asarray(test.hit, bool), np.asarray(ref.hit, bool)
    # pixels where the reference could not prove its own result are judged nowhere
    unsure = np.asarray(getattr(ref, "uncertain", None) if getattr(ref, "uncertain", None) is not None
                        else np.zeros((H, W), bool), bool)
    bound = np.asarray(getattr(ref, "bound", None) if getattr(ref, "bound", None) is not None
                       else np.full((H, W), np.nan), np.float64)
    # pixels where the reference proves that float64 cannot decide (a touch within the rounding
    # floor: ``idm.hits.TANGENT``) are judged nowhere either: hit or miss are both right there
    rflags = getattr(ref, "flags", None)
    tangent = ((np.asarray(rflags, np.uint32) & np.uint32(TANGENT)) != 0 if rflags is not None
               else np.zeros((H, W), bool))
    unjudged = unsure | tangent
    union = th | rh
    both = th & rh & ~unjudged
    same_obj = both & (test.object_id == ref.object_id)

    # ---- coverage
    cov = (th ^ rh) & ~unjudged
    sil = M.silhouette_mask(ref, pixel_angle)       # judged against the truth: a hole in test is no silhouette
    n_union = int(union.sum())
    n_cov = int(cov.sum())
    near = cov & sil
    metrics = {
        "hit_pixels_test": float(th.sum()), "hit_pixels_ref": float(rh.sum()),
        "both_hit_pixels": float(both.sum()),
        "coverage_mismatch": n_cov / n_union if n_union else 0.0,
        "coverage_mismatch_pixels": float(n_cov),
        "coverage_mismatch_near_silhouette": int(near.sum()) / n_cov if n_cov else 0.0,
        "coverage_mismatch_interior": int((cov & ~sil).sum()) / n_union if n_union else 0.0,
        "object_mismatch": int((both & ~same_obj).sum()) / int(both.sum()) if both.any() else 0.0,
        "reference_uncertain_pixels": float(unsure.sum()),
        "reference_uncertain": int((unsure & union).sum()) / n_union if n_union else 0.0,
        "reference_tangent_pixels": float(tangent.sum()),
        "reference_certified": float(bool(np.any(np.isfinite(bound[rh & ~unsure])))),
    }

    finite = (np.isfinite(test.t) & np.isfinite(test.height)
              & np.all(np.isfinite(test.position), axis=-1) & np.all(np.isfinite(test.normal), axis=-1)
              & np.all(np.isfinite(test.shading_normal), axis=-1) & np.all(np.isfinite(test.uv), axis=-1))
    metrics["invalid_hits"] = float((th & ~finite).sum())

    # ---- geometry, over pixels hit in both
    maps = {}
    nanmap = np.full((H, W), np.nan)

    def put(mask, values):
        m = nanmap.copy()
        m[mask] = values
        return m

    dp = np.linalg.norm(test.position[both] - ref.position[both], axis=-1)
    maps["position_error"] = put(both, dp)
    maps["depth_error"] = put(both, np.abs(test.t[both] - ref.t[both]))
    maps["normal_angle_deg"] = put(both, M.angle_deg(test.normal[both], ref.normal[both]))
    maps["shading_normal_angle_deg"] = put(both, M.angle_deg(test.shading_normal[both], ref.shading_normal[both]))
    maps["blinn_vs_geometric_deg"] = put(both, M.angle_deg(test.shading_normal[both], ref.normal[both]))
    maps["height_error"] = put(same_obj, np.abs(test.height[same_obj] - ref.height[same_obj]))
    oid = ref.object_id[same_obj]
    maps["uv_error_texels"] = put(same_obj, M.uv_error_texels(scene, oid, test.uv[same_obj], ref.uv[same_obj]))
    if scene is not None:
        texel = M.texel_world_length(scene, ref.object_id[both], ref.uv[both])
        with np.errstate(divide="ignore", invalid="ignore"):
            maps["position_error_texels"] = put(both, dp / texel)
    else:
        maps["position_error_texels"] = nanmap.copy()
    # ---- against the reference's own proven error (NaN bound: not certified, counted as 0)
    b = bound[both]
    b0 = np.where(np.isfinite(b), b, 0.0)
    maps["position_error_attributable"] = put(both, np.maximum(0.0, dp - b0))
    if scene is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            maps["position_error_attributable_texels"] = put(both, np.maximum(0.0, dp - b0) / texel)
    else:
        maps["position_error_attributable_texels"] = nanmap.copy()
    maps["reference_bound"] = put(rh & ~unsure & np.isfinite(bound), bound[rh & ~unsure & np.isfinite(bound)])
    certified = bool(np.any(np.isfinite(b)))
    for name, unit in M.ATTRIBUTABLE.items():
        vals = maps[name][both]
        limit = b if unit == "world" else (b / texel if scene is not None else np.full(b.shape, np.nan))
        ok = np.isfinite(vals) & np.isfinite(limit)
        metrics[f"{name}_attributable_share"] = (float(np.count_nonzero(vals[ok] > limit[ok]) / ok.sum())
                                                 if certified and ok.any() else math.nan)

    # ---- shadows, over (pixel, light) pairs hit in both
    ts, rs = np.asarray(test.shadow, bool), np.asarray(ref.shadow, bool)
    n_lights = ts.shape[-1]
    sh_unsure = getattr(ref, "shadow_uncertain", None)
    sh_unsure = np.zeros(rs.shape, bool) if sh_unsure is None else np.asarray(sh_unsure, bool)
    shadow_mm = (ts ^ rs) & both[..., None] & ~sh_unsure
    boundary = M.shadow_boundary_mask(ref)
    n_pairs = int((both[..., None] & ~sh_unsure).sum())
    n_sh = int(shadow_mm.sum())
    metrics.update({
        "shadow_mismatch": n_sh / n_pairs if n_pairs else 0.0,
        "shadow_mismatch_pixels": float(n_sh),
        "shadow_mismatch_near_boundary": int((shadow_mm & boundary).sum()) / n_sh if n_sh else 0.0,
        "shadow_mismatch_interior": int((shadow_mm & ~boundary).sum()) / n_pairs if n_pairs else 0.0,
        "reference_uncertain_shadows": float((sh_unsure & both[..., None]).sum()),
        "reference_uncertain_shadow_share": (int((sh_unsure & both[..., None]).sum())
                                             / int(both.sum() * n_lights) if both.any() and n_lights else 0.0),
    })

    # ---- image
    # pixels whose reference hit or shadow is unproven are left out: there the reference's
    # colour is the facet's, which the reference itself does not vouch for
    t_img, r_img = M.srgb_float(test.image), M.srgb_float(ref.image)
    judged = ~(unjudged | sh_unsure.any(axis=-1))
    r_img = np.where(judged[..., None], r_img, t_img)
    maps["image_error"] = np.where(judged, np.max(np.abs(t_img - r_img), axis=-1), np.nan)
    metrics["image_psnr"], metrics["image_ssim"] = M.image_scores(t_img, r_img)
    maps["image_flip"] = M.flip_map(t_img, r_img)

    maps = {name: maps[name] for name in M.METRICS}       # display order
    summaries = {}
    for name, m in maps.items():
        s = M.summarize(m, worst=worst)
        summaries[name] = s
        metrics[f"{name}_count"] = float(s["count"])
        for stat in M.STATS:
            metrics[f"{name}_{stat}"] = s[stat]

    masks = {"coverage_mismatch": cov, "near_silhouette": sil, "shadow_mismatch": shadow_mm,
             "reference_uncertain": unsure, "reference_tangent": tangent, "reference_uncertain_shadow": sh_unsure,
             "near_shadow_boundary": boundary, "both_hit": both, "union_hit": union,
             "test_hit": th, "ref_hit": rh}
    return Comparison(metrics=metrics, maps=maps, masks=masks, summaries=summaries,
                      by_flag=_by_flag(test, maps, cov, shadow_mm), resolution=(W, H))


def reference_limits(metrics, scene_size=None):
    """Why the reference limits a comparison, as short sentences (empty: it does not).

    * it certifies nothing (a facet reference: no per-pixel bound);
    * it leaves more than ``UNCERTAIN_WARN`` of the hit pixels unproven;
    * its bound (p99) is larger than IDM's difference (p99) and than
      ``BOUND_WARN_RELATIVE`` of the scene size: IDM's errors hide inside it.
    """
    out = []
    if not metrics.get("reference_certified", 0):
        out.append("the reference certifies nothing (facet hits, no per-pixel bound)")
        return out
    unc = metrics.get("reference_uncertain", 0.0)
    if unc > UNCERTAIN_WARN:
        out.append(f"the reference could not prove {100 * unc:.2f} % of the pixels (tangencies float64 "
                   f"cannot decide, rays along a pole's axis): they are left out")
    bound, diff = metrics.get("reference_bound_p99", math.nan), metrics.get("position_error_p99", math.nan)
    if (scene_size and math.isfinite(bound) and math.isfinite(diff) and bound > diff
            and bound > BOUND_WARN_RELATIVE * scene_size):
        out.append(f"the reference's bound (p99 {bound:.2g}) exceeds IDM's difference (p99 {diff:.2g}): "
                   f"IDM's error there is below what this reference can resolve")
    return out


def _by_flag(test, maps, cov, shadow_mm):
    """Per special-case flag of the test frame: pixels, mismatches and error summaries."""
    flags = np.asarray(test.flags, np.uint32)
    rows = []
    groups = [(name, (flags & np.uint32(bit)) != 0) for bit, name in FLAG_NAMES.items()]
    groups.append(("(no flag)", flags == 0))
    for name, sel in groups:
        n = int(sel.sum())
        if n == 0:
            continue
        row = {"flag": name, "pixels": n, "coverage_mismatch": int((cov & sel).sum()),
               "shadow_mismatch": int(shadow_mm[sel].any(axis=-1).sum())}
        for m in ("position_error_texels", "normal_angle_deg", "image_error"):
            vals = maps[m][sel]
            vals = vals[np.isfinite(vals)]
            row[f"{m}_mean"] = float(vals.mean()) if vals.size else math.nan
            row[f"{m}_max"] = float(vals.max()) if vals.size else math.nan
        rows.append(row)
    return rows
