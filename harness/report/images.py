"""Image files of a report, all written with OpenImageIO.

* ``write_exr`` — float EXR (linear images, error maps; NaN kept as NaN).
* ``write_png`` — 8-bit PNG from uint8 or [0, 1] float arrays.
* ``Heatmap`` — a colormapped error map at one pixel per pixel (so the report's
  pixel inspector can map mouse positions 1:1), with its scale (linear or log),
  range and the colour stops the HTML legend draws; ``write_legend_png`` renders
  the same map with a labelled colour bar (numpy and OpenImageIO's text) for use
  outside the report.
* ``coverage_image``, ``shadow_image``, ``flag_overlay`` — categorical maps.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idm.hits import FLAG_NAMES

UNDEFINED_RGB = (40, 40, 48)          # pixels where a map is not defined (not hit in both)

# Categorical colours (sRGB 0-255), shared by the images and the HTML legends.
COVERAGE_COLOURS = {
    "both": (90, 90, 90),
    "test only": (230, 60, 50),
    "reference only": (60, 130, 240),
    "neither": (0, 0, 0),
}
SHADOW_COLOURS = {
    "lit in both": (110, 110, 110),
    "shadow in both": (45, 45, 45),
    "shadow in test only": (230, 60, 50),
    "shadow in reference only": (60, 130, 240),
    "not hit in both": (0, 0, 0),
}
# one colour per flag bit (a pixel with several flags gets the highest bit's colour)
FLAG_COLOURS = {
    "pole": (255, 80, 80), "equator": (255, 200, 40), "seam": (80, 220, 255), "axis-plane": (200, 120, 255),
    "silhouette": (80, 255, 120), "grazing": (255, 140, 0), "through-axis": (255, 80, 220),
    "inside-shell": (160, 255, 255), "open-end": (140, 140, 255), "turning-point": (255, 255, 160),
    "tangent": (120, 200, 120), "budget-exhausted": (255, 255, 255),
}


def _ensure_parent(path):
    Path(path).parent.mkdir(parents=True, exist_ok=True)


def write_exr(path, array):
    """Write a (H, W) or (H, W, C) float array as a float EXR."""
    import OpenImageIO as oiio

    a = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
    if a.ndim == 2:
        a = a[..., None]
    _ensure_parent(path)
    buf = oiio.ImageBuf(a)
    if not buf.write(os.fspath(path)):
        raise OSError(f"cannot write {path}: {buf.geterror()}")
    return Path(path)


def write_png(path, array):
    """Write a (H, W, 3|4) uint8 array, or floats in [0, 1], as PNG."""
    import OpenImageIO as oiio

    a = np.asarray(array)
    if a.dtype != np.uint8:
        a = np.round(np.clip(np.nan_to_num(a.astype(np.float64)), 0.0, 1.0) * 255).astype(np.uint8)
    a = np.ascontiguousarray(a)
    _ensure_parent(path)
    buf = oiio.ImageBuf(a)
    if not buf.write(os.fspath(path)):
        raise OSError(f"cannot write {path}: {buf.geterror()}")
    return Path(path)


def png_bytes(array):
    """PNG file contents of an image (as ``write_png``), for ``Page.files``."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "image.png"
        write_png(p, array)
        return p.read_bytes()


# --------------------------------------------------------------------------- colour maps

# matplotlib's "magma" at 256 steps, sRGB bytes (tests/test_report.py checks it against matplotlib): the
# report's one colour map, here so that a report needs no matplotlib import to colour its maps.
_MAGMA = bytes.fromhex(
    "00000401000501010601010802010902020b02020d03030f03031204041405041606051806051a07061c08071e090720"
    "0a08220b09240c09260d0a290e0b2b100b2d110c2f120d31130d34140e36150e38160f3b180f3d19103f1a10421c1044"
    "1d11471e114920114b21114e22115024125325125527125829115a2a115c2c115f2d11612f1163311165331067341069"
    "36106b38106c390f6e3b0f703d0f713f0f72400f74420f75440f764510774710784910784a10794c117a4e117b4f127b"
    "51127c52137c54137d56147d57157e59157e5a167e5c167f5d177f5f187f601880621980641a80651a80671b80681c81"
    "6a1c816b1d816d1d816e1e81701f81721f817320817521817621817822817922827b23827c23827e2482802582812581"
    "8326818426818627818827818928818b29818c29818e2a81902a81912b81932b80942c80962c80982d80992d809b2e7f"
    "9c2e7f9e2f7fa02f7fa1307ea3307ea5317ea6317da8327daa337dab337cad347cae347bb0357bb2357bb3367ab5367a"
    "b73779b83779ba3878bc3978bd3977bf3a77c03a76c23b75c43c75c53c74c73d73c83e73ca3e72cc3f71cd4071cf4070"
    "d0416fd2426fd3436ed5446dd6456cd8456cd9466bdb476adc4869de4968df4a68e04c67e24d66e34e65e44f64e55064"
    "e75263e85362e95462ea5661eb5760ec5860ed5a5fee5b5eef5d5ef05f5ef1605df2625df2645cf3655cf4675cf4695c"
    "f56b5cf66c5cf66e5cf7705cf7725cf8745cf8765cf9785df9795df97b5dfa7d5efa7f5efa815ffb835ffb8560fb8761"
    "fc8961fc8a62fc8c63fc8e64fc9065fd9266fd9467fd9668fd9869fd9a6afd9b6bfe9d6cfe9f6dfea16efea36ffea571"
    "fea772fea973feaa74feac76feae77feb078feb27afeb47bfeb67cfeb77efeb97ffebb81febd82febf84fec185fec287"
    "fec488fec68afec88cfeca8dfecc8ffecd90fecf92fed194fed395fed597fed799fed89afdda9cfddc9efddea0fde0a1"
    "fde2a3fde3a5fde5a7fde7a9fde9aafdebacfcecaefceeb0fcf0b2fcf2b4fcf4b6fcf6b8fcf7b9fcf9bbfcfbbdfcfdbf"
)

# What each flag says about the ray (idm.hits); flags describe the ray, hit or miss, so a flagged
# pixel need not show the object: a silhouette ray passes between the offset bounds without meeting
# the inner one, and most such rays miss the surface (765 of 1000 on fig6-spikes at 64x64).
FLAG_MEANINGS = {
    "pole": "the searched segment reached a sphere's pole (v = 0 or 1)",
    "equator": "the ray crossed a sphere's equator inside the shell",
    "seam": "the ray crossed the u seam (u = 0 = 1) inside the shell",
    "axis-plane": "the ray lies in a plane through the axis (u constant or jumping by 1/2)",
    "silhouette": "the ray misses the inner offset bound: it grazes the object's outline, and is painted on "
                  "the background too where it then misses the surface",
    "grazing": "the ray is (nearly) tangent to an offset bound or to the surface",
    "through-axis": "the ray passes through the axis inside the shell (the paper's case i)",
    "inside-shell": "the ray starts inside the shell between the offset bounds",
    "open-end": "the ray met an open end of a cylinder or cone, or a plane's edge",
    "turning-point": "v has an interior extremum along the segment (the paper's case iii)",
    "tangent": "the ray comes within float64's rounding floor of the surface with no provable crossing: "
               "whether it meets the surface there cannot be decided in float64 (the certified reference's class)",
    "budget-exhausted": "the search stopped at its step budget: the result is not reliable",
}


def _lut(name="magma", n=256):
    """(n, 3) uint8 colour table of the colour map ``name`` (magma built in, others from matplotlib)."""
    if name == "magma" and n == 256:
        return np.frombuffer(_MAGMA, dtype=np.uint8).reshape(256, 3).copy()
    from matplotlib import colormaps

    return np.round(colormaps[name](np.linspace(0.0, 1.0, n))[:, :3] * 255).astype(np.uint8)


@dataclass
class Heatmap:
    """A colormapped map: ``rgb`` (H, W, 3) uint8 plus how values map to colours."""

    rgb: np.ndarray
    vmin: float
    vmax: float
    scale: str               # "linear" | "log"
    cmap: str
    unit: str = ""

    def css_gradient(self, stops=9):
        """CSS linear-gradient of the colour map (for the HTML legend bar)."""
        lut = _lut(self.cmap)
        idx = np.linspace(0, len(lut) - 1, stops).astype(int)
        parts = [f"rgb({r},{g},{b}) {100 * k / (stops - 1):.0f}%" for k, (r, g, b) in enumerate(lut[idx])]
        return "linear-gradient(to right, " + ", ".join(parts) + ")"

    def ticks(self, n=5):
        """[(fraction along the bar, value)] for the legend."""
        if self.scale == "log":
            lo, hi = math.log10(self.vmin), math.log10(self.vmax)
            return [(k / (n - 1), 10 ** (lo + (hi - lo) * k / (n - 1))) for k in range(n)]
        return [(k / (n - 1), self.vmin + (self.vmax - self.vmin) * k / (n - 1)) for k in range(n)]


def heatmap(values, scale="auto", cmap="magma", unit="", vmax=None):
    """Colour a (H, W) error map (NaN = undefined, drawn in ``UNDEFINED_RGB``).

    ``scale="auto"`` picks log when the finite values span more than 3 decades
    (errors usually do: tiny in the interior, large at a few silhouettes), with
    the range [max / 1e4, max]; linear maps span [0, max].
    """
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    vals = v[finite]
    top = float(vals.max()) if vals.size else 0.0
    if vmax is not None:
        top = float(vmax)
    positive = vals[vals > 0]
    if scale == "auto":
        scale = "log" if positive.size and top > 0 and top / max(float(positive.min()), 1e-300) > 1e3 else "linear"
    lut = _lut(cmap)
    if scale == "log" and top > 0:
        lo = top * 1e-4
        x = (np.log10(np.clip(v, lo, top)) - math.log10(lo)) / (math.log10(top) - math.log10(lo))
        vmin = lo
    else:
        scale = "linear"
        vmin = 0.0
        span = top if top > 0 else 1.0
        x = np.clip(v, 0.0, span) / span
        top = span if top > 0 else 1.0
    idx = np.round(np.nan_to_num(x, nan=0.0) * (len(lut) - 1)).astype(int)
    rgb = lut[idx]
    rgb[~finite] = UNDEFINED_RGB
    return Heatmap(rgb=rgb, vmin=vmin, vmax=top, scale=scale, cmap=cmap, unit=unit)


LEGEND_FONT_PX = 13
"""Text height of the annotated PNGs (OpenImageIO's built-in DroidSans)."""


def _text_width(text, size=LEGEND_FONT_PX):
    import OpenImageIO as oiio

    roi = oiio.ImageBufAlgo.text_size(text, size)
    return roi.width if roi.defined else int(0.6 * size * len(text))


def write_legend_png(path, hm, title=""):
    """The heatmap with a labelled colour bar, as a standalone PNG: the map (enlarged by a whole
    factor to at least 256 px, pixels kept square), the bar with 5 ticks (top: ``vmax``), the title
    above and the unit and scale below.  Drawn with numpy and OpenImageIO's text (no matplotlib)."""
    import OpenImageIO as oiio

    from .html import fmt

    H, W = hm.rgb.shape[:2]
    f = max(1, -(-256 // max(H, W)))                    # whole-number enlargement, at least 256 px
    img = np.repeat(np.repeat(hm.rgb, f, axis=0), f, axis=1)
    ih, iw = img.shape[:2]
    fs, pad, bar_w = LEGEND_FONT_PX, 10, 16
    ticks = [(frac, fmt(v, 3)) for frac, v in hm.ticks(5)]
    caption = f"{hm.unit or '—'} · {hm.scale} scale" + (" (below the bottom: drawn at it)" if hm.scale == "log" else "")
    label_w = max(_text_width(t) for _, t in ticks)
    top = pad + (fs + 8 if title else 0)
    width = max(pad + iw + pad + bar_w + 6 + label_w + pad, pad + _text_width(title) + pad, pad + _text_width(caption) + pad)
    height = top + ih + 8 + fs + pad
    canvas = np.full((height, width, 3), 255, np.uint8)
    canvas[top:top + ih, pad:pad + iw] = img
    bx = pad + iw + pad
    lut = _lut(hm.cmap)
    rows = lut[np.round(np.linspace(len(lut) - 1, 0, ih)).astype(int)]          # top row: vmax
    canvas[top:top + ih, bx:bx + bar_w] = rows[:, None, :]
    canvas[top:top + ih, bx - 1] = canvas[top:top + ih, bx + bar_w] = 0         # the bar's frame
    canvas[top - 1, bx - 1:bx + bar_w + 1] = canvas[top + ih, bx - 1:bx + bar_w + 1] = 0
    for frac, _ in ticks:
        y = top + round((1.0 - frac) * (ih - 1))
        canvas[y, bx + bar_w:bx + bar_w + 4] = 0                                # tick marks
    buf = oiio.ImageBuf(canvas)
    black = (0.0, 0.0, 0.0)
    if title:
        oiio.ImageBufAlgo.render_text(buf, pad, pad + fs, title, fs, "", black)
    for frac, text in ticks:
        y = top + round((1.0 - frac) * (ih - 1))
        oiio.ImageBufAlgo.render_text(buf, bx + bar_w + 6, min(max(y + fs // 2 - 1, top + fs - 2), top + ih + fs // 2),
                                      text, fs, "", black)
    oiio.ImageBufAlgo.render_text(buf, pad, top + ih + 6 + fs, caption, fs, "", black)
    _ensure_parent(path)
    if not buf.write(os.fspath(path)):
        raise OSError(f"cannot write {path}: {buf.geterror()}")
    return Path(path)


# --------------------------------------------------------------------------- categorical maps

UNCERTAIN_COLOURS = {"hit unproven": (230, 60, 60), "shadow unproven": (250, 170, 40),
                     "tangent (float64 cannot decide)": (120, 200, 120)}
"""Colours of the reference's unproven and tangent pixels over its dimmed image."""


def coverage_image(test_hit, ref_hit):
    """(H, W, 3) uint8: both / test only / reference only / neither."""
    out = np.zeros(test_hit.shape + (3,), np.uint8)
    out[test_hit & ref_hit] = COVERAGE_COLOURS["both"]
    out[test_hit & ~ref_hit] = COVERAGE_COLOURS["test only"]
    out[~test_hit & ref_hit] = COVERAGE_COLOURS["reference only"]
    return out


def shadow_image(test_shadow, ref_shadow, both_hit):
    """(H, W, 3) uint8 for one light: agreement and the two kinds of mismatch."""
    out = np.zeros(both_hit.shape + (3,), np.uint8)
    b = both_hit
    out[b & ~test_shadow & ~ref_shadow] = SHADOW_COLOURS["lit in both"]
    out[b & test_shadow & ref_shadow] = SHADOW_COLOURS["shadow in both"]
    out[b & test_shadow & ~ref_shadow] = SHADOW_COLOURS["shadow in test only"]
    out[b & ~test_shadow & ref_shadow] = SHADOW_COLOURS["shadow in reference only"]
    return out


def flag_overlay(flags, preview_rgb):
    """Flags painted over a darkened grey copy of the preview; returns (rgb, counts per flag name)."""
    flags = np.asarray(flags, np.uint32)
    grey = preview_rgb.astype(np.float64).mean(axis=-1, keepdims=True) * 0.35
    out = np.repeat(grey, 3, axis=-1).astype(np.uint8)
    counts = {}
    for bit, name in sorted(FLAG_NAMES.items()):           # higher bits paint last
        sel = (flags & np.uint32(bit)) != 0
        n = int(sel.sum())
        if n:
            counts[name] = n
            out[sel] = FLAG_COLOURS.get(name, (255, 255, 255))
    return out, counts


# --------------------------------------------------------------------------- comparison images

def write_comparison_images(cmp, folder, prefix=""):
    """Every error map of a Comparison as ``<prefix><name>.exr`` (float) and
    ``<prefix><name>.png`` (heatmap with legend); returns the paths."""
    from ..metrics import METRICS

    folder = Path(folder)
    written = []
    for name, values in cmp.maps.items():
        label, unit, _ = METRICS.get(name, (name, "", ""))
        written.append(write_exr(folder / f"{prefix}{name}.exr", values))
        hm = heatmap(values, unit=unit)
        written.append(write_legend_png(folder / f"{prefix}{name}.png", hm, title=label))
    written.append(write_png(folder / f"{prefix}coverage_mismatch.png",
                             coverage_image(cmp.masks["test_hit"], cmp.masks["ref_hit"])))
    return written
