"""Image files of a report, all written with OpenImageIO.

* ``write_exr`` — float EXR (linear images, error maps; NaN kept as NaN).
* ``write_png`` — 8-bit PNG from uint8 or [0, 1] float arrays.
* ``Heatmap`` — a colormapped error map at one pixel per pixel (so the report's
  pixel inspector can map mouse positions 1:1), with its scale (linear or log),
  range and the colour stops the HTML legend draws; ``write_legend_png`` renders
  the same map with a labelled colour bar (matplotlib, Agg) for use outside the
  report.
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
    "budget-exhausted": (255, 255, 255),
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

def _lut(name="magma", n=256):
    """(n, 3) uint8 colour table from matplotlib's colormap ``name``."""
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


def write_legend_png(path, hm, title=""):
    """The heatmap with a labelled colour bar, as a standalone PNG (written by OpenImageIO)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib import colors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    H, W = hm.rgb.shape[:2]
    aspect = W / H
    fig = Figure(figsize=(4.0 * min(aspect, 2.0) + 1.2, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.04, 0.08, 0.7, 0.82])
    ax.imshow(hm.rgb, interpolation="nearest")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    norm = colors.LogNorm(hm.vmin, hm.vmax) if hm.scale == "log" else colors.Normalize(hm.vmin, hm.vmax)
    cax = fig.add_axes([0.8, 0.1, 0.04, 0.78])
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable

    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=colormaps[hm.cmap]), cax=cax)
    cb.set_label(hm.unit, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return write_png(path, rgba[..., :3])


# --------------------------------------------------------------------------- categorical maps

UNCERTAIN_COLOURS = {"hit unproven": (230, 60, 60), "shadow unproven": (250, 170, 40)}
"""Colours of the reference's unproven pixels over its dimmed image."""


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
