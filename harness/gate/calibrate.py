"""``gate --calibrate``: measured values and the thresholds they suggest (the policy is ``suggest``)."""

from __future__ import annotations

import math

from ..metrics import HIGHER_IS_BETTER, metric_info
from .judge import fmt_number


# Metrics that --calibrate measures and proposes thresholds for (besides those already in the suite).
CALIBRATION_METRICS = (
    "coverage_mismatch", "coverage_mismatch_interior", "shadow_mismatch", "shadow_mismatch_interior",
    "position_error_texels_p99", "normal_angle_deg_median", "normal_angle_deg_p99",
    "shading_normal_angle_deg_p99", "uv_error_texels_p99", "image_psnr", "image_ssim",
    "image_flip_mean",
)
# Smallest proposed bound for a fraction of pixels: one to a few pixels of a 64x64 scene.
FRACTION_FLOOR = {"coverage_mismatch": 0.002, "shadow_mismatch": 0.002,
                  "coverage_mismatch_interior": 0.001, "shadow_mismatch_interior": 0.001,
                  "reference_uncertain": 0.002, "reference_uncertain_shadow_share": 0.002}
# Smallest proposed bound for a per-pixel error that float64 rounding alone reaches: below it a
# correct IDM would breach the gate on the last bits of noise (harness/suites/ci.toml states how
# these follow from the measured 6e-9 .. 6e-8 texels and 1e-8 .. 3e-7 degrees).
ERROR_FLOOR = {"position_error_attributable_texels_p99": 3e-7, "position_error_texels_p99": 3e-7,
               "uv_error_texels_p99": 3e-7,
               "normal_angle_deg_p99": 1e-5, "shading_normal_angle_deg_p99": 1e-5}
# No upper bound is proposed below this (a measured 0 without a floor of its own)
MIN_BOUND = 1e-9
# Image bounds are never stricter than this: a pixel or two that flips (which the
# fraction floors above allow) costs a 64x64 image about this much.
PSNR_CAP = 40.0
SSIM_CAP = 0.999


def _round_up(x, digits=2):
    if x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10 ** e - 1e-9) * 10 ** e


def suggest(metric, value, direction, factor):
    """A threshold from a measured value and a margin ``factor`` (the policy --calibrate uses).

    * errors (upper bounds): ``factor`` x the measured value, rounded up to two
      significant digits; fractions of pixels at least ``FRACTION_FLOOR`` (a
      measured 0 must not become a threshold of 0: one pixel would fail it), per-pixel
      errors at least ``ERROR_FLOOR`` (float64 noise);
    * image PSNR: the measured value minus 10 log10(factor) dB (``factor`` x the
      mean squared error), rounded down to 0.1 dB, at most ``PSNR_CAP``;
    * image SSIM: 1 - factor x (1 - measured), rounded down to 1e-4, at most ``SSIM_CAP``;
    * a yes/no metric (unit ``bool``, ``reference_certified``): the measured value, no margin;
    * a count (unit ``pixels`` or ``pairs``, e.g. ``invalid_hits``): ``factor`` x the measured
      count, rounded up to a whole number (a measured 0 stays 0).
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    kind = _kind(metric)
    if kind == "bool":
        return float(value)
    if kind == "count" and direction == "max":
        return float(math.ceil(value * factor))
    if direction == "max":
        bound = value * factor
        floor = _floor(metric)
        if floor is not None:
            bound = max(bound, floor)
        return _round_up(max(bound, MIN_BOUND))
    if metric == "image_ssim":
        return min(math.floor((1.0 - (1.0 - value) * factor) * 1e4) / 1e4, SSIM_CAP)
    if metric == "image_psnr":
        return min(math.floor((value - 10.0 * math.log10(factor)) * 10) / 10, PSNR_CAP)
    return value / factor


def _kind(metric):
    """"bool", "count" or "" (a measured quantity) by the metric's unit (``harness.metrics``)."""
    unit = metric_info(metric)[1]
    return "bool" if unit == "bool" else "count" if unit in ("pixels", "pairs") else ""


def _floor(metric):
    return FRACTION_FLOOR.get(metric, ERROR_FLOOR.get(metric))


def note(metric, value, direction, factor):
    """What ``suggest`` did with the measured ``value``, in words (the threshold's ``note``)."""
    proposed = suggest(metric, value, direction, factor)
    if proposed is None:
        return f"measured {fmt_number(value)}, no threshold proposed"
    measured = f"measured {fmt_number(value)}"
    kind = _kind(metric)
    if kind == "bool":
        return f"{measured}; a yes/no metric: the measured value, no margin"
    if kind == "count" and direction == "max":
        return f"{measured}; a count: {factor:g}x, rounded up to a whole number"
    if direction == "max":
        floor = _floor(metric)
        if floor is not None and value * factor < floor:
            return (f"{measured}; the floor {fmt_number(floor)} ({factor:g}x measured, "
                    f"{fmt_number(value * factor)}, is below it)")
        if value * factor < MIN_BOUND:
            return f"{measured}; {MIN_BOUND:g}, the smallest bound proposed ({factor:g}x measured is below it)"
        return f"{measured}; {factor:g}x, rounded up"
    if metric == "image_psnr":
        raw = value - 10.0 * math.log10(factor)
        if raw >= PSNR_CAP:
            return f"{measured} dB; capped at {PSNR_CAP:g} dB (measured - {10 * math.log10(factor):.1f} dB is {raw:.1f})"
        return f"{measured} dB; minus {10 * math.log10(factor):.1f} dB ({factor:g}x the mean squared error)"
    if metric == "image_ssim":
        raw = 1.0 - (1.0 - value) * factor
        if raw >= SSIM_CAP:
            return f"{measured}; capped at {SSIM_CAP:g} (1 - {factor:g}x(1 - measured) is {fmt_number(raw)})"
        return f"{measured}; 1 - {factor:g}x(1 - measured), rounded down"
    return f"{measured}; measured / {factor:g}"


def calibration_rows(results, suite_scenes, margin):
    """[(label, metric, direction, measured, current threshold or None, suggested)]."""
    rows = []
    by_label = {s.label: s for s in suite_scenes}
    for r in results:
        thr = by_label[r.label].thresholds if r.label in by_label else {}
        names = list(CALIBRATION_METRICS) + [m for m in thr if m not in CALIBRATION_METRICS]
        for m in names:
            direction = thr[m].direction if m in thr else ("min" if m in HIGHER_IS_BETTER else "max")
            value = r.comparison.metrics.get(m, math.nan)
            rows.append((r.label, m, direction, value, thr[m].value if m in thr else None,
                         suggest(m, value, direction, margin)))
    return rows


def calibration_toml(suite, rows, margin):
    """Per-scene ``[scenes.thresholds]`` blocks, ready to paste under each ``[[scenes]]``."""
    lines = [f"# idm-harness gate --calibrate on suite {suite.name!r}: proposed thresholds, margin {margin:g}x",
             "# (policy: harness/gate/calibrate.py, suggest).  Paste each block under its [[scenes]].", ""]
    label = None
    for lab, m, direction, value, current, proposed in rows:
        if lab != label:
            lines += ["", f"# --- {lab}", "[scenes.thresholds]"]
            label = lab
        if proposed is None:
            lines.append(f"# {m}: {note(m, value, direction, margin)}")
            continue
        lines.append(f'{m} = {{ {direction} = {proposed:.6g}, note = "{note(m, value, direction, margin)}" }}')
    return "\n".join(lines) + "\n"


__all__ = ["CALIBRATION_METRICS", "ERROR_FLOOR", "FRACTION_FLOOR", "calibration_rows", "calibration_toml", "note",
           "suggest"]
