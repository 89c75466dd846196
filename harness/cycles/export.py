"""A scene as Blender data, in plain numpy (no ``bpy`` here): what Cycles can represent,
the refusals for what it cannot, and the arrays the Blender side turns into objects.

Per object: a base mesh of ``NU x NV`` faces over the (u, v) domain with vertices at the
exact base points ``S(u_i, v_j)`` (``u_i = i / NU``, ``v_j = j / NV``), each vertex carrying
the exact unit normal ``N(u_i, v_j)`` as the point attribute ``idm_normal`` and each face
corner its (u, v) as the UV map ``UVMap``.  Periodic surfaces share the seam's vertices (the
faces of the last column carry u = 1 on their right corners), so Cycles dices one seam
edge, not two that could crack; a sphere's pole rows are triangles around one pole vertex
each (corner u at the face's middle column).  The height texture is handed over as the
heights ``T = scale * A + offset`` (float32: Cycles' images hold no float64), rows bottom-up
as in the contract (row 0 is v = 0, which is also Blender's first pixel row); on periodic
surfaces one wrapped column is added on each side and the lookup's u is mapped onto the
inner columns (``texture_u_map``), because one Cycles image has one extension mode for both
axes and the contract wraps u but clamps v: with ``EXTEND`` (clamp) on the padded image,
rows clamp and columns wrap.
"""

from __future__ import annotations

import math

import numpy as np

from idm.surfaces import Sphere

__all__ = ["CyclesUnsupported", "base_mesh", "check_scene", "parse_base_resolution", "scene_job",
           "texture_u_map", "texture_image"]

DEFAULT_BASE_RESOLUTION = (256, 128)
DEFAULT_DICING_RATE = 0.5


class CyclesUnsupported(ValueError):
    """The scene asks for something Cycles cannot represent (a one-line reason)."""


def parse_base_resolution(value):
    """``"NUxNV"`` (or a pair) -> (NU, NV), both integers >= 1 (NU >= 3 on periodic surfaces:
    checked per object in ``check_scene``)."""
    if isinstance(value, str):
        parts = value.lower().split("x")
        try:
            nu, nv = (int(p) for p in parts)
        except ValueError:
            raise ValueError(f"base_resolution: expected \"NUxNV\" (two positive integers, e.g. 256x128), "
                             f"got {value!r}") from None
    else:
        try:
            nu, nv = (int(p) for p in value)
        except (TypeError, ValueError):
            raise ValueError(f"base_resolution: expected \"NUxNV\" or a pair of positive integers, "
                             f"got {value!r}") from None
    if nu < 1 or nv < 1:
        raise ValueError(f"base_resolution: expected two positive integers, got {nu}x{nv}")
    return nu, nv


def check_scene(scene, base_resolution=DEFAULT_BASE_RESOLUTION):
    """Raise ``CyclesUnsupported`` naming the object and key if Cycles cannot render ``scene``
    as the contract defines it.

    * ``interpolation = "midpoint4"``: Cycles' image lookups are Closest, Linear, Cubic and
      Smart; none is the paper's four-triangle reconstruction.
    * ``interpolation = "bicubic"``: Cycles' Cubic is a uniform cubic B-spline (it smooths;
      the contract's Catmull-Rom interpolates the samples), so the surfaces would differ by
      up to the texture's second differences, not by a discretisation error.
    """
    nu, nv = parse_base_resolution(base_resolution)
    for k, obj in enumerate(scene.objects):
        interp = obj.texture.interpolation
        where = f"objects[{k}].displacement.interpolation"
        if interp == "midpoint4":
            raise CyclesUnsupported(f"{where}: the cycles engine supports 'bilinear' only; 'midpoint4' "
                                    f"(the paper's four triangles per texel) has no Cycles image lookup")
        if interp != "bilinear":
            raise CyclesUnsupported(f"{where}: the cycles engine supports 'bilinear' only; Cycles' Cubic "
                                    f"lookup is a B-spline, not the contract's Catmull-Rom {interp!r}")
        if obj.surface.periodic_u and nu < 3:
            raise CyclesUnsupported(f"base_resolution: a periodic surface (objects[{k}], "
                                    f"{obj.surface.name}) needs NU >= 3, got {nu}x{nv}")
        if isinstance(obj.surface, Sphere) and nv < 2:
            raise CyclesUnsupported(f"base_resolution: a sphere (objects[{k}]) needs NV >= 2, got {nu}x{nv}")
    return nu, nv


def base_mesh(surface, nu, nv):
    """The base mesh of one surface (local frame).

    Returns
    -------
    dict with ``vertices`` (n, 3) float64, ``normals`` (n, 3) the exact unit N at each vertex,
    ``faces`` a flat int array of corner vertex indices, ``face_sizes`` (f,) 3 or 4,
    ``corner_uv`` (len(faces), 2), faces counter-clockwise seen from +N (so Blender's
    face normals point along N).
    """
    periodic = surface.periodic_u
    sphere = isinstance(surface, Sphere)
    u = np.arange(nu + 1) / nu
    v = np.arange(nv + 1) / nv
    cols = nu if periodic else nu + 1             # distinct vertex columns
    rows = np.arange(1, nv) if sphere else np.arange(nv + 1)
    U, V = np.meshgrid(u[:cols], v[rows])          # (len(rows), cols)
    verts = [surface.S(U, V).reshape(-1, 3)]
    norms = [surface.N(U, V).reshape(-1, 3)]
    r0 = 1 if sphere else 0                        # grid row of the first vertex row

    def vid(i, j):                                 # vertex of grid column i, grid row j
        return (j - r0) * cols + (i % cols if periodic else i)

    n_grid = len(rows) * cols
    faces, sizes, uvs = [], [], []
    if sphere:
        south, north = n_grid, n_grid + 1
        verts.append(surface.S(np.array([0.0, 0.0]), np.array([0.0, 1.0])))
        norms.append(surface.N(np.array([0.0, 0.0]), np.array([0.0, 1.0])))
    qj = np.arange(1, nv - 1) if sphere else np.arange(nv)
    J, I = np.meshgrid(qj, np.arange(nu), indexing="ij")          # quads row by row
    J, I = J.ravel(), I.ravel()
    faces.append(np.stack([vid(I, J), vid(I + 1, J), vid(I + 1, J + 1), vid(I, J + 1)], axis=1).ravel())
    uvs.append(np.stack([np.stack([u[I], v[J]], 1), np.stack([u[I + 1], v[J]], 1),
                         np.stack([u[I + 1], v[J + 1]], 1), np.stack([u[I], v[J + 1]], 1)], axis=1).reshape(-1, 2))
    sizes.append(np.full(len(I), 4))
    if sphere:
        i = np.arange(nu)
        um = (u[i] + u[i + 1]) / 2
        one, top = np.ones(nu, np.int64), np.full(nu, nv - 1)
        tri = np.stack([np.full(nu, south), vid(i + 1, one), vid(i, one),
                        np.full(nu, north), vid(i, top), vid(i + 1, top)], axis=1)
        faces.append(tri.ravel())
        tuv = np.stack([np.stack([um, np.zeros(nu)], 1), np.stack([u[i + 1], np.full(nu, v[1])], 1),
                        np.stack([u[i], np.full(nu, v[1])], 1), np.stack([um, np.ones(nu)], 1),
                        np.stack([u[i], np.full(nu, v[nv - 1])], 1), np.stack([u[i + 1], np.full(nu, v[nv - 1])], 1)],
                       axis=1)
        uvs.append(tuv.reshape(-1, 2))
        sizes.append(np.full(2 * nu, 3))
    faces, sizes, uvs = np.concatenate(faces), np.concatenate(sizes), np.concatenate(uvs)
    return {"vertices": np.concatenate(verts), "normals": np.concatenate(norms),
            "faces": faces.astype(np.int64), "face_sizes": sizes.astype(np.int64),
            "corner_uv": uvs.astype(np.float64)}


def texture_image(texture):
    """(rows, columns) float32 heights for the Cycles image: the contract's rows bottom-up,
    with one wrapped column on each side on periodic surfaces."""
    T = texture.heights
    if texture.periodic_u:
        T = np.concatenate([T[:, -1:], T, T[:, :1]], axis=1)
    return np.ascontiguousarray(T, dtype=np.float32)


def texture_u_map(texture):
    """(scale, offset) of the image lookup's u: ``u_image = scale * u + offset``.  On a padded
    periodic texture of W columns the image has W + 2 and column j of the contract is image
    column j + 1: u_image = (u W + 1) / (W + 2).  Identity otherwise."""
    H, W = texture.shape
    if texture.periodic_u:
        return W / (W + 2), 1.0 / (W + 2)
    return 1.0, 0.0


def camera_job(camera):
    """The camera as Blender takes it: a world matrix whose columns are the right, true-up and
    backward axes (a Blender camera looks down its -Z with +Y up), the eye as translation, and
    the vertical field of view with ``sensor_fit = VERTICAL``."""
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = camera.right, camera.true_up, -camera.forward, camera.eye
    W, H = camera.resolution
    return {"matrix_world": m.tolist(), "fov_y": math.radians(camera.fov_y_deg), "resolution": [int(W), int(H)]}


def scene_job(scene, base_resolution=DEFAULT_BASE_RESOLUTION, dicing_rate=DEFAULT_DICING_RATE):
    """(settings dict, arrays dict) for the Blender side (``_blender_job.py``)."""
    nu, nv = check_scene(scene, base_resolution)
    if not (isinstance(dicing_rate, (int, float)) and not isinstance(dicing_rate, bool)
            and math.isfinite(dicing_rate) and dicing_rate > 0):
        raise ValueError(f"dicing_rate: expected a positive number of pixels, got {dicing_rate!r}")
    arrays, objects = {}, []
    for k, obj in enumerate(scene.objects):
        mesh = base_mesh(obj.surface, nu, nv)
        for key, a in mesh.items():
            arrays[f"o{k}_{key}"] = a
        arrays[f"o{k}_texture"] = texture_image(obj.texture)
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = obj.transform.M, obj.transform.translate
        su, ou = texture_u_map(obj.texture)
        objects.append({"matrix_world": m.tolist(), "u_scale": su, "u_offset": ou})
    settings = {"camera": camera_job(scene.camera), "objects": objects, "dicing_rate": float(dicing_rate),
                "base_resolution": [nu, nv]}
    return settings, arrays
