"""idm: inverse displacement mapping for displacement-mapped quadrics, and the shared scene model.

Public API (``docs/design.md``, Python API): ``load_scene``, ``intersect``, ``render``; the types
``Scene``, ``Hits``, ``Frame``; ``SceneError`` for every bad input.
"""

from .hits import Frame, Hits, flag_names
from .scene import Camera, Light, Scene, SceneError, SceneObject, Transform, builtin_scenes, load_scene
from .surfaces import SURFACES, Cone, Cylinder, Plane, Sphere
from .texture import HeightTexture
from .render import default_tolerance, intersect, render
from .engine import Engine, engine_names, get_engine, register_engine, render_frame

__version__ = "0.1.0"

__all__ = [
    "Camera", "Cone", "Cylinder", "Frame", "HeightTexture", "Hits", "Light", "Plane", "SURFACES",
    "Scene", "SceneError", "SceneObject", "Sphere", "Transform", "builtin_scenes", "flag_names",
    "load_scene", "intersect", "render", "default_tolerance", "Engine", "engine_names", "get_engine",
    "register_engine", "render_frame",
]
