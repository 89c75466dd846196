"""The points of a sweep: one engine with one setting of one knob on one scene.

A point is a plain dict (JSON-able, so it can travel to a Dask worker and be a cache
key)::

    {"scene": "fig13-cube",            # built-in name or scene file path
     "series": "minmax tolerance",     # one line on the charts
     "engine": "minmax",               # a name of the engine registry (idm.engine)
     "options": {"tolerance": 1e-6},   # keyword arguments of that engine
     "knob": "tolerance", "value": 1e-6,
     "kind": "knob" | "texture" | "image",   # which chart it belongs to
     "texture_size": None | N,         # the scene's height function resampled to N x N
     "resolution": [W, H],
     "repeats": 3}

``grid(scene, quick)`` lists the default sweep of one scene:

* ``knob`` points (time against error, the Pareto chart): IDM ``minmax`` over its
  tolerance from 1e-3 to 1e-12 of the scene size, the ``paper`` method, the reference
  mesh *raw* (its facets, no refinement) over uniform ``subdivisions`` k, over
  ``dicing_rate`` in pixels and over the certified dicing ``tolerance`` (relative to the
  scene size), the **certified reference** (the mesh's hits refined on the exact surface,
  ``refine=True``) over k, the cost of exactness by the mesh route, and bump mapping (whose
  geometric error is the displacement itself);
* ``texture`` points: minmax, paper and the mesh at k = 1 with the same height function
  resampled from 64^2 up (time per ray and memory against texture size);
* ``image`` points: minmax, the mesh at k = 1 and bump mapping from 128^2 to 1024^2.
"""

from __future__ import annotations

TOLERANCES = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
SUBDIVISIONS = (1, 2, 4)
DICING_RATES = (4.0, 2.0, 1.0)
MESH_TOLERANCES = (1e-3, 3e-4, 1e-4)        # certified dicing tolerance, relative to the scene size
TEXTURE_SIZES = (64, 128, 256, 512, 1024, 2048, 4096)
MESH_TEXTURE_SIZES = (64, 128, 256, 512, 1024, 2048)     # k = 1 at 4096^2 on a sphere: 33 M triangles
IMAGE_SIZES = (128, 256, 512, 1024)

CERTIFIED_SUBDIVISIONS = (1, 2)             # the certified reference: k only places its brackets

QUICK = {"tolerances": (1e-3, 1e-6, 1e-9, 1e-12), "subdivisions": (1, 2), "dicing_rates": (2.0,),
         "certified_subdivisions": (1,),
         "mesh_tolerances": (1e-3,),
         "texture_sizes": (64, 256, 1024), "mesh_texture_sizes": (64, 256, 1024), "image_sizes": (128, 256),
         "resolution": 256, "repeats": 3}
FULL = {"tolerances": TOLERANCES, "subdivisions": SUBDIVISIONS, "dicing_rates": DICING_RATES,
        "certified_subdivisions": CERTIFIED_SUBDIVISIONS,
        "mesh_tolerances": MESH_TOLERANCES,
        "texture_sizes": TEXTURE_SIZES, "mesh_texture_sizes": MESH_TEXTURE_SIZES, "image_sizes": IMAGE_SIZES,
        "resolution": 512, "repeats": 3}


def _point(scene, series, engine, options, knob, value, kind, resolution, repeats, texture_size=None):
    return {"scene": scene, "series": series, "engine": engine, "options": dict(options), "knob": knob,
            "value": value, "kind": kind, "texture_size": texture_size, "resolution": list(resolution),
            "repeats": int(repeats)}


def grid(scene, quick=False, length_scale=1.0, repeats=None, resolution=None):
    """The default points for ``scene`` (a built-in name or path).

    length_scale : the scene's ``length_scale()``; IDM tolerances are relative to it.
    resolution : (width, height) of the knob and texture-size points (default: the grid's square one).
    """
    g = QUICK if quick else FULL
    rep = g["repeats"] if repeats is None else repeats
    res = tuple(resolution) if resolution is not None else (g["resolution"], g["resolution"])
    pts = []
    for tol in g["tolerances"]:
        pts.append(_point(scene, "minmax tolerance", "minmax", {"tolerance": tol * length_scale}, "tolerance",
                          tol, "knob", res, rep))
    pts.append(_point(scene, "paper", "paper", {}, "method", "paper", "knob", res, rep))
    raw = {"refine": False}
    for k in g["subdivisions"]:
        pts.append(_point(scene, "mesh k", "reference_mesh", {"subdivisions": k, **raw}, "subdivisions", k, "knob",
                          res, rep))
    for px in g["dicing_rates"]:
        pts.append(_point(scene, "mesh dicing rate", "reference_mesh", {"dicing_rate": px, **raw}, "dicing_rate",
                          px, "knob", res, rep))
    for eps in g["mesh_tolerances"]:
        pts.append(_point(scene, "mesh tolerance", "reference_mesh", {"tolerance": eps * length_scale, **raw},
                          "mesh_tolerance", eps, "knob", res, rep))
    for k in g["certified_subdivisions"]:
        pts.append(_point(scene, "certified reference", "reference_mesh", {"subdivisions": k, "refine": True},
                          "subdivisions", k, "knob", res, rep))
    pts.append(_point(scene, "bump", "bump", {}, "method", "bump", "knob", res, rep))
    for n in g["texture_sizes"]:
        pts.append(_point(scene, "minmax texture", "minmax", {}, "texture_size", n, "texture", res, rep, n))
        pts.append(_point(scene, "paper texture", "paper", {}, "texture_size", n, "texture", res, rep, n))
    for n in g["mesh_texture_sizes"]:
        pts.append(_point(scene, "mesh k=1 texture", "reference_mesh", {"subdivisions": 1, **raw}, "texture_size",
                          n, "texture", res, rep, n))
    for n in g["image_sizes"]:
        for series, engine, opts in (("minmax image", "minmax", {}),
                                     ("mesh k=1 image", "reference_mesh", {"subdivisions": 1, **raw}),
                                     ("bump image", "bump", {})):
            pts.append(_point(scene, series, engine, opts, "resolution", n, "image", (n, n), rep))
    return pts


def truth_spec(point):
    """What the truth of a point depends on: the scene, its texture size and resolution."""
    return {"scene": point["scene"], "texture_size": point["texture_size"], "resolution": point["resolution"]}


__all__ = ["FULL", "QUICK", "grid", "truth_spec"]
