"""Height textures: built-in generators, image files, and the ``HeightTexture`` type.

Generators return sample arrays ``A[i, j]`` (row 0 at v = 0, the bottom).  Each
takes ``size = [W, H]`` and its own parameters; unknown parameters are errors.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import limits
from .reconstruction import INTERPOLATIONS, cell_bounds, reconstruct


class TextureError(ValueError):
    """A generator or file problem; the scene loader adds the file and key."""


def _size(params, default):
    size = params.get("size", default)
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in size)
            or min(size) < 1):
        raise TextureError(f"params.size: expected [W, H] positive integers, got {size!r}")
    W, H = int(size[0]), int(size[1])
    limits.check(limits.texture_bytes(H, W), f"a generated texture of {W} x {H} samples", "a smaller params.size")
    return W, H


def _num(params, key, default):
    val = params.get(key, default)
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
        raise TextureError(f"params.{key}: expected a finite number, got {val!r}")
    return float(val)


def _centres(W, H):
    u = (np.arange(W) + 0.5) / W
    v = (np.arange(H) + 0.5) / H
    return np.meshgrid(u, v)          # (H, W) each


def gen_constant(params):
    W, H = _size(params, [8, 4])
    return np.full((H, W), _num(params, "value", 0.0))


def gen_spike(params):
    """One spike per tile (Figures 1-3, 6): zero everywhere, ``height`` at the centre sample."""
    W, H = _size(params, [8, 8])
    A = np.zeros((H, W))
    A[H // 2, W // 2] = _num(params, "height", 1.0)
    return A


def _cube_heights(params):
    W, H = _size(params, [800, 400])
    h = _num(params, "half_size", 0.62)
    R = _num(params, "radius", 1.0)
    if h <= 0 or R <= 0:
        raise TextureError("params.half_size/radius: expected positive numbers")
    u, v = _centres(W, H)
    phi, theta = 2 * np.pi * u, np.pi * (v - 0.5)
    d = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)])
    return h / np.max(np.abs(d), axis=0) - R


def gen_cube(params):
    """Figure 13: heights reverse-engineered from a cube of half size ``half_size``
    around a sphere of radius ``radius``: T = h / max(|d_x|, |d_y|, |d_z|) - R."""
    return _cube_heights(params)


def gen_cube_int(params):
    """Figure 15: the cube heights truncated to whole multiples of ``unit`` (object
    units, default 0.05), i.e. integers in that unit, stored back in object units."""
    unit = _num(params, "unit", 0.05)
    if unit <= 0:
        raise TextureError("params.unit: expected a positive number")
    p = {k: v for k, v in params.items() if k != "unit"}
    return np.trunc(_cube_heights(p) / unit) * unit


def gen_noise(params):
    """Seeded value noise: uniform samples in [0, 1], optionally smoothed by
    ``smooth`` passes of a 3x3 box filter (wrapping in u, clamping in v) and
    rescaled back to [0, 1]."""
    W, H = _size(params, [64, 32])
    seed = params.get("seed", 0)
    smooth = params.get("smooth", 0)
    for key, val in (("seed", seed), ("smooth", smooth)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 0:
            raise TextureError(f"params.{key}: expected a non-negative integer, got {val!r}")
    A = np.random.default_rng(seed).random((H, W))
    for _ in range(smooth):
        P = np.pad(A, ((1, 1), (0, 0)), mode="edge")
        P = np.pad(P, ((0, 0), (1, 1)), mode="wrap")
        A = sum(P[a:a + H, b:b + W] for a in range(3) for b in range(3)) / 9.0
    if smooth:
        lo, hi = A.min(), A.max()
        A = (A - lo) / (hi - lo) if hi > lo else np.zeros_like(A)
    return A


def gen_linear(params):
    """a*u + b*v + c at the sample centres."""
    W, H = _size(params, [8, 8])
    u, v = _centres(W, H)
    return _num(params, "a", 0.0) * u + _num(params, "b", 0.0) * v + _num(params, "c", 0.0)


def gen_bilinear(params):
    """a*u + b*v + c*u*v + d at the sample centres."""
    W, H = _size(params, [8, 8])
    u, v = _centres(W, H)
    return (_num(params, "a", 0.0) * u + _num(params, "b", 0.0) * v
            + _num(params, "c", 0.0) * u * v + _num(params, "d", 0.0))


GENERATORS = {
    "constant": (gen_constant, {"size", "value"}),
    "spike": (gen_spike, {"size", "height"}),
    "cube": (gen_cube, {"size", "half_size", "radius"}),
    "cube-int": (gen_cube_int, {"size", "half_size", "radius", "unit"}),
    "noise": (gen_noise, {"size", "seed", "smooth"}),
    "linear": (gen_linear, {"size", "a", "b", "c"}),
    "bilinear": (gen_bilinear, {"size", "a", "b", "c", "d"}),
}


def generate(name, params):
    fn, allowed = GENERATORS[name]
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise TextureError(f"params.{unknown[0]}: unknown parameter for generator {name!r} "
                           f"(expected some of {sorted(allowed)})")
    return fn(params)


def _one_line(text):
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    return "; ".join(dict.fromkeys(lines)) or "unknown error"


@contextmanager
def _native_stderr():
    """Capture what native code (libpng, libjpeg ...) writes to file descriptor 2 while the block
    runs, so a corrupt file gives one error line of ours instead of a stray library line; yields a
    callable returning the captured text."""
    import os
    import sys
    import tempfile

    captured = {"text": ""}
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except OSError:                     # no usable fd 2: nothing to capture
        yield lambda: captured["text"]
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lambda: captured["text"]
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured["text"] = tmp.read().decode("utf-8", "replace")


def read_image(path):
    """First channel of an image file as float64, row 0 = bottom row of the image.

    Integer formats are normalised to [0, 1] by OpenImageIO's conversion to float
    (8-bit / 255, 16-bit / 65535); float formats keep their values.
    """
    import OpenImageIO as oiio

    path = Path(path)
    if not path.is_file():
        raise TextureError(f"texture file {str(path)!r} does not exist")
    with _native_stderr() as said:
        inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise TextureError(f"texture file {str(path)!r} cannot be read: {_one_line(oiio.geterror() or said())}")
    try:
        spec = inp.spec()
        if spec.width < 1 or spec.height < 1:
            raise TextureError(f"texture file {str(path)!r} has no pixels ({spec.width} x {spec.height})")
        # from the header, before decoding a pixel
        limits.check(float(spec.width) * spec.height * limits.IMAGE_SAMPLE_BYTES
                     + limits.texture_bytes(spec.height, spec.width),
                     f"texture file {str(path)!r} ({spec.width} x {spec.height} pixels)", "a smaller image")
        with _native_stderr() as said:
            pixels = inp.read_image(0, 0, 0, 1, oiio.FLOAT)
        if pixels is None:
            raise TextureError(f"texture file {str(path)!r} cannot be decoded: "
                               f"{_one_line(inp.geterror() or oiio.geterror() or said())}")
    finally:
        inp.close()
    A = np.asarray(pixels, dtype=np.float64).reshape(spec.height, spec.width)
    return np.ascontiguousarray(A[::-1])


@dataclass
class HeightTexture:
    """Samples plus reconstruction: T(u, v) = scale * A(u, v) + offset (object units).

    ``samples`` are the raw (tiled) samples; ``heights`` = scale * samples + offset
    are what every engine uses (the reconstructions are linear in the samples, so
    reconstructing ``heights`` equals scale * reconstruct(samples) + offset).
    """

    samples: np.ndarray
    scale: float = 1.0
    offset: float = 0.0
    interpolation: str = "bilinear"
    periodic_u: bool = True
    source: str = "constant"
    _bounds: tuple | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.interpolation not in INTERPOLATIONS:
            raise TextureError(f"interpolation: expected one of {list(INTERPOLATIONS)}, "
                               f"got {self.interpolation!r}")
        self.samples = np.ascontiguousarray(self.samples, dtype=np.float64)
        if self.samples.ndim != 2 or min(self.samples.shape) < 1:
            raise TextureError(f"texture: expected a 2-D array of samples, got shape {self.samples.shape}")
        if not np.all(np.isfinite(self.samples)):
            raise TextureError("texture: heights must be finite (found NaN or inf)")
        self.heights = np.ascontiguousarray(self.scale * self.samples + self.offset)

    def __repr__(self):
        H, W = self.shape
        lo, hi = float(self.heights.min()), float(self.heights.max())
        return (f"HeightTexture({self.source!r}, {W}x{H} samples, heights [{lo:.6g}, {hi:.6g}], "
                f"scale={self.scale:g}, offset={self.offset:g}, interpolation={self.interpolation!r}, "
                f"periodic_u={self.periodic_u})")

    @property
    def shape(self):
        """(H, W): rows (v) by columns (u)."""
        return self.heights.shape

    @property
    def nbytes(self):
        return self.heights.nbytes

    def evaluate(self, u, v):
        """T, dT/du, dT/dv at (u, v) in object units."""
        return reconstruct(self.heights, u, v, self.interpolation, self.periodic_u)

    def __call__(self, u, v):
        return self.evaluate(u, v)[0]

    def cell_bounds(self):
        """Per-cell (lo, hi) of T, valid for the reconstruction (see reconstruction.cell_bounds)."""
        return cell_bounds(self.heights, self.interpolation, self.periodic_u)

    def bounds(self):
        """(T_min, T_max) over the whole surface, valid for the reconstruction."""
        if self._bounds is None:
            lo, hi = self.cell_bounds()
            self._bounds = (float(lo.min()), float(hi.max()))
        return self._bounds

    def texel_size(self):
        """(du, dv): one texel interval in u and v."""
        H, W = self.shape
        return 1.0 / W, 1.0 / H
