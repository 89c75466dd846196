"""Dense displaced triangle meshes of the scene's objects (``docs/reference-mesh.md``).

``tessellate(obj, u_lines, v_lines)`` turns one object and a tensor grid of
(u, v) lines into a mesh whose vertices are the exact displaced points
``P(u, v) = S + T N`` (float64, world space) and whose edges follow the
reconstruction's creases; ``meshset.build(scene, subdivisions=k)`` does it for every
object of a scene.

Triangulation
-------------
* ``bilinear`` and ``bicubic``: two triangles per grid cell, split along the
  cell's (u0, v0)-(u1, v1) diagonal.  The texel edges are grid lines, so no
  triangle straddles a crease.
* ``midpoint4``: the texel diagonals are creases too.  A grid cell that one
  diagonal crosses corner to corner is split along it; a cell that holds the
  texel's mid-point (where both diagonals cross) is fanned from that point: 4
  triangles when it is inside the cell (k = 1 gives the paper's 4 triangles per
  texel, and so does the centre cell for any odd k), 3 when it lies on the
  cell's edge (the seam or a domain edge cuts the centre cell for odd k).
  Grid lines that would put a diagonal across a cell any other way are refused.

Seams and poles
---------------
Vertices on the seam of a periodic surface exist twice, at u = 0 and u = 1,
with bit-identical positions (both are evaluated at u mod 1 = 0), so uv never
wraps inside a triangle and the mesh has no crack at the seam.  The sphere's
pole rows (v = 0, 1) keep one vertex per u grid line: they all lie on the axis
(at different heights where T varies along the pole row, which is what the
contract's surface does).  The triangles of the pole rows that have two pole
vertices are degenerate (zero area, or a sliver along the axis); they are kept,
so every object's mesh is a plain tensor grid: Embree never reports a hit on a
zero-area triangle (its determinant is zero), and keeping them costs one
triangle in 2 (nv - 1) nu.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idm.surfaces import Sphere

from .tolerances import triangle_bounds

VERTEX_CHUNK = 1 << 18
"""Vertices evaluated per batch (bounds the temporaries of the surface evaluation)."""

GRID_TOLERANCE = 1e-9
"""Texel units: how far a grid vertex may lie from a crease and still be on it (grid lines are
computed in float64 from exact multiples of 1/(2k) texel, good to ~1e-16 W)."""


@dataclass(eq=False)
class ObjectMesh:
    """The mesh of one scene object.

    Attributes
    ----------
    vertices : (n, 3) float64
        World positions, exact P(u, v).
    faces : (m, 3) int32
        Vertex indices, counter-clockwise in (u, v) (so the winding normal is along
        P_u x P_v in the local frame).
    uv : (n, 2) float64
        Surface parameters of each vertex (unwrapped: seam vertices exist at u = 0 and u = 1).
    height : (n,) float64
        T at each vertex.
    u_lines, v_lines : (nu,), (nv,) float64
        The grid lines the mesh was built on.
    object_id : int
        Index of the object in ``scene.objects``.
    bound : (m,) float64
        Certified two-sided distance of each triangle to the exact displaced surface over
        its (u, v) patch, world units (``tolerances.triangle_bounds``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    height: np.ndarray
    u_lines: np.ndarray
    v_lines: np.ndarray
    object_id: int
    bound: np.ndarray | None = None

    @property
    def n_triangles(self):
        return len(self.faces)

    @property
    def nbytes(self):
        """Bytes of the mesh arrays (vertices, faces, uv, height)."""
        extra = self.bound.nbytes if self.bound is not None else 0
        return self.vertices.nbytes + self.faces.nbytes + self.uv.nbytes + self.height.nbytes + extra

    @property
    def max_bound(self):
        """The largest triangle bound (world units), 0.0 for an empty mesh."""
        return float(np.max(self.bound)) if self.bound is not None and len(self.bound) else 0.0

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` (no processing: vertices and faces kept as they are)."""
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False)


def tessellate(obj, u_lines, v_lines, object_id=0, tables=None):
    """Mesh of one object on the tensor grid ``u_lines x v_lines``.

    Parameters
    ----------
    obj : idm.SceneObject
    u_lines, v_lines : (nu,), (nv,) float
        Increasing grid lines in [0, 1], each including 0 and 1 and every crease of the
        reconstruction (sample centres; see module docstring for ``midpoint4``).
    object_id : int
        Stored on the mesh.
    tables : dict, optional
        ``tolerances.texture_derivative_bounds(obj.texture)`` if already computed.

    Returns
    -------
    ObjectMesh
    """
    u_lines = np.asarray(u_lines, dtype=np.float64)
    v_lines = np.asarray(v_lines, dtype=np.float64)
    _check_lines(obj, u_lines, v_lines)
    nu, nv = len(u_lines), len(v_lines)
    index = np.arange(nu * nv, dtype=np.int64).reshape(nv, nu)
    i00, i10 = index[:-1, :-1], index[:-1, 1:]
    i01, i11 = index[1:, :-1], index[1:, 1:]

    uu, vv = np.meshgrid(u_lines, v_lines)
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    if obj.texture.interpolation == "midpoint4":
        faces, centre_uv = _midpoint4_faces(obj, u_lines, v_lines, i00, i10, i01, i11, nu * nv)
        uv = np.concatenate([uv, centre_uv])
    else:
        faces = _two_per_cell(i00.ravel(), i10.ravel(), i01.ravel(), i11.ravel())
    if len(uv) >= np.iinfo(np.int32).max:
        raise ValueError(f"tessellate: {len(uv)} vertices do not fit Embree's int32 indices; "
                         f"use fewer subdivisions")
    vertices, height = _evaluate(obj, uv)
    faces = faces.astype(np.int32)
    bound = triangle_bounds(obj, uv, faces, vertices, tables)
    return ObjectMesh(vertices=vertices, faces=faces, uv=uv, height=height,
                      u_lines=u_lines, v_lines=v_lines, object_id=int(object_id), bound=bound)


def _check_lines(obj, u_lines, v_lines):
    for name, lines in (("u_lines", u_lines), ("v_lines", v_lines)):
        if lines.ndim != 1 or len(lines) < 2:
            raise ValueError(f"{name}: expected a 1-D array of at least 2 grid lines, "
                             f"got shape {lines.shape}")
        if lines[0] != 0.0 or lines[-1] != 1.0 or not np.all(np.diff(lines) > 0):
            raise ValueError(f"{name}: expected increasing grid lines from exactly 0.0 to exactly 1.0")
    H, W = obj.texture.shape
    for name, lines, n in (("u_lines", u_lines, W), ("v_lines", v_lines, H)):
        x = lines * n - 0.5
        centres = np.arange(n, dtype=np.float64)
        pos = np.clip(np.searchsorted(x, centres), 0, len(x) - 1)
        near = np.minimum(np.abs(x[pos] - centres), np.abs(x[np.maximum(pos - 1, 0)] - centres))
        if np.any(near > GRID_TOLERANCE):
            raise ValueError(f"{name}: expected every sample centre (j + 1/2)/{n} among the grid lines "
                             f"(the reconstruction's creases)")


def _two_per_cell(i00, i10, i01, i11):
    """(2n, 3) faces: each cell split along its (u0, v0)-(u1, v1) diagonal, counter-clockwise."""
    return np.concatenate([np.stack([i00, i10, i11], axis=1), np.stack([i00, i11, i01], axis=1)])


def _anti_two_per_cell(i00, i10, i01, i11):
    """(2n, 3) faces: each cell split along its (u1, v0)-(u0, v1) diagonal, counter-clockwise."""
    return np.concatenate([np.stack([i00, i10, i01], axis=1), np.stack([i10, i11, i01], axis=1)])


def _cell_frame(lines, n):
    """Per grid interval: texel cell index and the interval's ends in that cell's local coordinate."""
    x = lines * n - 0.5
    cell = np.floor(0.5 * (x[:-1] + x[1:]))
    return cell, x[:-1] - cell, x[1:] - cell


def _midpoint4_faces(obj, u_lines, v_lines, i00, i10, i01, i11, n_grid):
    """Faces following the texel edges and both texel diagonals, and the uv of the mid-points added."""
    H, W = obj.texture.shape
    tol = GRID_TOLERANCE
    j, f0, f1 = _cell_frame(u_lines, W)          # per column of cells
    i, g0, g1 = _cell_frame(v_lines, H)          # per row of cells
    F0, G0 = np.meshgrid(f0, g0)
    F1, G1 = np.meshgrid(f1, g1)
    J, I = np.meshgrid(j, i)
    # corner signs of the two diagonals: s = g - f (through (0,0)-(1,1)), a = f + g - 1 (through (1,0)-(0,1))
    s = [G0 - F0, G0 - F1, G1 - F0, G1 - F1]     # corners 00, 10, 01, 11
    a = [F0 + G0 - 1, F1 + G0 - 1, F0 + G1 - 1, F1 + G1 - 1]
    main = (np.minimum.reduce(s) < -tol) & (np.maximum.reduce(s) > tol)
    anti = (np.minimum.reduce(a) < -tol) & (np.maximum.reduce(a) > tol)
    on_diag = [(np.abs(s[c]) <= tol) | (np.abs(a[c]) <= tol) for c in range(4)]

    main_only, anti_only, both = main & ~anti, anti & ~main, main & anti
    ok = np.ones(main.shape, bool)
    ok[main_only] = (np.abs(s[0]) <= tol)[main_only] & (np.abs(s[3]) <= tol)[main_only]
    ok[anti_only] = (np.abs(a[1]) <= tol)[anti_only] & (np.abs(a[2]) <= tol)[anti_only]
    # where both cross, the mid-point (1/2, 1/2) must be in the cell (inside it or on one edge)
    edge = {"bottom": np.abs(G0 - 0.5) <= tol, "right": np.abs(F1 - 0.5) <= tol,
            "top": np.abs(G1 - 0.5) <= tol, "left": np.abs(F0 - 0.5) <= tol}
    corner_edges = ((0, ("bottom", "left")), (1, ("bottom", "right")), (2, ("top", "left")),
                    (3, ("top", "right")))
    fan_ok = ((F0 <= 0.5 + tol) & (F1 >= 0.5 - tol) & (G0 <= 0.5 + tol) & (G1 >= 0.5 - tol))
    for c, names in corner_edges:        # a corner off the mid-point's edge must be on a diagonal
        fan_ok &= on_diag[c] | edge[names[0]] | edge[names[1]]
    ok[both] = fan_ok[both]
    if not np.all(ok):
        b, q = np.argwhere(~ok)[0]
        raise ValueError("tessellate: the grid lines do not follow the midpoint4 diagonals (texel "
                         f"diagonals cross grid cell u in [{u_lines[q]:.6g}, {u_lines[q + 1]:.6g}], "
                         f"v in [{v_lines[b]:.6g}, {v_lines[b + 1]:.6g}] other than corner to corner)")

    plain = ~(anti_only | both)
    faces = [_two_per_cell(i00[plain], i10[plain], i01[plain], i11[plain]),
             _anti_two_per_cell(i00[anti_only], i10[anti_only], i01[anti_only], i11[anti_only])]
    centre = n_grid + np.arange(int(np.count_nonzero(both)), dtype=np.int64)
    centre_uv = np.stack([(J[both] + 1.0) / W, (I[both] + 1.0) / H], axis=1)
    boundary = (("bottom", i00, i10), ("right", i10, i11), ("top", i11, i01), ("left", i01, i00))
    for name, p, q in boundary:          # fan: one triangle per cell edge that does not hold the mid-point
        keep = ~edge[name][both]
        faces.append(np.stack([p[both][keep], q[both][keep], centre[keep]], axis=1))
    return np.concatenate(faces), centre_uv


def _evaluate(obj, uv):
    """World positions P(u, v) and heights T at (n, 2) uv, in batches (u taken mod 1 on periodic surfaces)."""
    n = len(uv)
    vertices = np.empty((n, 3))
    height = np.empty(n)
    periodic = obj.surface.periodic_u
    for start in range(0, n, VERTEX_CHUNK):
        sl = slice(start, min(n, start + VERTEX_CHUNK))
        u, v = uv[sl, 0], uv[sl, 1]
        if periodic:
            u = np.mod(u, 1.0)           # the seam's u = 1 copies get the u = 0 position bit for bit
        T = obj.texture(u, v)
        local = obj.surface.displaced(u, v, T)
        if isinstance(obj.surface, Sphere):
            # cos(+-pi/2) is 0, which float64 rounds to 6e-17: put the poles exactly on the axis,
            # so a pole row of equal heights is one point and its triangle fan has no hole
            local[(v == 0.0) | (v == 1.0), :2] = 0.0
        vertices[sl] = obj.transform.to_world(local)
        height[sl] = T
    return vertices, height
