"""Height textures and their reconstructions: the numpy model and its numba twin.

* ``textures`` -- ``HeightTexture`` (samples, scale, offset, tiling, bounds), the
  built-in generators and the image reader.
* ``reconstruction`` -- bilinear, midpoint4 and bicubic reconstruction with analytic
  partial derivatives, and conservative per-cell bounds (numpy, vectorised).
* ``_kernels`` -- the same formulas in numba (private), shared read-only by every
  search method and the render kernels; tested against ``reconstruction``.
"""

from .reconstruction import INTERPOLATIONS, cell_bounds, reconstruct
from .textures import GENERATORS, HeightTexture, TextureError, generate, read_image

__all__ = ["GENERATORS", "INTERPOLATIONS", "HeightTexture", "TextureError", "cell_bounds", "generate",
           "read_image", "reconstruct"]
