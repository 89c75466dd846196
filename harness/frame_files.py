"""Frames and camera rays as files, for renderers in any language (``docs/engines.md``).

``write_rays(scene, path)`` writes the scene's exact camera rays -- one origin and one unit
direction per pixel, row-major from the top-left pixel, the arrays of
``Camera.rays()`` -- with the lights and the shadow-ray convention, as ``.npz`` (float64,
exact) or OpenEXR (float32 channels ``origin.X`` .. ``direction.Z``; the camera's float64
parameters in the header).  ``read_frame(path, scene)`` reads a frame an outside renderer
wrote and returns an ``idm.Frame`` of the scene with ``FrameInfo`` saying what the file
gave and what was derived; ``write_frame(frame, path)`` writes one (``.npz`` with the
``Frame`` field names, or EXR in this project's layout or Blender's).

Accepted layouts:

* ``.npz`` (read with ``allow_pickle=False``: data, never code), members named like the
  ``Frame`` fields: ``hit`` (H, W) bool and ``t``, ``position``, ``normal`` are required
  (one of ``t`` / ``position`` may be left out: it is derived from the other along the
  pixel's ray); ``shadow`` (H, W, n_lights) bool, ``image`` (H, W, 3) linear RGB,
  ``shading_normal``, ``uv``, ``height``, ``object_id``, ``flags``, ``steps`` are optional.
* EXR, this project's layout: channels ``hit``, ``t``, ``position.X/Y/Z``,
  ``normal.X/Y/Z``, ``shading_normal.X/Y/Z``, ``uv.U/V``, ``height``, ``object_id``,
  ``shadow.0`` .. ``shadow.<n-1>``, ``image.R/G/B`` (``hit`` and ``shadow`` > 1/2 are True).
* EXR, Blender's multilayer layout (what Cycles writes with File Format OpenEXR
  MultiLayer): channels ``<ViewLayer>.<Pass>.<channel>`` with the passes (names from
  Cycles' ``list_render_passes``) ``Combined`` (RGBA), ``Depth`` (Z), ``Position`` (XYZ),
  ``Normal`` (XYZ), ``UV`` (UVA), ``IndexOB`` (X; ``Object Index`` in Blender 5, which
  writes each pass as a part of a multi-part file: every part is read).  A pixel is a hit where
  ``Combined.A > 1/2``; ``Position`` gives the hit points (else ``Depth``, Blender's
  distance along the camera's view axis, is turned into t along the pixel's ray);
  ``Normal`` is the normal (renormalised: Blender stores it in float32); ``IndexOB`` is
  the object id; the image is ``Combined`` composited over the scene's background
  (premultiplied alpha: rgb + (1 - A) background).  One view layer only (named by
  ``layer=`` where the file holds several).

Missing fields are derived from the hit points through the scene's own model: the object
(the one whose displaced surface the point is nearest, in height), (u, v) and height
through ``Surface.to_uvh`` and the texture, the shading normal as the contract's Blinn
normal at that (u, v); ``flags`` and ``steps`` are 0.  A missing ``shadow`` is reported as
not measured (the comparison's shadow metrics are NaN), a missing ``image`` is the
contract's shading of the frame's hits.

Rays: where the hit points lie on the camera's pixel-centre rays (within ``CENTRE_ULPS``
of rounding, at the precision of the file's positions) the reference is traced along
those very rays, as ``run`` does; where they are elsewhere inside their pixels (a
renderer's own jittered rays) the reference is traced along the rays from the eye through
the frame's hit points (``FrameInfo.rays``); a hit point outside its pixel, behind the
camera, or a camera recorded in the file that is not the scene's is not this scene's
frame.

Every problem is a ``FrameFileError`` (a ``UsageError``: one line naming the file and the
field, exit 2), raised before any pixel is read where the header tells (the sizes against
``idm.limits``), and before any rendering.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import UsageError

FORMATS = (".npz", ".exr")

CENTRE_ULPS = 16
"""How far (in units of the positions' machine epsilon, times |P| + |eye|, seen from the eye)
a hit point may lie off its pixel's centre ray and still count as on it: the file's own
rounding of P (1), the renderer's o + t d (2 per component, over |o| + |t d|), the camera
direction's normalisation (4) and this module's projection (P - eye, three dot products and
a division: 5) add up to 12; 16 leaves room."""

FRAME_BYTES_PER_PIXEL = 1024
"""Bytes per pixel while a frame is read and completed (every field in float64, the file's
own arrays, the derived fields' temporaries): as ``idm.limits.PIXEL_BYTES`` for one frame."""

REQUIRED = ("hit", "normal")
OPTIONAL = ("t", "position", "shading_normal", "uv", "height", "object_id", "flags", "steps", "shadow", "image",
            "bound", "uncertain", "shadow_uncertain")
_TRAILING = {"position": 3, "normal": 3, "shading_normal": 3, "uv": 2, "image": 3}
BLENDER_PASSES = {"Combined": "RGBA", "Depth": "Z", "Position": "XYZ", "Normal": "XYZ", "UV": "UVA", "IndexOB": "X"}
"""Blender's pass names and channel letters (Cycles' ``list_render_passes``) this reader uses."""
BLENDER_PASS_ALIASES = {"IndexOB": ("Object Index",)}
"""Other names of those passes in Blender's files (Blender 5 writes ``Object Index``)."""

SHADOW_CONVENTION = (
    "shadow rays start at the hit point P (no offset) toward each light: blocked when the open segment "
    "0 < t < |L - P| (point light at L) or t > 0 (directional light, toward -direction) meets any displaced "
    "surface; a renderer must not count the surface P lies on at P itself (docs/design.md, Shadows)")


class FrameFileError(UsageError):
    """A frame or rays file that cannot be used: one line naming the file and the field (exit 2)."""


@dataclass
class FrameInfo:
    """What ``read_frame`` found: the file's format and layout, the fields it gave and the
    ones derived, and which rays the frame was rendered along."""

    path: str
    format: str                          # "npz" | "exr"
    layout: str                          # "frame" | "blender"
    given: list = field(default_factory=list)
    derived: list = field(default_factory=list)
    shadow_given: bool = True
    rays: str = "centre"                 # "centre": the camera's pixel-centre rays; "own": through the hit points
    off_centre_pixels: int = 0
    max_offset_px: float = 0.0

    def describe(self):
        """One sentence for the report."""
        rays = ("the camera's pixel-centre rays (as run)" if self.rays == "centre" else
                f"the renderer's own rays, from the eye through its hit points ({self.off_centre_pixels} hit "
                f"pixels off the pixel centres, up to {self.max_offset_px:.3g} px)")
        text = (f"frame file {self.path} ({self.format}, {self.layout} layout): given {', '.join(self.given)}"
                + (f"; derived from the hit points: {', '.join(self.derived)}" if self.derived else "")
                + f"; the reference traced along {rays}")
        if not self.shadow_given:
            text += "; no shadow in the file: shadow metrics not measured"
        return text

    def to_dict(self):
        return {"path": self.path, "format": self.format, "layout": self.layout, "given": self.given,
                "derived": self.derived, "shadow_given": self.shadow_given, "rays": self.rays,
                "off_centre_pixels": self.off_centre_pixels, "max_offset_px": self.max_offset_px}


def _fail(path, key, expected):
    raise FrameFileError(f"{path}: {key}: {expected}")


def _check_size(path, W, H, what):
    from idm import limits

    try:
        limits.check(float(W) * float(H) * FRAME_BYTES_PER_PIXEL, f"{path}: {what} of {W} x {H} pixels",
                     "a smaller frame")
    except limits.MemoryLimitError as exc:
        raise FrameFileError(str(exc)) from None


def _suffix(path):
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise FrameFileError(f"{path}: file: expected a name ending in {' or '.join(FORMATS)}, got {suffix or 'none'!r}")
    return suffix


# --------------------------------------------------------------------------- rays

def write_rays(scene, path):
    """Write the scene's camera rays (and the lights, the shadow convention) to ``path``
    (.npz exact float64; .exr float32 channels).  Returns the path.  The file is written to a
    temporary name and renamed (complete or not at all)."""
    suffix = _suffix(path)
    W, H = scene.camera.resolution
    origins, directions = scene.camera.rays()
    cam = scene.camera
    meta = {"scene": scene.name, "resolution": [int(W), int(H)], "eye": cam.eye.tolist(),
            "forward": cam.forward.tolist(), "right": cam.right.tolist(), "true_up": cam.true_up.tolist(),
            "tan_half_fov_y": cam._tan_half(), "order": "row-major from the top-left pixel, [y, x]",
            "t": "t along the unit direction; a hit is the first root with t > 0",
            "lights": [{"kind": lt.kind, "vector": lt.vector.tolist(), "intensity": lt.intensity}
                       for lt in scene.lights],
            "shadow_convention": SHADOW_CONVENTION}
    if suffix == ".npz":
        kinds = np.array([lt.kind for lt in scene.lights], dtype="U11").reshape(-1)
        vectors = np.array([lt.vector for lt in scene.lights], np.float64).reshape(-1, 3)
        _atomic(path, lambda fh: np.savez(fh, origin=origins.reshape(H, W, 3), direction=directions.reshape(H, W, 3),
                                          light_kind=kinds, light_vector=vectors,
                                          light_intensity=np.array([lt.intensity for lt in scene.lights], np.float64),
                                          shadow_convention=np.array(SHADOW_CONVENTION),
                                          meta=np.array(json.dumps(meta))))
    else:
        channels = {f"origin.{c}": origins[:, i] for i, c in enumerate("XYZ")}
        channels.update({f"direction.{c}": directions[:, i] for i, c in enumerate("XYZ")})
        _write_exr(path, W, H, channels, {"idm_harness:rays": json.dumps(meta)})
    return Path(path)


def _atomic(path, write):
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_exr(path, W, H, channels, attributes=None):
    """One-part float32 EXR with the named (H*W,) channels, written atomically."""
    import os
    import tempfile

    import OpenImageIO as oiio

    names = list(channels)
    data = np.stack([np.asarray(channels[n], np.float32).reshape(H, W) for n in names], axis=-1)
    spec = oiio.ImageSpec(int(W), int(H), len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")
    for k, v in (attributes or {}).items():
        spec.attribute(k, v)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise OSError(f"cannot write {path}: {oiio.geterror()}")
        ok = out.write_image(np.ascontiguousarray(data))
        out.close()
        if not ok:
            raise OSError(f"cannot write {path}: {oiio.geterror()}")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------- writing frames

def write_frame(frame, path, layout="frame", scene=None, view_layer="ViewLayer"):
    """Write ``frame`` (an ``idm.Frame``) to ``path``: .npz with every Frame field (exact), or EXR
    (float32) in this project's layout (``layout="frame"``) or Blender's (``"blender"``: the
    Combined, Depth, Position, Normal, UV and IndexOB passes of ``view_layer``; needs the scene
    for the depth along the camera's view axis)."""
    from dataclasses import fields as dc_fields

    from idm.hits import Frame

    suffix = _suffix(path)
    H, W = frame.hit.shape
    if suffix == ".npz":
        arrays = {f.name: np.asarray(getattr(frame, f.name)) for f in dc_fields(Frame)
                  if f.name != "stats" and getattr(frame, f.name) is not None}
        _atomic(path, lambda fh: np.savez_compressed(fh, **arrays))
        return Path(path)
    hit = np.asarray(frame.hit, bool).reshape(-1)
    ch = {}
    if layout == "frame":
        ch["hit"] = hit.astype(np.float32)
        ch["t"] = frame.t.reshape(-1)
        for name, comps in (("position", "XYZ"), ("normal", "XYZ"), ("shading_normal", "XYZ"), ("uv", "UV"),
                            ("image", "RGB")):
            a = getattr(frame, name).reshape(-1, len(comps))
            ch.update({f"{name}.{c}": a[:, i] for i, c in enumerate(comps)})
        ch["height"] = frame.height.reshape(-1)
        ch["object_id"] = frame.object_id.reshape(-1).astype(np.float32)
        sh = frame.shadow.reshape(H * W, -1)
        ch.update({f"shadow.{k}": sh[:, k].astype(np.float32) for k in range(sh.shape[1])})
    elif layout == "blender":
        if scene is None:
            raise ValueError("write_frame: layout 'blender' needs the scene (Depth is along its camera's view axis)")
        L = view_layer
        img = frame.image.reshape(-1, 3)
        bg = np.broadcast_to(np.asarray(scene.background, np.float64), (3,))
        alpha = hit.astype(np.float64)
        for i, c in enumerate("RGB"):               # premultiplied: misses are transparent
            ch[f"{L}.Combined.{c}"] = np.where(hit, img[:, i], 0.0)
        ch[f"{L}.Combined.A"] = alpha
        pos = frame.position.reshape(-1, 3)
        depth = (pos - scene.camera.eye) @ scene.camera.forward
        ch[f"{L}.Depth.Z"] = np.where(hit, depth, 1e10)      # Blender's depth of the background
        nrm = frame.normal.reshape(-1, 3)
        uv = frame.uv.reshape(-1, 2)
        for i, c in enumerate("XYZ"):
            ch[f"{L}.Position.{c}"] = np.where(hit, pos[:, i], 0.0)
            ch[f"{L}.Normal.{c}"] = np.where(hit, nrm[:, i], 0.0)
        ch[f"{L}.UV.U"], ch[f"{L}.UV.V"] = np.where(hit, uv[:, 0], 0.0), np.where(hit, uv[:, 1], 0.0)
        ch[f"{L}.UV.A"] = alpha
        ch[f"{L}.IndexOB.X"] = np.where(hit, frame.object_id.reshape(-1), 0).astype(np.float32)
    else:
        raise ValueError(f"layout: expected 'frame' or 'blender', got {layout!r}")
    _write_exr(path, W, H, ch)
    return Path(path)


# --------------------------------------------------------------------------- reading frames

def _npz_arrays(path):
    """Member name -> array of an .npz, each member's header (shape, dtype) checked before its
    data is read; object arrays are refused (allow_pickle=False)."""
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise FrameFileError(f"{path}: file: expected a readable .npz (a zip of .npy arrays), "
                             f"got {type(exc).__name__}: {exc}") from None
    headers = {}
    with zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                continue
            name = info.filename[:-4]
            try:
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    shape, _, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                                       else np.lib.format.read_array_header_2_0(fh))
            except Exception as exc:
                raise FrameFileError(f"{path}: {name}: expected a .npy array header ({type(exc).__name__}: {exc})") \
                    from None
            headers[name] = (tuple(shape), np.dtype(dtype))
    hit = headers.get("hit")
    if hit is None:
        raise FrameFileError(f"{path}: hit: expected an (H, W) bool array (the Frame field names), got members "
                             f"{', '.join(sorted(headers)) or 'none'}")
    if len(hit[0]) != 2:
        raise FrameFileError(f"{path}: hit: expected an (H, W) array, got shape {hit[0]}")
    H, W = hit[0]
    _check_size(path, W, H, "a frame")
    total = 0
    for name, (shape, dtype) in headers.items():
        if dtype.hasobject:
            raise FrameFileError(f"{path}: {name}: expected numbers or booleans, got dtype {dtype} (object arrays "
                                 f"are code, not data)")
        total += math.prod(shape) * dtype.itemsize
    from idm import limits

    try:
        limits.check(total + float(W) * H * FRAME_BYTES_PER_PIXEL, f"{path}: its arrays", "a smaller frame")
    except limits.MemoryLimitError as exc:
        raise FrameFileError(str(exc)) from None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in headers if name in REQUIRED + OPTIONAL}
    except Exception as exc:
        raise FrameFileError(f"{path}: file: expected readable arrays ({type(exc).__name__}: {exc})") from None


def _exr_channels(path, layer=None):
    """(channel name -> (H, W) float64, layout) of an EXR, its header checked before reading."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise FrameFileError(f"{path}: file: expected a readable OpenEXR file ({' '.join(oiio.geterror().split())})")
    try:
        parts = []                             # Blender 5 writes one part (subimage) per pass
        while inp.seek_subimage(len(parts), 0):
            parts.append(inp.spec())
        spec = parts[0]
        W, H, C = spec.width, spec.height, sum(p.nchannels for p in parts)
        if W < 1 or H < 1:
            raise FrameFileError(f"{path}: file: expected pixels, got {W} x {H}")
        if any((p.width, p.height) != (W, H) for p in parts):
            raise FrameFileError(f"{path}: file: expected every part of {W} x {H} pixels")
        _check_size(path, W, H, f"a frame of {C} channels")
        from idm import limits

        try:
            limits.check(float(W) * H * C * 12, f"{path}: {C} channels", "a file with fewer channels")
        except limits.MemoryLimitError as exc:
            raise FrameFileError(str(exc)) from None
        channels = {}
        for k, part in enumerate(parts):
            names = list(part.channelnames)
            formats = list(part.channelformats) or [part.format] * part.nchannels
            pixels = inp.read_image(k, 0, 0, part.nchannels, oiio.FLOAT)
            if pixels is None:
                raise FrameFileError(f"{path}: file: cannot decode pixels "
                                     f"({' '.join((inp.geterror() or '').split())})")
            px = np.asarray(pixels, np.float32).reshape(H, W, part.nchannels)
            # each channel at its stored precision (float32, or float16 for half channels): the
            # tolerances on normals and on the rays' rounding follow it
            channels.update({n: px[..., i].astype(np.float16 if formats[i].basetype == oiio.HALF else np.float32)
                             for i, n in enumerate(names)})
    finally:
        inp.close()
    return _exr_layout(path, channels, layer)


def _exr_layout(path, channels, layer):
    """Map EXR channels to Frame field arrays (see the module docstring)."""
    names = list(channels)
    layers = sorted({n.rsplit(".", 2)[0] for n in names if n.count(".") >= 2 and n.rsplit(".", 2)[1] in BLENDER_PASSES})
    out = {}
    if layers:                                             # Blender multilayer
        if layer is None:
            if len(layers) > 1:
                _fail(path, "view layer", f"expected one view layer (or name one), got {', '.join(layers)}")
            layer = layers[0]
        elif layer not in layers:
            _fail(path, "view layer", f"expected one of {', '.join(layers)}, got {layer!r}")

        def pas(name, required=False):
            comps = BLENDER_PASSES[name]
            for alias in BLENDER_PASS_ALIASES.get(name, ()):
                if all(f"{layer}.{alias}.{c}" in channels for c in comps):
                    name = alias
            keys = [f"{layer}.{name}.{c}" for c in comps]
            if not all(k in channels for k in keys):
                if required:
                    _fail(path, f"{layer}.{name}", f"expected the {name} pass (channels {', '.join(keys)}); "
                          f"the file has {', '.join(sorted(names)[:12])}{' ...' if len(names) > 12 else ''}")
                return None
            return np.stack([channels[k] for k in keys], axis=-1)

        comb = pas("Combined", required=True)
        normal = pas("Normal", required=True)
        out["hit"] = comb[..., 3] > 0.5
        out["_combined"] = comb
        out["normal"] = normal
        pos, depth = pas("Position"), pas("Depth")
        if pos is not None:
            out["position"] = pos
        elif depth is not None:
            out["_depth"] = depth[..., 0]
        else:
            _fail(path, f"{layer}.Position", "expected the Position pass (or Depth) for the hit points")
        uv = pas("UV")
        if uv is not None:
            out["uv"] = uv[..., :2]
        idx = pas("IndexOB")
        if idx is not None:
            out["object_id"] = np.rint(idx[..., 0]).astype(np.int64)
        return out, "blender"
    if "hit" not in channels:
        _fail(path, "hit", f"expected a 'hit' channel (this project's layout) or Blender's passes "
              f"(<ViewLayer>.Combined.A ...), got {', '.join(sorted(names)[:12])}")
    out["hit"] = channels["hit"] > 0.5
    for name in ("t", "height"):
        if name in channels:
            out[name] = channels[name]
    if "object_id" in channels:
        out["object_id"] = np.rint(channels["object_id"]).astype(np.int64)
    for name, comps in (("position", "XYZ"), ("normal", "XYZ"), ("shading_normal", "XYZ"), ("uv", "UV"),
                        ("image", "RGB")):
        keys = [f"{name}.{c}" for c in comps]
        if all(k in channels for k in keys):
            out[name] = np.stack([channels[k] for k in keys], axis=-1)
        elif any(k in channels for k in keys):
            _fail(path, name, f"expected channels {', '.join(keys)}, got only some")
    sh = sorted((int(n.split(".", 1)[1]), n) for n in names if n.startswith("shadow.") and n[7:].isdigit())
    if sh:
        out["shadow"] = np.stack([channels[n] > 0.5 for _, n in sh], axis=-1)
    return out, "frame"


def read_frame(path, scene, layer=None):
    """The frame an outside renderer wrote to ``path``, as an ``idm.Frame`` of ``scene``.

    Returns (frame, info, rays): ``info`` a ``FrameInfo``; ``rays`` None where the frame is on
    the camera's pixel-centre rays, else (origins, directions), (H*W, 3) each, the rays through
    its hit points (and the pixel centres where it misses) along which the reference is to be
    traced.  Raises ``FrameFileError`` (one line, exit 2) for any file that is not a frame of
    this scene.
    """
    path_text = str(path)
    p = Path(path)
    suffix = _suffix(p)
    if not p.is_file():
        raise FrameFileError(f"{path_text}: file: expected an existing frame file")
    if suffix == ".npz":
        arrays, layout = _npz_arrays(p), "frame"
        fmt = "npz"
    else:
        arrays, layout = _exr_channels(p, layer)
        fmt = "exr"
    return _complete(path_text, fmt, layout, arrays, scene)


def _complete(path, fmt, layout, arrays, scene):
    from idm.engine import Occlusion  # noqa: F401  (the model only)
    from idm.hits import Frame, Hits

    from .engine_check import check_frame

    W, H = scene.camera.resolution
    hit = np.asarray(arrays["hit"])
    if hit.shape != (H, W):
        _fail(path, "hit", f"expected the scene's {W} x {H} pixels ((H, W) = ({H}, {W})), got shape {hit.shape}")
    if hit.dtype.kind != "b":
        _fail(path, "hit", f"expected a bool array, got dtype {hit.dtype}")
    given = [k for k in arrays if not k.startswith("_")]
    for name in ("normal",) if layout == "blender" else REQUIRED:
        if name not in arrays:
            _fail(path, name, "expected this field (the required fields: hit, normal, and t or position)")
    for name, a in arrays.items():
        if name.startswith("_") or name == "hit":
            continue
        a = np.asarray(a)
        want = (H, W) + ((_TRAILING[name],) if name in _TRAILING else ())
        if name in ("shadow", "shadow_uncertain"):
            want = (H, W, len(scene.lights))
        if a.shape != want:
            _fail(path, name, f"expected shape {want}, got {a.shape}")
        kind = "b" if name in ("shadow", "uncertain", "shadow_uncertain") else "iu" if name in (
            "object_id", "flags", "steps") else "f"
        if a.dtype.kind not in kind and not (kind == "f" and a.dtype.kind in "iu"):
            _fail(path, name, f"expected {'bool' if kind == 'b' else 'integer' if kind == 'iu' else 'float'} values, "
                  f"got dtype {a.dtype}")
    h = hit.astype(bool)
    cam = scene.camera
    origins, centre = cam.rays()
    centre = centre.reshape(H, W, 3)
    pos_dtype = np.asarray(arrays["position"]).dtype if "position" in arrays else np.dtype(np.float64)
    if pos_dtype.kind != "f":
        pos_dtype = np.dtype(np.float64)
    derived = []
    if "position" in arrays:
        position = np.asarray(arrays["position"], np.float64)
        if not np.all(np.isfinite(position[h])):
            _fail(path, "position", f"expected finite hit points at every hit pixel, got NaN or inf at "
                  f"{int((~np.all(np.isfinite(position[h]), axis=-1)).sum())} of them")
    elif "t" in arrays or "_depth" in arrays:
        if "t" in arrays:
            t_given = np.asarray(arrays["t"], np.float64)
        else:                                   # Blender's Depth: along the view axis
            t_given = arrays["_depth"].astype(np.float64) / (centre @ cam.forward)
        if not np.all(np.isfinite(t_given[h])):
            _fail(path, "t", "expected finite t at every hit pixel, got NaN or inf")
        position = cam.eye + t_given[..., None] * centre
        derived.append("position")
    else:
        _fail(path, "position", "expected position or t (one of them is required)")
    position = np.where(h[..., None], position, np.nan)
    rays, n_off, max_off = _frame_rays(path, scene, position, h, pos_dtype, origins, centre)
    d = centre if rays is None else rays[1].reshape(H, W, 3)
    if "t" in arrays and "position" in arrays:
        t = np.asarray(arrays["t"], np.float64)
    else:
        q = position - cam.eye
        t = np.sqrt(np.sum(q * q, axis=-1))
        if "t" not in arrays:
            derived.append("t")
    t = np.where(h, t, np.inf)

    normal = _unit_field(path, arrays, "normal", h, strict=layout != "blender")

    n_obj = len(scene.objects)
    if "object_id" in arrays:
        object_id = np.where(h, np.asarray(arrays["object_id"], np.int64), -1)
        if np.any((object_id[h] < 0) | (object_id[h] >= n_obj)):
            _fail(path, "object_id", f"expected object ids 0 .. {n_obj - 1} at the hit pixels")
    else:
        object_id = None
    uv, height, shading_normal, object_id, more = _attributes(scene, position, h, object_id, arrays, path)
    derived += [f for f in more if f not in arrays]
    flags = np.asarray(arrays.get("flags", np.zeros((H, W), np.uint32)), np.uint32)   # may be set at misses
    steps = np.asarray(arrays.get("steps", np.zeros((H, W), np.int64)), np.int64)
    for name in ("flags", "steps"):
        if name not in arrays:
            derived.append(name)
    shadow_given = "shadow" in arrays
    shadow = np.asarray(arrays["shadow"], bool) & h[..., None] if shadow_given else \
        np.zeros((H, W, len(scene.lights)), bool)
    frame_fields = dict(hit=h, t=t, position=position, normal=normal, shading_normal=shading_normal, uv=uv,
                        height=height, object_id=object_id, flags=flags, steps=steps, shadow=shadow)
    if "image" in arrays:
        image = np.asarray(arrays["image"], np.float64)
    elif "_combined" in arrays:
        comb = arrays["_combined"].astype(np.float64)
        bg = np.broadcast_to(np.asarray(scene.background, np.float64), (3,))
        image = comb[..., :3] + (1.0 - comb[..., 3:4]) * bg
        given.append("image")
    else:
        from idm.shading import shade

        hits = Hits(**{k: v.reshape((H * W,) + v.shape[2:]) for k, v in frame_fields.items() if k != "shadow"})
        image = shade(scene, hits, d.reshape(-1, 3), shadow.reshape(H * W, -1)).reshape(H, W, 3)
        derived.append("image")
    if not np.all(np.isfinite(image)):
        _fail(path, "image", "expected finite values at every pixel, got NaN or inf")
    frame = Frame(**frame_fields, image=image, stats={"engine": "frame file", "engine_name": "frame",
                                                      "frame_file": path})
    problem = check_frame(frame, scene)
    if problem:
        field_name = problem.split(" ", 1)[0]
        _fail(path, field_name, f"expected a frame of the contract: {problem}")
    info = FrameInfo(path=path, format=fmt, layout=layout, given=sorted(given), derived=derived,
                     shadow_given=shadow_given, rays="centre" if rays is None else "own", off_centre_pixels=n_off,
                     max_offset_px=max_off)
    frame.stats["frame_file_info"] = info.to_dict()
    return frame, info, rays


def _frame_rays(path, scene, position, h, dtype, origins, centre):
    """(None | (origins, directions), pixels off centre, largest offset in pixels); see the
    module docstring.  A hit point outside its own pixel or behind the eye is an error."""
    cam = scene.camera
    W, H = cam.resolution
    if not h.any():
        return None, 0, 0.0
    ys, xs = np.nonzero(h)
    q = position[h] - cam.eye
    z = q @ cam.forward
    if np.any(~(z > 0)):
        k = int(np.flatnonzero(~(z > 0))[0])
        _fail(path, "position", f"expected hit points in front of the scene's camera, got one behind it at pixel "
              f"(x {xs[k]}, y {ys[k]}): not a frame of this scene's camera")
    tan = cam._tan_half()
    sx, sy = (q @ cam.right) / z, (q @ cam.true_up) / z
    fx = (sx / (tan * W / H) + 1.0) * W / 2.0 - 0.5
    fy = (1.0 - sy / tan) * H / 2.0 - 0.5
    off = np.maximum(np.abs(fx - xs), np.abs(fy - ys))
    eps = np.finfo(dtype).eps
    pixel_side = z * 2.0 * tan / H                      # a pixel's side at the point's depth
    tol = CENTRE_ULPS * eps * (np.linalg.norm(position[h], axis=-1) + np.linalg.norm(cam.eye)) / pixel_side
    outside = off > 0.5 + tol
    if np.any(outside):
        k = int(np.argmax(off))
        _fail(path, "position", f"expected each hit point on a ray through its own pixel, got {int(outside.sum())} "
              f"hit pixels outside theirs (pixel (x {xs[k]}, y {ys[k]}) is {off[k]:.3g} px from its centre): "
              f"not a frame of this scene's camera")
    on_centre = off <= tol
    if np.all(on_centre):
        return None, 0, float(off.max())
    d = centre.reshape(-1, 3).copy()
    rows = np.flatnonzero(h.reshape(-1))
    d[rows] = q / np.linalg.norm(q, axis=-1)[:, None]
    return (origins, d), int((~on_centre).sum()), float(off.max())


def _unit_field(path, arrays, name, h, strict):
    """A normal field as float64, NaN at misses.  ``strict``: unit length at the hit pixels to
    within ``engine_check.UNIT_ULPS`` of the file's own precision (then renormalised in float64
    where that precision is narrower); else (Blender's Normal pass, an average over samples)
    any non-zero length, renormalised."""
    from .engine_check import UNIT_ULPS

    stored = np.asarray(arrays[name])
    dtype = stored.dtype if stored.dtype.kind == "f" else np.dtype(np.float64)
    n = stored.astype(np.float64)
    if not np.all(np.isfinite(n[h])):
        _fail(path, name, "expected finite normals at every hit pixel, got NaN or inf")
    length = np.sqrt(np.sum(n * n, axis=-1))
    if strict:
        off = h & (np.abs(length - 1.0) > UNIT_ULPS * np.finfo(dtype).eps)
        if np.any(off):
            y, x = np.argwhere(off)[0]
            _fail(path, name, f"expected unit normals (to {UNIT_ULPS} eps of {dtype}) at every hit pixel, got "
                  f"{int(off.sum())} that are not (|{name}| = {length[y, x]:.9g} at pixel (x {x}, y {y}))")
    elif np.any(length[h] == 0):
        _fail(path, name, "expected non-zero normals at every hit pixel")
    if dtype != np.float64 or not strict:
        n = n / np.where(length > 0, length, 1.0)[..., None]
    return np.where(h[..., None], n, np.nan)


def _attributes(scene, position, h, object_id, arrays, path=""):
    """uv, height, shading normal and object id at the hit points: the file's where it gives
    them, else derived through the scene's model (see the module docstring)."""
    from idm.shading import surface_attributes

    H, W = h.shape
    rows = np.flatnonzero(h.reshape(-1))
    P = position.reshape(-1, 3)[rows]
    derived = []
    n_obj = len(scene.objects)
    if object_id is None:
        derived.append("object_id")
        if n_obj == 1:
            ids = np.zeros(len(rows), np.int64)
        else:                                   # the object whose displaced surface is nearest in height
            best = np.full(len(rows), np.inf)
            ids = np.zeros(len(rows), np.int64)
            for k, obj in enumerate(scene.objects):
                u, v, hh = obj.surface.to_uvh(obj.transform.to_local(P))
                with np.errstate(invalid="ignore"):
                    T, _, _ = obj.texture.evaluate(u, np.clip(v, 0.0, 1.0))
                    gap = np.where(obj.surface.in_domain(u, v), np.abs(hh - T), np.inf)
                closer = gap < best
                ids[closer], best[closer] = k, gap[closer]
        object_id = np.full(H * W, -1, np.int64)
        object_id[rows] = ids
        object_id = object_id.reshape(H, W)
    ids = object_id.reshape(-1)[rows]
    uv = np.full((H * W, 2), np.nan)
    height = np.full(H * W, np.nan)
    shading = np.full((H * W, 3), np.nan)
    uv_given = "uv" in arrays
    if uv_given:
        uv[rows] = np.asarray(arrays["uv"], np.float64).reshape(-1, 2)[rows]
    else:
        derived.append("uv")
    for k, obj in enumerate(scene.objects):
        sel = rows[ids == k]
        if not len(sel):
            continue
        if not uv_given:
            u, v, _ = obj.surface.to_uvh(obj.transform.to_local(position.reshape(-1, 3)[sel]))
            uv[sel] = np.stack([u, np.clip(v, 0.0, 1.0)], axis=-1)
        _, ns, T = surface_attributes(obj, uv[sel])
        shading[sel] = ns
        height[sel] = T
    if "height" in arrays:
        height = np.where(h.reshape(-1), np.asarray(arrays["height"], np.float64).reshape(-1), np.nan)
    else:
        derived.append("height")
    if "shading_normal" in arrays:
        shading = _unit_field(path, arrays, "shading_normal", h, strict=True).reshape(-1, 3)
    else:
        derived.append("shading_normal")
    return uv.reshape(H, W, 2), height.reshape(H, W), shading.reshape(H, W, 3), object_id, derived


__all__ = ["BLENDER_PASSES", "CENTRE_ULPS", "FORMATS", "FrameFileError", "FrameInfo", "SHADOW_CONVENTION",
           "read_frame", "write_frame", "write_rays"]
