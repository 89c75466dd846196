"""Dicing to a tolerance, only where the scene needs it: ``build(scene, tolerance=eps)``.

Patches
-------
A patch is one cell of the k = 1 grid of ``grid.object_grid_lines`` (between
adjacent crease lines: one reconstruction cell, or the half cell at a domain
edge).  Each patch gets a level k in {1, 2, 4, ..., ``MAX_LEVEL``}: its k x k
sub-grid, split along the (u0, v0)-(u1, v1) diagonals like the uniform mesh.
Its triangles' bound is at most ``e1 / k^2`` (``tolerances.triangle_bounds``
with the patch's second-derivative bounds and spreads hu / k, hv / k: every
sub-triangle's spread and v range are inside the patch's), so the smallest k
with ``e1 / k^2 <= eps`` meets the tolerance.  (The bound of each triangle
actually emitted is computed afterwards, on the triangle itself.)

Culling (kept at the coarsest level, not removed)
-------------------------------------------------
A patch no camera ray and no shadow ray of the scene can meet first gets
level 1 -- it stays in the mesh, so the mesh stays watertight and the certified
refinement (which never relies on the mesh being fine, only uses it to place
its bracket) still works if the rule were wrong.  The rule: the exact surface
of a patch lies in the ball ``B`` around its k = 1 vertices (centre: their
mean; radius: their largest distance from it, plus the patch's k = 1 bound e1:
every exact point is within e1 of one of its two triangles, each inside the
ball of its vertices).  A camera ray can meet the patch only if ``B`` meets the
view frustum (the four side half-spaces through the eye, and in front of it):
the ball is tested against each plane.  A shadow ray starts at a visible
point, i.e. inside the box ``V`` bounding the balls of all patches in the
frustum, and runs to the light: for a point light it stays in the box of
``V`` and the light position, for a directional light in ``V`` swept toward the
light (unbounded along the axes the light direction has components on).  A
patch whose ball meets neither the frustum nor any light's box is culled:
no camera ray and no shadow ray of this scene can meet it, first or not.

Crack-free
----------
Every patch edge gets the level of the finer of its two patches (edge-based
levels, as in Reyes and Embree's subdivision surfaces).  Vertices are keyed on
the lattice of the finest level ``K``: a vertex exists once per key and is
evaluated once, so neighbours share their edge vertices exactly.  A patch
triangle with an edge on a patch side whose edge level exceeds the patch's
level is replaced by a fan from its centroid over every sub-segment of its
edges: no T-junctions.  The seam and the poles are handled as in the uniform
mesh (seam vertices twice, bit-identical; pole rows on the axis).

Only ``bilinear`` and ``bicubic`` are diced per patch; ``midpoint4`` (whose
diagonal creases need square steps that the half cells at the domain edges
do not have) gets, per object, the uniform k of its most demanding visible
patch.
"""

from __future__ import annotations

import math

import numpy as np

from .grid import object_grid_lines
from .tessellate import ObjectMesh, _evaluate, tessellate
from .tolerances import (PATCH_BOUND_KEYS, cell_index, patch_second_derivative_bounds, texture_derivative_bounds,
                         triangle_bounds)

MAX_LEVEL = 64
"""Finest patch level (sub-divisions per k = 1 cell); a tolerance finer than it allows is clamped."""

INDEX_CHUNK = 1 << 18
"""Faces whose lattice keys are turned into vertex indices at once (bounds the temporaries)."""


def check_tolerance(tolerance):
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not math.isfinite(tolerance) \
            or tolerance <= 0:
        raise ValueError(f"tolerance: expected a positive number of world units, got {tolerance!r}")
    return float(tolerance)


def patch_bounds(obj, u_lines, v_lines, tables=None):
    """(nv-1, nu-1) bound e1 (world) of the k = 1 triangles of each patch."""
    tables = texture_derivative_bounds(obj.texture) if tables is None else tables
    u0, u1 = np.meshgrid(u_lines[:-1], v_lines[:-1])[0], np.meshgrid(u_lines[1:], v_lines[:-1])[0]
    v0, v1 = np.meshgrid(u_lines[:-1], v_lines[:-1])[1], np.meshgrid(u_lines[:-1], v_lines[1:])[1]
    row, col = cell_index(obj.texture, 0.5 * (u0 + u1), 0.5 * (v0 + v1))
    tb = {k: tables[k][row, col] for k in PATCH_BOUND_KEYS}
    A, B, C = patch_second_derivative_bounds(obj.surface, tb, v0, v1)
    hu, hv = u1 - u0, v1 - v0
    return (A * hu * hu + 2 * B * hu * hv + C * hv * hv) / 8.0 * float(np.max(np.abs(obj.transform.scale)))


def _patch_balls(obj, u_lines, v_lines, e1):
    """Centres (n, 3) and radii (n,) of the balls holding each patch's exact surface (world)."""
    uu, vv = np.meshgrid(u_lines, v_lines)
    P, _ = _evaluate(obj, np.stack([uu.ravel(), vv.ravel()], axis=1))
    del uu, vv
    P = P.reshape(len(v_lines), len(u_lines), 3)
    corners = (P[:-1, :-1], P[:-1, 1:], P[1:, :-1], P[1:, 1:])
    centre = (((corners[0] + corners[1]) + corners[2]) + corners[3]) / 4.0       # their mean
    radius = np.linalg.norm(corners[0] - centre, axis=-1)
    for c in corners[1:]:
        np.maximum(radius, np.linalg.norm(c - centre, axis=-1), out=radius)
    radius += e1.reshape(centre.shape[:2])
    return centre.reshape(-1, 3), radius.ravel()


def _in_frustum(scene, centre, radius):
    cam = scene.camera
    W, H = cam.resolution
    ty = math.tan(math.radians(cam.fov_y_deg) / 2)
    tx = ty * W / H
    rel = centre - cam.eye
    f, r, u = cam.forward, cam.right, cam.true_up
    inside = rel @ f > -radius
    for axis, t in ((r, tx), (u, ty)):
        for sgn in (1.0, -1.0):
            n = sgn * axis - t * f              # outward normal of a side plane through the eye
            n = n / np.linalg.norm(n)
            inside &= rel @ n < radius
    return inside


def _ball_meets_box(centre, radius, lo, hi):
    q = np.clip(centre, lo, hi)
    return np.linalg.norm(centre - q, axis=1) <= radius


def needed_patches(scene, balls):
    """Per object, a boolean array: the patch can be met first by a camera or shadow ray (rule above)."""
    seen = [_in_frustum(scene, c, r) for c, r in balls]
    if not any(s.any() for s in seen):
        return seen
    pts_lo = np.min([np.min(c[s] - r[s, None], axis=0) for (c, r), s in zip(balls, seen) if s.any()], axis=0)
    pts_hi = np.max([np.max(c[s] + r[s, None], axis=0) for (c, r), s in zip(balls, seen) if s.any()], axis=0)
    boxes = []
    for light in scene.lights:
        if light.kind == "point":
            boxes.append((np.minimum(pts_lo, light.vector), np.maximum(pts_hi, light.vector)))
        else:
            toward = -np.asarray(light.vector, float)
            lo = np.where(toward < 0, -np.inf, pts_lo)
            hi = np.where(toward > 0, np.inf, pts_hi)
            boxes.append((lo, hi))
    out = []
    for (c, r), s in zip(balls, seen):
        need = s.copy()
        for lo, hi in boxes:
            need |= _ball_meets_box(c, r, lo, hi)
        out.append(need)
    return out


def levels_for(e1, tolerance, need):
    """Patch levels: the smallest power of two k with e1 / k^2 <= tolerance where needed, else 1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.sqrt(e1 / tolerance)
    level = np.ones(e1.shape, np.int64)
    while True:
        more = need & (level < k) & (level < MAX_LEVEL)
        if not more.any():
            break
        level[more] *= 2
    return level, bool(np.any(need & (level < k)))


def tessellate_levels(obj, u_lines, v_lines, level, object_id=0, tables=None):
    """The crack-free mesh of one object with per-patch levels (see the module docstring);
    ``tables``: ``texture_derivative_bounds(obj.texture)`` if already computed."""
    nv, nu = level.shape
    periodic = obj.surface.periodic_u
    K = int(level.max())
    # edge levels: vertical edges (between columns) and horizontal edges (between rows)
    pad_l = np.concatenate([level[:, -1:] if periodic else np.ones((nv, 1), np.int64), level], axis=1)
    pad_r = np.concatenate([level, level[:, :1] if periodic else np.ones((nv, 1), np.int64)], axis=1)
    v_edge = np.maximum(pad_l, pad_r)                 # (nv, nu + 1): edge at column line c
    pad_b = np.concatenate([np.ones((1, nu), np.int64), level], axis=0)
    pad_t = np.concatenate([level, np.ones((1, nu), np.int64)], axis=0)
    h_edge = np.maximum(pad_b, pad_t)                 # (nv + 1, nu): edge at row line r
    nU = nu * K + 1                                   # lattice columns (u = 1 kept apart from u = 0)

    def key(gu, gv):
        return gv * nU + gu

    faces, extra_uv = [], []

    def side_points(c0, c1, r0, r1, m):
        """Lattice keys along a patch side from (c0, r0) to (c1, r1), m segments."""
        s = np.arange(m + 1)
        return key(c0 + (c1 - c0) * s // m, r0 + (r1 - r0) * s // m)

    for k in np.unique(level):
        k = int(k)
        step = K // k
        rows, cols = np.nonzero(level == k)
        if rows.size == 0:
            continue
        a, b = np.meshgrid(np.arange(k), np.arange(k))
        a, b = a.ravel(), b.ravel()                    # sub-cell (a along u, b along v)
        gu0 = cols[:, None] * K + a[None, :] * step
        gv0 = rows[:, None] * K + b[None, :] * step
        p00, p10 = key(gu0, gv0), key(gu0 + step, gv0)
        p01, p11 = key(gu0, gv0 + step), key(gu0 + step, gv0 + step)
        # T1 = (00, 10, 11) holds the sub-cell's bottom and right edges, T2 = (00, 11, 01) left and top
        t1 = np.stack([p00, p10, p11], axis=-1)
        t2 = np.stack([p00, p11, p01], axis=-1)
        fine_b = (h_edge[rows, cols] > k)[:, None] & (b == 0)[None, :]
        fine_t = (h_edge[rows + 1, cols] > k)[:, None] & (b == k - 1)[None, :]
        fine_l = (v_edge[rows, cols] > k)[:, None] & (a == 0)[None, :]
        fine_r = (v_edge[rows, cols + 1] > k)[:, None] & (a == k - 1)[None, :]
        plain1 = ~(fine_b | fine_r)
        plain2 = ~(fine_l | fine_t)
        faces.append(t1[plain1])
        faces.append(t2[plain2])
        # fans from the centroid over the sub-segments of every edge of a triangle with a finer side
        for tri_fine, tri, edges in (
                (~plain1, t1, (("b", 0, 1), ("r", 1, 2), (None, 2, 0))),
                (~plain2, t2, ((None, 0, 1), ("t", 1, 2), ("l", 2, 0)))):
            ci, si = np.nonzero(tri_fine)
            if ci.size == 0:
                continue
            r_, c_ = rows[ci], cols[ci]
            for n_, (ri, cj, aa, bb) in enumerate(zip(r_, c_, a[si], b[si])):
                g0u, g0v = int(cj) * K + int(aa) * step, int(ri) * K + int(bb) * step
                corner = {0: (g0u, g0v), 1: (g0u + step, g0v), 2: (g0u + step, g0v + step)} if tri is t1 else \
                    {0: (g0u, g0v), 1: (g0u + step, g0v + step), 2: (g0u, g0v + step)}
                centre = len(extra_uv)
                cu = np.mean([corner[x][0] for x in corner])
                cv = np.mean([corner[x][1] for x in corner])
                extra_uv.append((cu, cv))
                for side, i0, i1 in edges:
                    (x0, y0), (x1, y1) = corner[i0], corner[i1]
                    m = 1                                   # a sub-cell edge inside the patch
                    if side == "b" and bb == 0:
                        m = int(h_edge[ri, cj]) // k
                    elif side == "t" and bb == k - 1:
                        m = int(h_edge[ri + 1, cj]) // k
                    elif side == "l" and aa == 0:
                        m = int(v_edge[ri, cj]) // k
                    elif side == "r" and aa == k - 1:
                        m = int(v_edge[ri, cj + 1]) // k
                    pts = side_points(x0, x1, y0, y1, m)
                    faces.append(np.stack([pts[:-1], pts[1:], np.full(m, -1 - centre)], axis=1))
    faces = np.concatenate([f.reshape(-1, 3) for f in faces])
    # lattice keys -> vertices (only those used, in key order), centroids appended after them
    used = _sorted_unique(faces[faces >= 0])
    if used.size + len(extra_uv) >= np.iinfo(np.int32).max:
        raise ValueError(f"tessellate_levels: {used.size + len(extra_uv)} vertices do not fit Embree's int32 "
                         f"indices; use a larger tolerance")
    out = np.empty(faces.shape, np.int32)
    for start in range(0, len(faces), INDEX_CHUNK):
        f = faces[start:start + INDEX_CHUNK]
        lattice = f >= 0
        out[start:start + INDEX_CHUNK] = np.where(lattice, np.searchsorted(used, np.where(lattice, f, used[0])),
                                                  used.size + (-1 - f))
    del faces
    gu, gv = used % nU, used // nU
    uv = np.stack([_lattice_param(u_lines, gu, K), _lattice_param(v_lines, gv, K)], axis=1)
    del used, gu, gv
    if extra_uv:
        e = np.asarray(extra_uv, np.float64)
        uv = np.concatenate([uv, np.stack([_lattice_param(u_lines, e[:, 0], K),
                                           _lattice_param(v_lines, e[:, 1], K)], axis=1)])
    vertices, height = _evaluate(obj, uv)
    bound = triangle_bounds(obj, uv, out, vertices, tables)
    return ObjectMesh(vertices=vertices, faces=out, uv=uv, height=height, u_lines=u_lines, v_lines=v_lines,
                      object_id=int(object_id), bound=bound)


def _sorted_unique(keys):
    """``np.unique`` of a 1-D integer array (sorted, distinct), sorting ``keys`` in place: a plain
    sort and a neighbour test, without ``np.unique``'s extra copies (and its hashing, slower here)."""
    keys.sort()
    if keys.size == 0:
        return keys
    return keys[np.concatenate(([True], keys[1:] != keys[:-1]))]


def _lattice_param(lines, g, K):
    """Parameter of lattice coordinate g (cell g // K, fraction (g % K) / K; g may be fractional)."""
    g = np.asarray(g, np.float64)
    cell = np.minimum(np.floor(g / K).astype(np.int64), len(lines) - 2)
    frac = g / K - cell
    lo, hi = lines[cell], lines[cell + 1]
    return np.where(frac == 0, lo, np.where(frac == 1, hi, lo + (hi - lo) * frac))


def build_objects(scene, tolerance):
    """Per object: (ObjectMesh, stats dict) diced to ``tolerance`` where needed."""
    eps = check_tolerance(tolerance)
    grids, e1s, balls, tables = [], [], [], []
    for obj in scene.objects:
        u_lines, v_lines = object_grid_lines(obj, 1, min_steps=1)
        tables.append(texture_derivative_bounds(obj.texture))
        e1 = patch_bounds(obj, u_lines, v_lines, tables[-1])
        grids.append((u_lines, v_lines))
        e1s.append(e1)
        balls.append(_patch_balls(obj, u_lines, v_lines, e1.ravel()))
    need = [n.reshape(e.shape) for n, e in zip(needed_patches(scene, balls), e1s)]
    del balls
    out = []
    for index, (obj, (u_lines, v_lines), e1, nd) in enumerate(zip(scene.objects, grids, e1s, need)):
        tb = tables[index]
        tables[index] = None                      # dropped once the object's mesh is built
        level, clamped = levels_for(e1, eps, nd)
        info = {"patches": int(level.size), "patches_needed": int(nd.sum()), "max_level": int(level.max()),
                "tolerance_clamped": clamped}
        if obj.texture.interpolation == "midpoint4":
            k = int(level.max())
            ul, vl = object_grid_lines(obj, k, min_steps=1)
            mesh = tessellate(obj, ul, vl, object_id=index)
            info["uniform_k"] = k
        else:
            mesh = tessellate_levels(obj, u_lines, v_lines, level, object_id=index, tables=tb)
        out.append((mesh, info))
    return out
