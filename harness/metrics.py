"""Per-pixel error measures and their summaries (``docs/design.md``, Metrics), used by ``harness.compare``.

Everything here works on whole (H, W) maps with NumPy; nothing renders.  The
names in ``METRICS`` are the names used everywhere (comparison, report, suites,
JSON): a per-pixel metric ``m`` is summarised as ``m_mean``, ``m_median``,
``m_p95``, ``m_p99``, ``m_max`` (and ``m_count``, the pixels it is defined on).

Choices, stated once:

* A pixel lies **within 1 px of a silhouette** of a frame when its 3x3
  neighbourhood in that frame is not uniform: hit and miss meet, two objects
  meet, or the hit distance jumps by more than ``DEPTH_JUMP`` pixel footprints
  (an occluding contour inside one object).  A coverage mismatch is "near a
  silhouette" when that holds in the **reference** frame: a one-pixel hole in
  the test frame is an error, not a silhouette.
* A pixel lies **within 1 px of a shadow boundary** for a light when, among the
  hit pixels of its 3x3 neighbourhood in the reference frame, that light is
  blocked for some and free for others.
* **Texel units**: the world length of one texel at the reference hit point is
  the longer of |M S_u| / W and |M S_v| / H (base surface tangents through the
  object's linear map M).  The longer side is used because at a pole one side
  has zero length.
* **uv error** in texels is sqrt((du W)^2 + (dv H)^2) with du taken modulo 1
  (to [-1/2, 1/2)) on periodic surfaces; it is only defined where both engines
  hit the same object.  Near a sphere's pole u is ill-conditioned, so uv error
  there can be large while the position error is tiny: read them together.
* **Image** PSNR and SSIM compare the sRGB-encoded values in [0, 1] (what the
  PNG previews show), so errors in dark regions count as a viewer sees them.
* **ꟻLIP** (Andersson et al., "FLIP: A Difference Evaluator for Alternating
  Images", HPG 2020; the ``flip-evaluator`` package) is the renderer engineers'
  perceptual difference: LDR-ꟻLIP of the same sRGB images, per pixel in [0, 1],
  at the package's default viewing condition (``FLIP_PPD`` = 67 pixels per degree:
  a 4K screen 0.7 m wide, seen from 0.7 m).  ``image_flip_mean`` is the
  number the ꟻLIP paper reports; its map is ``image_flip``.
"""

from __future__ import annotations

import math

import numpy as np

STATS = ("mean", "median", "p95", "p99", "max")

# A jump in hit distance larger than this many pixel footprints is an occluding
# contour, not a sloped surface: a plane seen at 83 degrees from its normal changes
# t by ~8 footprints per pixel, and steeper views are silhouettes in all but name.
DEPTH_JUMP = 8.0

# Per-pixel metrics: name -> (label, unit, what it measures).  Order is display order.
METRICS = {
    "position_error": ("position error", "world", "|P_test - P_ref| at pixels hit in both"),
    "position_error_texels": ("position error (texels)", "texels",
                              "position error / world length of one texel at the reference hit"),
    "depth_error": ("depth error", "world", "|t_test - t_ref|, distance along the primary ray"),
    "normal_angle_deg": ("geometric normal angle", "deg", "angle between the geometric normals"),
    "shading_normal_angle_deg": ("Blinn normal angle", "deg", "angle between the Blinn shading normals"),
    "blinn_vs_geometric_deg": ("Blinn vs geometric", "deg",
                               "angle between the test's Blinn normal and the reference's geometric normal"),
    "uv_error_texels": ("uv error", "texels", "wrap-aware (u, v) difference in texels (same object only)"),
    "height_error": ("height error", "world", "|T_test - T_ref| (object units)"),
    "image_error": ("image error", "sRGB", "max |difference| over RGB of the sRGB values, all pixels"),
    "image_flip": ("ꟻLIP error", "", "LDR-ꟻLIP perceptual difference of the sRGB images, 0 (none) to 1, "
                   "at 67 pixels per degree, all pixels"),
    "position_error_attributable": ("attributable position error", "world",
                                    "max(0, |P_test - P_ref| - reference bound): the part of the position "
                                    "error the reference's own proven error cannot explain"),
    "position_error_attributable_texels": ("attributable position error (texels)", "texels",
                                           "attributable position error / world length of one texel"),
    "reference_bound": ("reference bound", "world",
                        "the reference's proven bound on its own hit error (certified pixels it hit)"),
}

# Metrics whose difference can be set against the reference's per-pixel bound: name -> how the
# bound (world length along the ray) converts to the metric's unit ("world" or "texels").
ATTRIBUTABLE = {"position_error": "world", "position_error_texels": "texels", "depth_error": "world"}

# Scalar metrics (not per-pixel summaries): name -> (label, unit, description).
SCALARS = {
    "coverage_mismatch": ("coverage mismatch", "fraction", "pixels hit by one engine only / pixels hit by either"),
    "coverage_mismatch_pixels": ("coverage mismatch", "pixels", "pixels hit by one engine only"),
    "coverage_mismatch_near_silhouette": ("mismatch near silhouette", "fraction of mismatch",
                                          "share of the coverage mismatch within 1 px of a silhouette"),
    "coverage_mismatch_interior": ("coverage mismatch away from silhouettes", "fraction",
                                   "pixels hit by one engine only and not within 1 px of a silhouette / union"),
    "object_mismatch": ("object mismatch", "fraction", "pixels hit in both where the object ids differ"),
    "shadow_mismatch": ("shadow mismatch", "fraction",
                        "(pixel, light) pairs hit in both where the shadow state differs"),
    "shadow_mismatch_pixels": ("shadow mismatch", "pairs", "(pixel, light) pairs that differ"),
    "shadow_mismatch_near_boundary": ("shadow mismatch near boundary", "fraction of mismatch",
                                      "share of the shadow mismatch within 1 px of a shadow boundary"),
    "shadow_mismatch_interior": ("shadow mismatch away from boundaries", "fraction",
                                 "shadow mismatch not within 1 px of a shadow boundary / pairs hit in both"),
    "invalid_hits": ("invalid hits (test)", "pixels",
                     "pixels the test frame hit whose t, position, normals, uv or height are not finite"),
    "image_psnr": ("image PSNR", "dB", "peak signal-to-noise ratio of the sRGB images (higher is better)"),
    "image_ssim": ("image SSIM", "", "structural similarity of the sRGB images (higher is better)"),
    "reference_uncertain_pixels": ("reference uncertain", "pixels",
                                   "pixels where the reference could not prove its hit or miss "
                                   "(excluded from every other metric)"),
    "reference_uncertain": ("reference uncertain", "fraction",
                            "uncertain reference pixels / pixels hit by either"),
    "reference_tangent_pixels": ("reference tangent", "pixels",
                                 "pixels where the reference proves the ray comes within float64's rounding floor "
                                 "of the surface with no provable crossing: hit and miss are both right there "
                                 "(excluded from every other metric)"),
    "reference_uncertain_shadows": ("reference shadows uncertain", "pairs",
                                    "(pixel, light) pairs hit in both whose reference shadow state is not "
                                    "proven (excluded from the shadow metrics)"),
    "reference_uncertain_shadow_share": ("reference shadows uncertain", "fraction",
                                         "unproven reference shadow states / (pixel, light) pairs hit in both"),
    "reference_certified": ("reference certified", "bool",
                            "1 when the reference frame carries proven per-pixel bounds, 0 when not"),
    "hit_pixels_test": ("pixels hit (test)", "pixels", ""),
    "hit_pixels_ref": ("pixels hit (reference)", "pixels", ""),
    "both_hit_pixels": ("pixels hit in both", "pixels", ""),
}

HIGHER_IS_BETTER = frozenset({"image_psnr", "image_ssim"})


def metric_info(name):
    """(label, unit, description) for a metric name, summary names included (``m_p99``)."""
    if name in SCALARS:
        return SCALARS[name]
    if name.endswith("_attributable_share") and name[:-len("_attributable_share")] in ATTRIBUTABLE:
        label = METRICS[name[:-len("_attributable_share")]][0]
        return (f"{label}: share above the reference bound", "fraction",
                "pixels where the difference exceeds the reference's proven bound / pixels compared")
    base, _, stat = name.rpartition("_")
    if base in METRICS and stat in STATS + ("count",):
        label, unit, desc = METRICS[base]
        return f"{label} {stat}", ("pixels" if stat == "count" else unit), desc
    return name, "", ""


SHADING_MODEL_MAPS = ("blinn_vs_geometric_deg",)
"""Maps that measure the shading model (Blinn's normal against the true one), not an engine's error."""


def shown_unit(name):
    """The unit a metric is shown in: fractions of pixels as percentages (as the CLI prints them)."""
    unit = metric_info(name)[1]
    return "%" if unit == "fraction" else unit


def shown_value(name, value):
    """The value of a metric as shown (``shown_unit``): a fraction of pixels x 100."""
    if value is not None and metric_info(name)[1] == "fraction":
        return 100.0 * float(value)
    return value


def with_unit(label, unit):
    """``"label (unit)"``, without repeating a unit the label already names."""
    if not unit or f"({unit})" in label or label.endswith(f" {unit}"):
        return label
    return f"{label} ({unit})"


def all_metric_names():
    """Every scalar name ``compare`` can produce (for validating suite files)."""
    names = set(SCALARS)
    for m in METRICS:
        names.update(f"{m}_{s}" for s in STATS + ("count",))
    names.update(f"{m}_attributable_share" for m in ATTRIBUTABLE)
    return names


# --------------------------------------------------------------------------- summaries

def summarize(values, worst=10):
    """Summary of a per-pixel map (NaN = undefined).

    Parameters
    ----------
    values : (H, W) float array
    worst : how many of the largest values to list

    Returns
    -------
    dict with count, mean, median, p95, p99, max (NaN when count is 0) and
    ``worst``: a list of (x, y, value), largest first.
    """
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    vals = values[finite]
    out = {"count": int(vals.size)}
    if vals.size == 0:
        out.update({s: math.nan for s in STATS})
        out["worst"] = []
        return out
    p50, p95, p99 = np.percentile(vals, [50, 95, 99])
    out.update({"mean": float(vals.mean()), "median": float(p50), "p95": float(p95),
                "p99": float(p99), "max": float(vals.max())})
    flat = np.where(finite, values, -np.inf).ravel()
    k = min(worst, vals.size)
    idx = np.argpartition(flat, -k)[-k:]
    idx = idx[np.argsort(-flat[idx], kind="stable")]
    W = values.shape[1]
    out["worst"] = [(int(i % W), int(i // W), float(flat[i])) for i in idx]
    return out


# --------------------------------------------------------------------------- neighbourhoods

def _shifts(a, fill):
    """The 8 neighbours of every pixel of a (H, W, ...) array, padded with ``fill``."""
    H, W = a.shape[:2]
    pad = [(1, 1), (1, 1)] + [(0, 0)] * (a.ndim - 2)
    p = np.pad(a, pad, constant_values=fill)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                yield p[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]


def pixel_angle(scene):
    """Angular size (radians) of one pixel of the scene's camera, vertically."""
    H = scene.camera.resolution[1]
    return 2.0 * math.tan(math.radians(scene.camera.fov_y_deg) / 2.0) / H


def silhouette_mask(frame, pixel_angle=None):
    """(H, W) bool: pixels whose 3x3 neighbourhood holds a silhouette (see module doc).

    Parameters
    ----------
    frame : idm.Frame
    pixel_angle : angular size of one pixel (radians) for the depth-jump test; None
        uses a 10 % relative jump instead.
    """
    key = np.where(frame.hit, frame.object_id, -1).astype(np.int64)
    t = np.where(frame.hit, frame.t, np.nan)
    edge = np.zeros(key.shape, bool)
    jump = DEPTH_JUMP * pixel_angle * t if pixel_angle else 0.1 * t
    for k_nb, t_nb in zip(_shifts(key, -2), _shifts(t, np.nan)):
        edge |= (k_nb != key) & (k_nb != -2)
        with np.errstate(invalid="ignore"):
            edge |= np.abs(t_nb - t) > jump
    return edge


def shadow_boundary_mask(frame):
    """(H, W, n_lights) bool: hit pixels whose hit 3x3 neighbours disagree on that light."""
    sh = np.asarray(frame.shadow, bool)
    state = np.where(frame.hit[..., None], sh.astype(np.int8), -1)
    edge = np.zeros(sh.shape, bool)
    for nb in _shifts(state, -1):
        edge |= (nb >= 0) & (state >= 0) & (nb != state)
    return edge


# --------------------------------------------------------------------------- geometry

def angle_deg(a, b):
    """Angle in degrees between unit vectors (..., 3); robust near 0 and 180 degrees."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    # atan2(|a x b|, a.b) keeps precision for tiny angles, unlike arccos(a.b)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


def texel_world_length(scene, object_id, uv):
    """World length of one texel at (u, v) on each pixel's object (see module doc).

    Parameters
    ----------
    scene : idm.Scene
    object_id : (n,) int; uv : (n, 2) float

    Returns
    -------
    (n,) float, NaN where object_id < 0
    """
    out = np.full(len(object_id), np.nan)
    for k, obj in enumerate(scene.objects):
        sel = object_id == k
        if not np.any(sel):
            continue
        u, v = uv[sel, 0], uv[sel, 1]
        H, W = obj.texture.shape
        su = np.linalg.norm(obj.transform.vector_to_world(obj.surface.S_u(u, v)), axis=-1) / W
        sv = np.linalg.norm(obj.transform.vector_to_world(obj.surface.S_v(u, v)), axis=-1) / H
        out[sel] = np.maximum(su, sv)
    return out


def uv_error_texels(scene, object_id, uv_test, uv_ref):
    """Wrap-aware uv difference in texels of each pixel's object.

    Without a scene the error is in units of the uv domain with u wrapped (all
    built-in surfaces but the plane are periodic) — only useful for ranking.
    """
    with np.errstate(invalid="ignore"):            # non-finite uv stay NaN (counted as invalid_hits)
        du = uv_test[:, 0] - uv_ref[:, 0]
        dv = uv_test[:, 1] - uv_ref[:, 1]
        wrapped = np.mod(du + 0.5, 1.0) - 0.5
    out = np.full(len(object_id), np.nan)
    if scene is None:
        return np.hypot(wrapped, dv)
    for k, obj in enumerate(scene.objects):
        sel = object_id == k
        if not np.any(sel):
            continue
        H, W = obj.texture.shape
        d_u = wrapped[sel] if obj.surface.periodic_u else du[sel]
        out[sel] = np.hypot(d_u * W, dv[sel] * H)
    return out


# --------------------------------------------------------------------------- images

def image_scores(test_srgb, ref_srgb):
    """(PSNR dB, SSIM) of two (H, W, 3) float images in [0, 1].

    PSNR is inf for identical images; SSIM is NaN when the image is smaller than
    3 pixels on a side (the window would not fit).
    """
    test_srgb = np.asarray(test_srgb, dtype=np.float64)
    ref_srgb = np.asarray(ref_srgb, dtype=np.float64)
    mse = float(np.mean((test_srgb - ref_srgb) ** 2))
    psnr = math.inf if mse == 0.0 else float(10.0 * np.log10(1.0 / mse))     # data range 1
    side = min(test_srgb.shape[:2])
    win = min(7, side if side % 2 else side - 1)
    if win < 3:
        return psnr, math.nan
    return psnr, ssim(ref_srgb, test_srgb, win)


def _box_mean(a, win):
    """Means over every whole ``win`` x ``win`` window of the first two axes (valid part only)."""
    h, w = a.shape[0] - win + 1, a.shape[1] - win + 1
    rows = a[:h].copy()
    for k in range(1, win):
        rows += a[k:k + h]
    out = rows[:, :w].copy()
    for k in range(1, win):
        out += rows[:, k:k + w]
    return out / (win * win)


def ssim(ref, test, win=7, k1=0.01, k2=0.03):
    """Mean structural similarity of two (H, W, C) images with data range 1: Wang et al. 2004 with
    a uniform ``win`` x ``win`` window and sample covariances, per channel, averaged over the
    windows that lie wholly inside the image and over the channels.  That is scikit-image's
    ``structural_similarity(..., data_range=1, channel_axis=2, win_size=win)`` (which crops the
    border it padded); tests/test_report.py compares the two.  numpy only: the report stage needs
    no scipy import."""
    n = win * win
    cov_norm = n / (n - 1.0)
    ux, uy = _box_mean(ref, win), _box_mean(test, win)
    vx = cov_norm * (_box_mean(ref * ref, win) - ux * ux)
    vy = cov_norm * (_box_mean(test * test, win) - uy * uy)
    vxy = cov_norm * (_box_mean(ref * test, win) - ux * uy)
    c1, c2 = k1 ** 2, k2 ** 2
    s = ((2.0 * ux * uy + c1) * (2.0 * vxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
    return float(np.mean(s.mean(axis=(0, 1), dtype=np.float64)))


FLIP_PPD = 67.0


def flip_map(test_srgb, ref_srgb, ppd=FLIP_PPD):
    """(H, W) float64 LDR-ꟻLIP error of two (H, W, 3) sRGB images in [0, 1] (see module doc)."""
    import flip_evaluator

    ref = np.ascontiguousarray(np.clip(ref_srgb, 0.0, 1.0), dtype=np.float32)
    test = np.ascontiguousarray(np.clip(test_srgb, 0.0, 1.0), dtype=np.float32)
    err, _, _ = flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=True, applyMagma=False,
                                        computeMeanError=False, parameters={"ppd": float(ppd)})
    return np.asarray(err, dtype=np.float64).reshape(ref.shape[:2])


def srgb_float(image):
    """Linear RGB to sRGB-encoded floats in [0, 1] (the curve of idm.shading.srgb_preview)."""
    x = np.clip(np.nan_to_num(np.asarray(image, dtype=np.float64)), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
