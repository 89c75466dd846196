"""The paper's figures and claims, reproduced (``idm-harness figures``).

* ``panels`` — one panel per row of the paper's figures (1-2, 3a/3b/6b, 6a, 9-12,
  13-14, 15-16): scenes, pictures in the paper's pairing, comparisons against the
  reference mesh;
* ``claims`` — each claim of the paper quoted and measured, with a verdict;
* ``normals`` — the closed forms the normal claims rest on (the exact normal of a
  displaced sphere against Blinn's, the cube texture's exact normal);
* ``gallery`` — the report (``build_gallery``);
* ``common`` — the panel model, the render context and image helpers.
"""

from .claims import CLAIMS
from .common import Context
from .gallery import build_gallery, figure_labels, select
from .panels import PANELS

__all__ = ["CLAIMS", "Context", "PANELS", "build_gallery", "figure_labels", "select"]
