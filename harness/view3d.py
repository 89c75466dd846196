"""The 3D view of a scene page: the reference mesh coloured by IDM's error and by the bound.

``make_view(result)`` builds it once, after the renders and before the report (which only
writes it: ``View3D.write``).

``View3D.write(folder)`` writes

* ``reference.vtp`` — the reference mesh of every object (ParaView / pyvista can
  open it) with point data ``attributable_error_texels`` (max over the pixels
  whose reference hit lies nearest that vertex of max(0, |P_idm - P_ref| -
  bound) / texel, NaN where no pixel lands), ``reference_bound`` (the proven
  bound of those pixels, world units), ``object_id``, and cell data
  ``triangle_bound`` (the certified distance of each triangle to the exact
  surface, ``reference_mesh.tolerances.triangle_bounds``);
* ``view_error.png`` and ``view_bound.png`` — off-screen pyvista renders from
  the scene's camera, coloured by log10 of those two fields (zero: the lowest
  colour; grey: no pixel).

The mesh is the reference's at k = 1 (one vertex per grid line of the crease
lattice); an object whose k = 1 mesh exceeds ``MAX_VIEW_TRIANGLES`` is shown on a
coarser display grid of the exact surface (same data, no triangle bound).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass

import numpy as np

MAX_VIEW_TRIANGLES = 400_000
"""Largest mesh (triangles, all objects) written to the .vtp file; beyond it a display grid is used."""

DISPLAY_GRID = (512, 256)
"""(u, v) grid of the display mesh for objects whose reference mesh is too large."""

VIEW_SIZE = (480, 480)

ZERO_FLOOR = 1e-12
"""Where a zero is drawn on the log colour scale (the bottom colour), unless smaller values exist."""


def _object_mesh(scene, index, budget):
    """(vertices, faces, u_lines, v_lines, triangle bound or None) for one object."""
    from reference_mesh import object_grid_lines, tessellate

    obj = scene.objects[index]
    u_lines, v_lines = object_grid_lines(obj, 1)
    if 2 * (len(u_lines) - 1) * (len(v_lines) - 1) <= budget:
        m = tessellate(obj, u_lines, v_lines, object_id=index)
        return m.vertices, m.faces, m.u_lines, m.v_lines, m.bound
    u_lines = np.linspace(0.0, 1.0, DISPLAY_GRID[0] + 1)
    v_lines = np.linspace(0.0, 1.0, DISPLAY_GRID[1] + 1)
    uu, vv = np.meshgrid(u_lines, v_lines)
    u, v = uu.ravel(), vv.ravel()
    T = obj.texture(np.mod(u, 1.0) if obj.surface.periodic_u else u, v)
    vertices = obj.transform.to_world(obj.surface.displaced(np.mod(u, 1.0), v, T))
    nu = len(u_lines)
    idx = np.arange(len(u)).reshape(len(v_lines), nu)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return vertices, faces, u_lines, v_lines, None


def _nearest(lines, x):
    i = np.clip(np.searchsorted(lines, x), 1, len(lines) - 1)
    return np.where(np.abs(lines[i] - x) < np.abs(x - lines[i - 1]), i, i - 1)


def build_polydata(result):
    """The pyvista PolyData of the view (see the module docstring)."""
    import pyvista as pv

    scene, cmp = result.scene, result.comparison
    ref = result.frames["reference"]
    err = cmp.maps["position_error_attributable_texels"]
    bound = np.asarray(ref.bound, np.float64)
    judged = np.asarray(ref.hit, bool) & ~np.asarray(ref.uncertain, bool)
    total = sum(2 * (W + 1) * (H + 1) for H, W in (o.texture.shape for o in scene.objects))
    budget = MAX_VIEW_TRIANGLES if total <= MAX_VIEW_TRIANGLES else 0
    points, faces, point_err, point_bound, cell_bound, oid = [], [], [], [], [], []
    offset = 0
    for k in range(len(scene.objects)):
        vertices, f, u_lines, v_lines, tri_bound = _object_mesh(scene, k, budget)
        e = np.full(len(vertices), np.nan)
        b = np.full(len(vertices), np.nan)
        sel = judged & (ref.object_id == k)
        if np.any(sel):
            uv = ref.uv[sel]
            vi = _nearest(v_lines, uv[:, 1]) * len(u_lines) + _nearest(u_lines, uv[:, 0])
            ev = err[sel]
            ok = np.isfinite(ev)
            np.fmax.at(e, vi[ok], ev[ok])
            np.fmax.at(b, vi, bound[sel])
        points.append(vertices)
        faces.append(f + offset)
        point_err.append(e)
        point_bound.append(b)
        cell_bound.append(np.full(len(f), np.nan) if tri_bound is None else tri_bound)
        oid.append(np.full(len(vertices), k, np.int32))
        offset += len(vertices)
    f = np.concatenate(faces).astype(np.int64)
    cells = np.column_stack([np.full(len(f), 3, np.int64), f]).ravel()
    poly = pv.PolyData(np.concatenate(points), cells)
    poly.point_data["attributable_error_texels"] = np.concatenate(point_err)
    poly.point_data["reference_bound"] = np.concatenate(point_bound)
    poly.point_data["object_id"] = np.concatenate(oid)
    poly.cell_data["triangle_bound"] = np.concatenate(cell_bound)
    return poly


def _render(poly, field, title, camera):
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkLogger

    # VTK tries an X display first and logs its failure before rendering off-screen: quiet
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    pv.OFF_SCREEN = True
    values = np.asarray(poly.point_data[field], np.float64)
    positive = values[np.isfinite(values) & (values > 0)]
    floor = float(positive.min()) if positive.size else ZERO_FLOOR
    with np.errstate(divide="ignore", invalid="ignore"):
        # a zero (an error inside the bound) gets the scale's lowest colour, NaN (no pixel) grey
        logv = np.where(np.isfinite(values), np.log10(np.maximum(values, min(floor, ZERO_FLOOR))), np.nan)
    finite = logv[np.isfinite(logv)]
    shown = poly.copy()
    shown.point_data["log10"] = logv
    plotter = pv.Plotter(off_screen=True, window_size=VIEW_SIZE)
    lo = float(finite.min()) if finite.size else math.log10(ZERO_FLOOR)
    hi = float(finite.max()) if finite.size else lo
    plotter.add_mesh(shown, scalars="log10", cmap="magma", nan_color="lightgray", show_scalar_bar=True,
                     scalar_bar_args={"title": "\n".join(textwrap.wrap(f"log10 {title}", 16)) + "\n", "vertical": True, "position_x": 0.8,
                                      "position_y": 0.1, "width": 0.07, "height": 0.75, "title_font_size": 13,
                                      "label_font_size": 12, "fmt": "%.1f", "n_labels": 5},
                     clim=(lo, max(hi, lo + 1e-6)))
    plotter.camera_position = [tuple(camera.eye), tuple(camera.look_at), tuple(camera.up)]
    plotter.camera.view_angle = camera.fov_y_deg
    image = plotter.screenshot(return_img=True)
    plotter.close()
    return image


@dataclass
class View3D:
    """The view of one scene: the mesh with its fields, and the two renders of it."""

    polydata: object
    images: dict                      # file name -> (H, W, 3) uint8

    def write(self, folder):
        """Write reference.vtp and the PNGs into ``folder``; returns their names."""
        from .report.images import write_png

        folder.mkdir(parents=True, exist_ok=True)
        # LZ4 (VTK XML reads it, ParaView too): 4x faster to write than zlib here, 2x the size
        self.polydata.save(str(folder / "reference.vtp"), compression="lz4")
        for name, image in self.images.items():
            write_png(folder / name, image)
        return ["reference.vtp", *self.images]


def make_view(result):
    """The 3D view of a ``harness.runner.SceneResult`` (see the module docstring)."""
    poly = build_polydata(result)
    cam = result.scene.camera
    return View3D(poly, {
        "view_error.png": _render(poly, "attributable_error_texels", "attributable error (texels)", cam),
        "view_bound.png": _render(poly, "reference_bound", "reference bound (world)", cam)})
