"""Scene model and TOML loader (``docs/design.md``, Scene files; every key in ``docs/scenes.md``).

``load_scene(path | dict | builtin-name)`` returns a validated ``Scene``.  Every
problem is a ``SceneError`` (a ``ValueError``) whose message names the file, the
key and what was expected, on one line.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from . import limits
from .texture.reconstruction import INTERPOLATIONS
from .surfaces import SURFACES, Surface
from .toml_input import Reader, did_you_mean, read_toml
from .texture.textures import GENERATORS, HeightTexture, TextureError, generate, read_image


class SceneError(ValueError):
    """Invalid scene input: message is '<file>: <key>: <expectation>'."""


LENGTH_RANGE = (1e-100, 1e100)
"""World lengths every engine handles (object sizes, how far anything lies from the origin).
The engines square lengths (quadric discriminants, |d|^2, ball tests) and Embree works on a
copy scaled to ~1; squares of 1e-100 .. 1e100 stay inside float64's normal range (2.2e-308 ..
1.8e308) with a margin of 1e100 for the products that follow.  Measured: at 1e-200 IDM and the
oracle find no hits; at 1e308 metrics turn NaN.  Scenes outside are refused."""

PIXEL_ANGLE_ULPS = 1024
"""Least angle between neighbouring camera rays, in float64 ulps of the unit forward vector:
below it the pixels' directions round to the same few values (a fov of 1e-300 gives one ray)."""


# --------------------------------------------------------------------------- types

def unit_vector(v):
    """v / |v| without overflow or underflow at any scale (|v| of 1e-200 or 1e300 squares out of
    float64): scaled by its largest component first.  A zero vector gives NaN."""
    v = np.asarray(v, dtype=np.float64)
    m = np.max(np.abs(v), axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = v / m
        return w / np.linalg.norm(w, axis=-1, keepdims=True)


def rotation_matrix(rotate_deg):
    """R = Rz @ Ry @ Rx for angles [rx, ry, rz] in degrees."""
    rx, ry, rz = (math.radians(a) for a in rotate_deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass
class Transform:
    """x_world = M x_local + translate, M = R diag(scale)."""

    translate: np.ndarray
    rotate_deg: np.ndarray
    scale: np.ndarray

    def __post_init__(self):
        self.translate = np.asarray(self.translate, dtype=np.float64)
        self.rotate_deg = np.asarray(self.rotate_deg, dtype=np.float64)
        self.scale = np.asarray(self.scale, dtype=np.float64)
        self.R = rotation_matrix(self.rotate_deg)
        self.M = self.R * self.scale[None, :]
        self.M_inv = (self.R / self.scale[None, :]).T        # diag(1/s) R^T
        self.normal_matrix = self.M_inv.T                    # M^-T

    def to_world(self, x_local):
        return np.asarray(x_local) @ self.M.T + self.translate

    def to_local(self, x_world):
        return _affine(x_world, self.M_inv, self.translate)

    def vector_to_local(self, d_world):
        """Directions: not normalised, so a ray parameter t keeps its world meaning."""
        return _affine(d_world, self.M_inv, None)

    def vector_to_world(self, d_local):
        return np.asarray(d_local) @ self.M.T

    def normal_to_world(self, n_local):
        from ._kernels_transform import linear_rows_unit

        x = np.ascontiguousarray(n_local, dtype=np.float64)
        flat = x.reshape(-1, 3)
        out = np.empty_like(flat)
        with np.errstate(invalid="ignore", divide="ignore"):
            linear_rows_unit(flat, np.ascontiguousarray(self.normal_matrix), out)
        return out.reshape(x.shape)


def _affine(x, M, t):
    """Rows of x (shape (..., 3)) mapped to M (x - t) (t None: M x), by a numba loop
    (see ``idm._kernels_transform``)."""
    from ._kernels_transform import affine_rows

    x = np.ascontiguousarray(x, dtype=np.float64)
    flat = x.reshape(-1, 3)
    out = np.empty_like(flat)
    affine_rows(flat, np.ascontiguousarray(M), np.zeros(3) if t is None else t, out)
    return out.reshape(x.shape)


@dataclass
class Camera:
    eye: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov_y_deg: float
    resolution: tuple          # (width, height)

    def __post_init__(self):
        self.eye = np.asarray(self.eye, dtype=np.float64)
        self.look_at = np.asarray(self.look_at, dtype=np.float64)
        self.up = np.asarray(self.up, dtype=np.float64)
        self.forward = unit_vector(self.look_at - self.eye)
        self.right = unit_vector(np.cross(self.forward, unit_vector(self.up)))
        self.true_up = np.cross(self.right, self.forward)

    def pixel_directions(self, x, y):
        """Unit world directions through pixel coordinates (x from the left, y from the top;
        pixel centres at integer + 1/2): the pinhole direction forward + sx right + sy true_up,
        normalised, with sx = (2 (x + 1/2) / W - 1) tan(fov_y / 2) W / H and
        sy = (1 - 2 (y + 1/2) / H) tan(fov_y / 2) (``idm._kernels_frame``: one pass per ray)."""
        from ._kernels_frame import pixel_directions

        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        shape = x.shape
        X, Y = np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(y).reshape(-1)
        out = np.empty((X.size, 3))
        W, H = self.resolution
        with np.errstate(invalid="ignore", divide="ignore"):
            pixel_directions(X, Y, float(W), float(H), self._tan_half(), self.forward, self.right, self.true_up, out)
        return out.reshape(shape + (3,))

    def _tan_half(self):
        return math.tan(math.radians(self.fov_y_deg) / 2)

    def rays(self):
        """(origins, directions), (H*W, 3) each, row-major from the top-left pixel
        (``pixel_directions`` of the pixel centres, in one pass)."""
        from ._kernels_frame import camera_rays

        W, H = self.resolution
        origins, directions = np.empty((W * H, 3)), np.empty((W * H, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            camera_rays(self.eye, float(W), float(H), self._tan_half(), self.forward, self.right, self.true_up,
                        origins, directions)
        return origins, directions


@dataclass
class Light:
    kind: str                  # "point" | "directional"
    vector: np.ndarray         # position (point) or direction the light travels (directional)
    intensity: float

    def __post_init__(self):
        self.vector = np.asarray(self.vector, dtype=np.float64)

    def towards(self, points):
        """(unit direction from each point towards the light, distance to it (inf if directional))."""
        points = np.asarray(points, dtype=np.float64)
        if self.kind == "point":                # (vector - p) / |vector - p|, one pass (idm._kernels_frame)
            from ._kernels_frame import towards_point
            from ._numba_config import interleaved_workers

            P = np.ascontiguousarray(points.reshape(-1, 3))
            d, dist = np.empty_like(P), np.empty(len(P))
            towards_point(self.vector, P, interleaved_workers(len(P)), d, dist)
            return d.reshape(points.shape), dist.reshape(points.shape[:-1])
        d = self.direction()
        return np.broadcast_to(d, points.shape).copy(), np.full(points.shape[:-1], np.inf)

    def direction(self):
        """A directional light's unit direction towards it, -vector / |vector| (the same at every point)."""
        return -self.vector / np.linalg.norm(self.vector)


@dataclass
class SceneObject:
    surface: Surface
    transform: Transform
    texture: HeightTexture
    albedo: np.ndarray
    name: str = ""

    def __repr__(self):
        p = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.surface.params().items())
        return (f"SceneObject({self.name!r}, {self.surface.name}({p}), translate={self.transform.translate.tolist()}, "
                f"rotate_deg={self.transform.rotate_deg.tolist()}, scale={self.transform.scale.tolist()}, "
                f"texture={self.texture!r})")

    @property
    def height_bounds(self):
        """(T_min, T_max) valid for the reconstruction (the paper's inner/outer bounds)."""
        return self.texture.bounds()

    def world_bounding_ball(self):
        c, r = self.surface.bounding_ball(*self.height_bounds)
        return self.transform.to_world(c), r * float(np.max(np.abs(self.transform.scale)))

    def length_scale(self):
        return self.surface.length_scale() * float(np.max(np.abs(self.transform.scale)))


@dataclass
class Scene:
    name: str
    description: str
    camera: Camera
    objects: list
    lights: list
    ambient: float
    background: np.ndarray
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, repr=False)

    def __repr__(self):
        W, H = self.camera.resolution
        objs = ", ".join(repr(o) for o in self.objects)
        return (f"Scene({self.name!r}, source={self.source!r}, camera {W}x{H} fov_y {self.camera.fov_y_deg:g} deg, "
                f"{len(self.lights)} light(s), objects=[{objs}])")

    def length_scale(self):
        """The scene's scale: the largest object extent (world units), for tolerances."""
        return max(o.length_scale() for o in self.objects)

    def world_extent(self):
        """Largest |coordinate| any displaced surface can reach (world units)."""
        ext = 0.0
        for o in self.objects:
            c, r = o.world_bounding_ball()
            ext = max(ext, float(np.max(np.abs(c))) + r)
        return ext

    def content_hash(self):
        """Stable digest of everything that determines the rendered result."""
        h = hashlib.sha256(json.dumps(self.raw, sort_keys=True, default=str).encode())
        for o in self.objects:
            h.update(o.texture.heights.tobytes())
        return h.hexdigest()[:20]

    def to_toml(self):
        """The scene as a TOML scene file that loads to the same scene (image textures by absolute path)."""
        from .toml_input import dumps

        return dumps(_as_input(self.raw, Path(self.source).parent))

    def with_resolution(self, width, height):
        """A copy with another camera resolution."""
        raw = copy.deepcopy(self.raw)
        raw["camera"]["resolution"] = [int(width), int(height)]
        s = copy.copy(self)
        s.camera = Camera(self.camera.eye, self.camera.look_at, self.camera.up,
                          self.camera.fov_y_deg, (int(width), int(height)))
        s.raw = raw
        return s


# --------------------------------------------------------------------------- loader

_SURFACE_KEYS = {
    "sphere": {"radius"},
    "cylinder": {"radius", "z_min", "z_max"},
    "cone": {"half_angle_deg", "z_min", "z_max"},
    "plane": {"size"},
}
_OBJECT_KEYS = {"surface", "name", "translate", "rotate_deg", "scale", "albedo", "displacement"}
_DISPLACEMENT_KEYS = {"texture", "params", "tiles", "scale", "offset", "interpolation"}


def builtin_scenes():
    """Names of the scenes shipped inside the package (``idm/scenes/*.toml``)."""
    return sorted(p.name[:-5] for p in resources.files("idm.scenes").iterdir() if p.name.endswith(".toml"))


def builtin_scene_path(name):
    p = resources.files("idm.scenes") / f"{name}.toml"
    return Path(str(p))


def describe_missing(path):
    """Why ``path`` is not a readable regular file, in a few words ('' if it is one)."""
    import errno
    import os

    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "is a symbolic link loop"
        if exc.errno == errno.ENAMETOOLONG:
            return "has a name too long for the file system"
        if exc.errno == errno.EACCES:
            return "cannot be reached (permission denied)"
        if os.path.islink(path):
            return "is a broken symbolic link"
        return "does not exist"
    import stat

    if stat.S_ISDIR(st.st_mode):
        return "is a folder, not a file"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    return ""


def _deep_merge(base, over):
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_scene(scene, overrides=None, base_dir=None):
    """Load and validate a scene.

    Parameters
    ----------
    scene : path to a TOML file, the name of a built-in scene (see ``builtin_scenes``),
        a ``dict`` with the same structure, or an already loaded ``Scene`` (returned as is
        unless overrides are given).
    overrides : optional dict deep-merged into the scene's table before validation; the
        special key ``"objects"`` may be a dict applied to every object
        (e.g. ``{"objects": {"displacement": {"interpolation": "bicubic"}}}``).
    base_dir : where relative texture paths of a dict scene are resolved (default cwd).
    """
    if isinstance(scene, Scene):
        if not overrides:
            return scene
        base = Path(base_dir or Path(scene.source).parent)
        return load_scene(_as_input(scene.raw, base), overrides, base_dir=base)
    if isinstance(scene, dict):
        source, data, base = "<dict>", copy.deepcopy(scene), Path(base_dir or ".")
    else:
        path = Path(scene)
        if not path.exists() and not str(scene).endswith(".toml") and str(scene) in builtin_scenes():
            path = builtin_scene_path(str(scene))
        source = str(scene)
        why = describe_missing(path)
        if why:
            raise SceneError(f"{source}: file: expected an existing scene file or one of the built-in "
                             f"scenes ({', '.join(builtin_scenes())}); {str(path)!r} {why}"
                             f"{did_you_mean(scene, builtin_scenes())}")
        data = read_toml(path, source, SceneError)
        base = path.parent
    if overrides:
        overrides = copy.deepcopy(overrides)
        obj_over = overrides.pop("objects", None)
        data = _deep_merge(data, overrides)
        if isinstance(obj_over, dict) and isinstance(data.get("objects"), list):
            data["objects"] = [_deep_merge(o, obj_over) if isinstance(o, dict) else o for o in data["objects"]]
        elif obj_over is not None:
            data["objects"] = obj_over
    return _build(data, source, base)


def _as_input(raw, base):
    """A loaded scene's ``raw`` table (normalised: a light's ``vector``, a texture's resolved ``file``)
    back in the form the loader reads from ``base``, so that ``load_scene(scene, overrides)`` loads
    the same scene (the texture as written when it still resolves to the same file from ``base``)."""
    data = copy.deepcopy(raw)
    for light in data.get("lights", []):
        vec = light.pop("vector", None)
        if vec is not None:
            light["position" if light.get("kind") == "point" else "direction"] = vec
    for obj in data.get("objects", []):
        disp = obj.get("displacement", {})
        if "file" in disp:
            file = disp.pop("file")
            disp.pop("file_sha", None)
            if (base / disp["texture"]).resolve() != Path(file).resolve():
                disp["texture"] = file
    return data


def _build(data, source, base):
    rd = Reader(source, SceneError)
    rd.table(data, "", {"name", "description", "camera", "objects", "lights", "render"},
             required=("camera", "objects"))
    name = rd.string(data, "name", "name", default=Path(source).stem if source != "<dict>" else "scene")
    description = rd.string(data, "description", "description", default="")
    raw = {"name": name, "description": description}

    cam = rd.table(data["camera"], "camera", {"eye", "look_at", "up", "fov_y_deg", "resolution"},
                   required=("eye", "look_at"))
    eye = rd.vector(cam, "eye", "camera.eye")
    look_at = rd.vector(cam, "look_at", "camera.look_at")
    up = rd.vector(cam, "up", "camera.up", default=[0.0, 1.0, 0.0])
    fov = rd.number(cam, "fov_y_deg", "camera.fov_y_deg", default=35.0, lo=0.0, lo_open=True)
    if fov >= 180.0:
        rd.fail("camera.fov_y_deg", "a number in (0, 180)", fov, True)
    res = rd.resolution(cam.get("resolution", [256, 256]), "camera.resolution")
    with np.errstate(over="ignore", invalid="ignore"):
        f = look_at - eye
    if not np.all(np.isfinite(f)):
        rd.fail("camera.look_at", "a view direction look_at - eye that fits a float64 "
                "(|camera.eye - camera.look_at| overflows)", look_at.tolist(), True)
    if not np.max(np.abs(f)) > 0:
        rd.fail("camera.look_at", "a point different from camera.eye", look_at.tolist(), True)
    if not np.max(np.abs(up)) > 0:
        rd.fail("camera.up", "a non-zero vector", up.tolist(), True)
    # parallel to within the rounding of the cross product (a few ulps): no camera frame
    if not np.linalg.norm(np.cross(unit_vector(f), unit_vector(up))) > 16 * np.finfo(float).eps:
        rd.fail("camera.up", "a vector not parallel to the view direction (look_at - eye)", up.tolist(), True)
    if not 2.0 * math.tan(math.radians(fov) / 2) / max(res) >= PIXEL_ANGLE_ULPS * np.finfo(float).eps:
        rd.fail("camera.fov_y_deg", f"a field of view wide enough to tell {max(res)} pixels apart "
                f"(neighbouring rays at least {PIXEL_ANGLE_ULPS} ulps apart)", fov, True)
    lo, hi = LENGTH_RANGE
    for k, p in (("eye", eye), ("look_at", look_at)):
        if not np.max(np.abs(p)) <= hi:
            rd.fail(f"camera.{k}", f"coordinates within +-{hi:g} (see idm.scene.LENGTH_RANGE)", p.tolist(), True)
    camera = Camera(eye, look_at, up, fov, (int(res[0]), int(res[1])))
    raw["camera"] = {"eye": eye.tolist(), "look_at": look_at.tolist(), "up": up.tolist(),
                     "fov_y_deg": fov, "resolution": [int(res[0]), int(res[1])]}

    objs = data["objects"]
    if not isinstance(objs, list) or not objs:
        rd.fail("objects", "a non-empty array of tables ([[objects]])")
    objects, raw_objects = [], []
    for k, od in enumerate(objs):
        obj, raw_obj = _build_object(rd, od, f"objects[{k}]", base)
        _check_lengths(rd, obj, f"objects[{k}]")
        objects.append(obj)
        raw_objects.append(raw_obj)
    raw["objects"] = raw_objects

    lights, raw_lights = [], []
    lts = data.get("lights", [])
    if not isinstance(lts, list):
        rd.fail("lights", "an array of tables ([[lights]])", lts, True)
    for k, ld in enumerate(lts):
        key = f"lights[{k}]"
        rd.table(ld, key, {"kind", "position", "direction", "intensity"}, required=("kind",))
        kind = rd.string(ld, "kind", f"{key}.kind", choices=("point", "directional"))
        if kind == "point":
            if "direction" in ld:
                rd.fail(f"{key}.direction", "no direction for a point light (use position)")
            vec = rd.vector(ld, "position", f"{key}.position")
        else:
            if "position" in ld:
                rd.fail(f"{key}.position", "no position for a directional light (use direction)")
            vec = rd.vector(ld, "direction", f"{key}.direction")
            if not np.linalg.norm(vec) > 0:
                rd.fail(f"{key}.direction", "a non-zero vector", vec.tolist(), True)
        intensity = rd.number(ld, "intensity", f"{key}.intensity", default=1.0, lo=0.0)
        lights.append(Light(kind, vec, intensity))
        raw_lights.append({"kind": kind, "vector": vec.tolist(), "intensity": intensity})
    raw["lights"] = raw_lights

    rend = rd.table(data.get("render", {}), "render", {"ambient", "background"})
    ambient = rd.number(rend, "ambient", "render.ambient", default=0.1, lo=0.0)
    background = rd.vector(rend, "background", "render.background", default=[0.0, 0.0, 0.0])
    raw["render"] = {"ambient": ambient, "background": background.tolist()}
    return Scene(name=name, description=description, camera=camera, objects=objects, lights=lights,
                 ambient=ambient, background=background, source=source, raw=raw)


def _check_lengths(rd, obj, key):
    """Refuse an object whose size or position lies outside ``LENGTH_RANGE``."""
    lo, hi = LENGTH_RANGE
    with np.errstate(over="ignore", invalid="ignore"):
        size = obj.length_scale()
        t_lo, t_hi = obj.height_bounds
        reach = max(abs(t_lo), abs(t_hi)) * float(np.max(np.abs(obj.transform.scale)))
        c, r = obj.world_bounding_ball()
        far = float(np.max(np.abs(c))) + r
    if not lo <= size <= hi:
        rd.fail(key, f"an object size within {lo:g} .. {hi:g} world units (radius/size times scale; "
                     f"see idm.scene.LENGTH_RANGE)", size, True)
    if not (reach <= hi and far <= hi):
        rd.fail(f"{key}.displacement", f"heights and a position that keep the displaced object within "
                f"+-{hi:g} world units of the origin (see idm.scene.LENGTH_RANGE)", max(reach, far), True)


def _build_object(rd, od, key, base):
    if not isinstance(od, dict):
        rd.fail(key, "a table", od, True)
    surface_name = rd.string(od, "surface", f"{key}.surface", choices=tuple(SURFACES))
    allowed = _OBJECT_KEYS | _SURFACE_KEYS[surface_name]
    rd.table(od, key, allowed, required=("surface",))
    raw = {"surface": surface_name}
    if surface_name == "sphere":
        surface = SURFACES["sphere"](rd.number(od, "radius", f"{key}.radius", default=1.0, lo=0.0, lo_open=True))
    elif surface_name == "cylinder":
        r = rd.number(od, "radius", f"{key}.radius", default=1.0, lo=0.0, lo_open=True)
        z0 = rd.number(od, "z_min", f"{key}.z_min", default=-1.0)
        z1 = rd.number(od, "z_max", f"{key}.z_max", default=1.0)
        if not z1 > z0:
            rd.fail(f"{key}.z_max", f"a number > z_min = {z0:g}", z1, True)
        surface = SURFACES["cylinder"](r, z0, z1)
    elif surface_name == "cone":
        a = rd.number(od, "half_angle_deg", f"{key}.half_angle_deg", default=30.0, lo=0.0, lo_open=True)
        if not a < 90.0:
            rd.fail(f"{key}.half_angle_deg", "an angle in (0, 90) degrees", a, True)
        z0 = rd.number(od, "z_min", f"{key}.z_min", default=0.5, lo=0.0, lo_open=True)
        z1 = rd.number(od, "z_max", f"{key}.z_max", default=1.5)
        if not z1 > z0:
            rd.fail(f"{key}.z_max", f"a number > z_min = {z0:g}", z1, True)
        surface = SURFACES["cone"](a, z0, z1)
    else:
        size = rd.vector(od, "size", f"{key}.size", n=2, default=[2.0, 2.0])
        if not np.all(size > 0):
            rd.fail(f"{key}.size", "two positive numbers", size.tolist(), True)
        surface = SURFACES["plane"](size)
    raw.update(surface.params())

    translate = rd.vector(od, "translate", f"{key}.translate", default=[0.0, 0.0, 0.0])
    rotate = rd.vector(od, "rotate_deg", f"{key}.rotate_deg", default=[0.0, 0.0, 0.0])
    if isinstance(od.get("scale"), (int, float)) and not isinstance(od.get("scale"), bool):
        s = rd.number(od, "scale", f"{key}.scale")
        scale = np.array([s, s, s])
    else:
        scale = rd.vector(od, "scale", f"{key}.scale", default=[1.0, 1.0, 1.0])
    if not np.all(np.abs(scale) > 0):
        rd.fail(f"{key}.scale", "non-zero scale factors (the transform would be singular)", scale.tolist(), True)
    transform = Transform(translate, rotate, scale)
    if not np.all(np.isfinite(transform.M_inv)):
        rd.fail(f"{key}.scale", "an invertible transform", scale.tolist(), True)
    albedo = rd.vector(od, "albedo", f"{key}.albedo", default=[0.8, 0.8, 0.8])
    if np.any(albedo < 0):
        rd.fail(f"{key}.albedo", "non-negative numbers", albedo.tolist(), True)
    name = od.get("name", f"{surface_name}-{key[8:-1]}")
    if not isinstance(name, str):
        rd.fail(f"{key}.name", "a string", name, True)
    raw.update({"translate": translate.tolist(), "rotate_deg": rotate.tolist(), "scale": scale.tolist(),
                "albedo": albedo.tolist(), "name": name})

    texture, raw_disp = _build_texture(rd, od.get("displacement", {"texture": "constant"}),
                                       f"{key}.displacement", base, surface.periodic_u)
    raw["displacement"] = raw_disp
    t_min, _ = texture.bounds()
    try:
        surface.validate(t_min)
    except ValueError as exc:
        k, msg = exc.args
        rd.fail(f"{key}.{k}", msg.removeprefix("expected "))
    return SceneObject(surface, transform, texture, albedo, name), raw


def _build_texture(rd, dd, key, base, periodic_u):
    rd.table(dd, key, _DISPLACEMENT_KEYS, required=("texture",))
    tex = rd.string(dd, "texture", f"{key}.texture")
    params = dd.get("params", {})
    if not isinstance(params, dict):
        rd.fail(f"{key}.params", "a table", params, True)
    raw = {"texture": tex}
    try:
        if tex in GENERATORS:
            samples = generate(tex, params)
            raw["params"] = params
        else:
            if params:
                rd.fail(f"{key}.params", f"no params for an image file texture (generators: {', '.join(GENERATORS)})")
            path = Path(tex)
            if not path.is_absolute():
                path = base / path
            why = describe_missing(path)
            if why:
                rd.fail(f"{key}.texture", f"a built-in generator ({', '.join(GENERATORS)}) or an existing "
                        f"image file; {str(path)!r} {why}", hint=did_you_mean(tex, GENERATORS))
            samples = read_image(path)
            raw["file"] = str(path)
            raw["file_sha"] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except TextureError as exc:
        msg = str(exc)
        if msg.startswith("params."):
            sub, _, rest = msg.partition(": ")
            rd.fail(f"{key}.{sub}", rest.removeprefix("expected "))
        rd.fail(f"{key}.texture", f"a valid texture ({msg})")
    except SceneError:
        raise
    except limits.MemoryLimitError as exc:
        raise SceneError(f"{rd.source}: {key}.{'params.size' if tex in GENERATORS else 'texture'}: {exc}") from None
    except MemoryError:
        rd.fail(f"{key}.texture", f"a texture that fits in memory (building {tex!r} ran out of memory; "
                "use a smaller params.size or raise --memory-limit)")
    except Exception as exc:  # an unreadable file, a broken image
        rd.fail(f"{key}.texture", f"a readable image file ({type(exc).__name__}: {exc})")
    if not np.all(np.isfinite(samples)):
        rd.fail(f"{key}.texture", "finite heights (the texture holds NaN or inf)")

    tiles = dd.get("tiles", [1, 1])
    if (not isinstance(tiles, list) or len(tiles) != 2
            or any(isinstance(x, bool) or not isinstance(x, int) for x in tiles) or min(tiles) < 1):
        rd.fail(f"{key}.tiles", "[nu, nv], two positive integers", tiles, True)
    try:
        H0, W0 = samples.shape
        limits.check(limits.texture_bytes(H0, W0, tiles), f"{W0} x {H0} samples tiled {tiles[0]} x {tiles[1]}",
                     "fewer tiles or a smaller texture")
    except limits.MemoryLimitError as exc:
        raise SceneError(f"{rd.source}: {key}.tiles: {exc}") from None
    samples = np.tile(samples, (tiles[1], tiles[0]))
    scale = rd.number(dd, "scale", f"{key}.scale", default=1.0)
    offset = rd.number(dd, "offset", f"{key}.offset", default=0.0)
    interp = rd.string(dd, "interpolation", f"{key}.interpolation", default="bilinear", choices=INTERPOLATIONS)
    if not np.all(np.isfinite(scale * samples + offset)):
        rd.fail(f"{key}.scale", "a scale and offset that keep the heights finite")
    raw.update({"tiles": list(tiles), "scale": scale, "offset": offset, "interpolation": interp})
    texture = HeightTexture(samples, scale=scale, offset=offset, interpolation=interp,
                            periodic_u=periodic_u, source=tex)
    return texture, raw
