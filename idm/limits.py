"""Memory limits checked up front, from the scene alone, before any heavy work.

Every engine's big structures have sizes known from the scene's numbers: the texture
(H x W samples, times its tiles), its min-max pyramid, the reference mesh at the chosen
density (grid lines per axis from the texture size and k), and the per-pixel arrays of the
frames (camera resolution).  ``check(estimate, what, knob)`` compares an estimate with the
budget and raises ``MemoryLimitError`` (a ``ValueError``: one line, exit 2 from the CLI)
naming the estimate, the budget and the knob that lowers it, instead of a MemoryError
traceback (or a SIGSEGV from a native library) minutes later.

The budget is ``DEFAULT_FRACTION`` of the machine's physical memory unless set with
``set_memory_limit`` (the CLI's ``--memory-limit``) or the ``IDM_MEMORY_LIMIT`` environment
variable (bytes, or a number with a K/M/G/T suffix, powers of 1024).

The per-item byte counts below are estimates from the arrays each engine allocates (named
in each constant's docstring); they err on the high side, so a refusal is never a
borderline call on a few percent.
"""

from __future__ import annotations

import math
import os
import re

DEFAULT_FRACTION = 0.5
"""Share of the machine's physical memory one command may plan to use (the machine may be shared)."""

TEXTURE_SAMPLE_BYTES = 8 * 3 + 2 * 8 * 4 // 3 * 2 + 8 * 2
"""Bytes per texture sample over the engines' lifetime: the float64 samples, heights and a tiled
copy (3 x 8), the cell bounds lo/hi and their min-max pyramid (2 x 8, times 4/3 for the levels,
twice: the paper's and minmax's), and the reconstruction's temporaries (2 x 8)."""

IMAGE_SAMPLE_BYTES = 4 + 8 + 8
"""Bytes per pixel while an image file is decoded: float32 from OpenImageIO, float64, flipped copy."""

PIXEL_BYTES = 1024
"""Bytes per camera pixel for one ``run`` of a scene: three Frames (IDM, reference, bump) of
~150 bytes (t, position, two normals, uv, height, object id, flags, steps, image), the camera
rays (48), the comparison's ~20 float64 maps and masks (~200), the report's PNG/EXR images and
the inspector's packed arrays (~150), with room for the renderers' temporaries."""

MESH_TRIANGLE_BYTES = 120
"""Bytes per reference-mesh triangle: float64 vertices, uv and height (about 1/2 vertex per
triangle: 24 + 16 + 8), int32 faces (12, shared with Embree), Embree's float32 vertices and
compact BVH (~44 measured, ``reference_mesh.embree``) and the bound and hit temporaries
(whole-process peak less the runtime, rays and Hits: ~100 bytes a triangle on fig6-spikes)."""

_UNITS = {"": 1, "b": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}
_limit = None


class MemoryLimitError(ValueError):
    """The scene would need more memory than the budget allows (the scene loader adds its file
    and key; the CLI prints it as one line, exit 2)."""


def parse_size(text):
    """Bytes from '123', '1.5G', '800M', '64k' (powers of 1024); ValueError if not a positive size."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([kmgt]?)i?b?\s*", str(text), re.IGNORECASE)
    if not m:
        raise ValueError(f"expected a size in bytes such as 8G, 512M or 1000000, got {text!r}")
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not (math.isfinite(value) and value >= 1):
        raise ValueError(f"expected a positive size, got {text!r}")
    return int(value)


def physical_memory():
    """The machine's physical memory in bytes (None where unknown)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def set_memory_limit(limit):
    """Set the budget in bytes (int, or a size string); None restores the default."""
    global _limit
    _limit = None if limit is None else (parse_size(limit) if isinstance(limit, str) else int(limit))


def memory_limit():
    """The budget in bytes: ``set_memory_limit``'s, else ``$IDM_MEMORY_LIMIT``, else
    ``DEFAULT_FRACTION`` of physical memory (16 GiB where that is unknown)."""
    if _limit is not None:
        return _limit
    env = os.environ.get("IDM_MEMORY_LIMIT")
    if env:
        try:
            return parse_size(env)
        except ValueError as exc:
            raise MemoryLimitError(f"$IDM_MEMORY_LIMIT: {exc}") from None
    total = physical_memory()
    return int(DEFAULT_FRACTION * total) if total else 16 << 30


def human(n):
    """Bytes as a short text ('12.3 GiB')."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} EiB"


def check(estimate, what, knob):
    """Raise MemoryLimitError if ``estimate`` bytes exceed the budget.

    what : the structure and where it comes from ('<scene>: objects[0].displacement: texture 20000 x 20000')
    knob : what to change ('a smaller params.size', '--resolution') — --memory-limit is always added
    """
    limit = memory_limit()
    if not estimate <= limit:
        raise MemoryLimitError(f"{what} needs about {human(estimate)} of memory, more than the limit of "
                               f"{human(limit)}; use {knob}, or raise --memory-limit (IDM_MEMORY_LIMIT)")


def texture_bytes(height, width, tiles=(1, 1)):
    """Estimated bytes of one object's texture and its engine structures."""
    return float(height) * float(width) * tiles[0] * tiles[1] * TEXTURE_SAMPLE_BYTES


def pixel_bytes(width, height):
    """Estimated bytes of the per-pixel arrays of one run of a scene at ``width x height``."""
    return float(width) * float(height) * PIXEL_BYTES
