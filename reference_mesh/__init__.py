"""reference_mesh: the ground truth, a dense displaced triangle mesh ray-cast with Embree (``docs/reference-mesh.md``).

Public API (``docs/design.md``, Python API)::

    mesh  = reference_mesh.build(scene, subdivisions=k)        # or dicing_rate=px, or tolerance=eps
    hits  = reference_mesh.intersect(scene, origins, directions, subdivisions=k, mesh=None, refine=False)
    frame = reference_mesh.render(scene, subdivisions=k, refine=False)   # idm.Frame with stats

Where things live: ``grid`` chooses the (u, v) grid lines, ``tessellate`` builds
the meshes on them (``adaptive`` to a tolerance, crack-free), ``embree`` ray-casts
them in float32, ``trace`` rebuilds hits in float64 and renders, ``refine``
refines them on the exact surface with a proven per-ray bound (``refine=True``,
the harness's default), ``tolerances`` holds every error bound and offset with
its derivation (measurements: ``python -m harness.measure.reference_accuracy``,
``harness.measure.dicing_bench``, ``harness.measure.mesh_bench``).
Nothing here uses idm's intersection
code; only its scene model, surfaces, reconstruction and shading.
"""

from .grid import axis_grid_lines, object_grid_lines
from .meshset import MeshSet, build
from .tessellate import ObjectMesh, tessellate
from .trace import DEFAULT_SUBDIVISIONS, intersect, render

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_SUBDIVISIONS", "MeshSet", "ObjectMesh", "axis_grid_lines", "build", "intersect",
    "object_grid_lines", "render", "tessellate",
]
