"""idm: the shared scene model, and inverse displacement mapping for displacement-mapped quadrics.

The package holds two things:

* the **scene model** every engine builds on (this package's modules outside ``idm.search``):
  scene files and their validation (``scene``, ``toml_input``, ``limits``), ``Hits``/``Frame``
  (``hits``), shading (``shading``), the engine protocol and registry (``engine``), the four
  quadrics' math (``surfaces``), height textures and their reconstructions (``texture``), and the
  camera/frame and transform kernels (``_kernels_frame``, ``_kernels_transform``);
* the **IDM engine** under test, ``idm.search``: the texture-space search methods (``paper``,
  ``minmax``) and the driver that casts world rays with them (``idm.search.render``).

Importing the model never imports the engine: ``render``, ``intersect`` and ``default_tolerance``
below are loaded on first use.

Public API (``docs/design.md``, Python API): ``load_scene``, ``intersect``, ``render``; the types
``Scene``, ``Hits``, ``Frame``; ``SceneError`` for every bad input.
"""

from .hits import Frame, Hits, flag_names
from .scene import Camera, Light, Scene, SceneError, SceneObject, Transform, builtin_scenes, load_scene
from .surfaces import SURFACES, Cone, Cylinder, Plane, Sphere
from .texture import HeightTexture
from .engine import Engine, engine_names, get_engine, register_engine, render_frame

__version__ = "0.1.0"

_ENGINE_API = ("default_tolerance", "intersect", "render")   # the IDM engine's front, idm.search.render


def __getattr__(name):
    if name in _ENGINE_API:
        from .search import render as _front
        value = getattr(_front, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'idm' has no attribute {name!r}")


__all__ = [
    "Camera", "Cone", "Cylinder", "Frame", "HeightTexture", "Hits", "Light", "Plane", "SURFACES",
    "Scene", "SceneError", "SceneObject", "Sphere", "Transform", "builtin_scenes", "flag_names",
    "load_scene", "intersect", "render", "default_tolerance", "Engine", "engine_names", "get_engine",
    "register_engine", "render_frame",
]
