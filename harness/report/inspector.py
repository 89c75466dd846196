"""Per-pixel data for the report's pixel inspector, packed compactly into the page.

Layout: a JSON manifest (``<script type="application/json" id="inspector-meta">``)
and one base64 blob (``<script type="application/octet-stream"
id="inspector-data">``).  The blob is the concatenation of typed arrays, each
byte-shuffled (byte k of every element stored together, which makes float data
compress well) and the whole deflated (zlib format, decoded in the browser by
``DecompressionStream("deflate")``).  The manifest lists each array's name,
dtype, components per pixel and byte offset.

Sizes, to keep a 512x512 report reasonable (about 8 MB of base64 for the
fig13-cube scene): per engine t, height, uv (float32), normals (float16), flags
and steps (uint16 unless a value needs uint32), object id (int8, or int16/int32 past 127 objects), shadow bits
(uint8 up to 8 lights) and the sRGB colour (uint8); for bump mapping only t,
object id, shading normal, (u, v) (where it looked the texture up), shadows and colour (its geometry is the undisplaced
surface); the error maps as float32, angles and image errors as float16.  The hit position is not stored: the inspector rebuilds it as
eye + t·d from the camera in the manifest (the position error map holds the
exact |ΔP|).
"""

from __future__ import annotations

import base64
import zlib

import numpy as np

from idm.hits import FLAG_NAMES
from idm.shading import srgb_preview

from .html import json_for_script


def _shuffle(a):
    b = np.frombuffer(np.ascontiguousarray(a).tobytes(), np.uint8)
    size = a.dtype.itemsize
    return b.reshape(-1, size).T.tobytes() if size > 1 else b.tobytes()


BUMP_FIELDS = ("t", "object_id", "shading_normal", "uv", "shadow", "rgb")   # the rest is the base surface's
HALF_MAPS = ("normal_angle_deg", "shading_normal_angle_deg", "blinn_vs_geometric_deg", "image_error", "image_flip")


def _engine_arrays(frame, n_lights):
    H, W = frame.hit.shape
    n = H * W
    hit = np.asarray(frame.hit, bool).ravel()
    t = _compact(np.where(hit, frame.t.ravel(), np.nan))
    flags = np.asarray(frame.flags, np.uint32).ravel()
    fdt = np.uint16 if flags.size == 0 or int(flags.max()) < 65536 else np.uint32
    shadow = np.asarray(frame.shadow, bool).reshape(n, -1)[:, :min(n_lights, 32)]
    bits = np.zeros(n, np.uint32)
    for k in range(shadow.shape[1]):
        bits |= shadow[:, k].astype(np.uint32) << np.uint32(k)
    sdt = np.uint8 if n_lights <= 8 else np.uint16 if n_lights <= 16 else np.uint32
    return {
        "t": (t, 1),
        "normal": (np.asarray(frame.normal, np.float64).reshape(n, 3).astype(np.float16), 3),
        "shading_normal": (np.asarray(frame.shading_normal, np.float64).reshape(n, 3).astype(np.float16), 3),
        "uv": (np.asarray(frame.uv, np.float64).reshape(n, 2).astype(np.float32), 2),
        "height": (_compact(np.asarray(frame.height, np.float64).ravel()), 1),
        "object_id": (_object_ids(frame.object_id), 1),
        "flags": (flags.astype(fdt), 1),
        "steps": (_steps(frame.steps), 1),
        "shadow": (bits.astype(sdt), 1),
        "rgb": (srgb_preview(frame.image).reshape(n, 3), 3),
        # the engine's proven bound on its own hit (NaN: not certified) and what it could not prove:
        # bit 0 the hit, bit 1 a shadow
        "bound": (np.asarray(frame.bound, np.float64).ravel().astype(np.float32), 1),
        "uncertain": ((np.asarray(frame.uncertain, bool).ravel().astype(np.uint8)
                       | (np.asarray(frame.shadow_uncertain, bool).reshape(n, -1).any(axis=1).astype(np.uint8)
                          << 1)), 1),
    }


def _compact(values, small=np.float32):
    """``values`` as float32, or float64 where a finite value would overflow float32 (a scene
    1e99 across: its t and position errors would show as infinity in the inspector)."""
    a = np.asarray(values, np.float64)
    finite = a[np.isfinite(a)]
    fits = finite.size == 0 or float(np.max(np.abs(finite))) < float(np.finfo(small).max)
    return a.astype(small if fits else np.float64)


def _object_ids(ids):
    """Object ids in the smallest signed type that holds them all (int8 up to 127 objects;
    never clipped: a clipped id names, and looks up texels in, the wrong object)."""
    a = np.asarray(ids).ravel()
    top = int(a.max()) if a.size else 0
    dt = np.int8 if top <= 127 else np.int16 if top <= 32767 else np.int32
    return a.astype(dt)


def _steps(steps):
    s = np.clip(np.asarray(steps).ravel(), 0, 2**32 - 1)
    return s.astype(np.uint16 if s.size == 0 or int(s.max()) < 65536 else np.uint32)


def pack(result, maps_meta):
    """(manifest dict, base64 text) for one SceneResult.

    maps_meta : [(map name, label, unit)] of the error maps to include (IDM vs reference)
    """
    scene = result.scene
    cmp = result.comparison
    W, H = scene.camera.resolution
    n_lights = max(len(scene.lights), 1)
    arrays = []
    engines = [e for e in ("idm", "reference", "bump") if e in result.frames]
    for e in engines:
        for name, (a, comps) in _engine_arrays(result.frames[e], n_lights).items():
            if e != "bump" or name in BUMP_FIELDS:
                arrays.append((f"{e}.{name}", a, comps))
    for name, _, _ in maps_meta:
        dt = np.float16 if name in HALF_MAPS else np.float32
        values = np.asarray(cmp.maps[name], np.float64).ravel()
        arrays.append((f"err.{name}", values.astype(dt) if dt == np.float16 else _compact(values), 1))
    if result.bump_comparison is not None:
        arrays.append(("bump_err.image_error",
                       np.asarray(result.bump_comparison.maps["image_error"]).ravel().astype(np.float16), 1))
    m = cmp.masks
    bits = (m["coverage_mismatch"].astype(np.uint8) | (m["near_silhouette"].astype(np.uint8) << 1)
            | (m["shadow_mismatch"].any(axis=-1).astype(np.uint8) << 2)
            | (m["near_shadow_boundary"].any(axis=-1).astype(np.uint8) << 3))
    arrays.append(("mask", bits.ravel(), 1))

    manifest_arrays, chunks, offset = [], [], 0
    for name, a, comps in arrays:
        raw = _shuffle(a)
        manifest_arrays.append({"name": name, "dtype": a.dtype.name, "comps": comps,
                                "offset": offset, "bytes": len(raw), "itemsize": a.dtype.itemsize})
        chunks.append(raw)
        offset += len(raw)
    blob = zlib.compress(b"".join(chunks), 6)
    cam = scene.camera
    manifest = {
        "width": W, "height": H, "engines": engines, "lights": len(scene.lights),
        "camera": {"eye": cam.eye.tolist(), "forward": cam.forward.tolist(), "right": cam.right.tolist(),
                   "up": cam.true_up.tolist(), "fov_y_deg": cam.fov_y_deg},
        "objects": [o.name for o in scene.objects],
        "textures": [list(o.texture.shape) for o in scene.objects],
        "flags": {str(bit): name for bit, name in FLAG_NAMES.items()},
        "maps": [{"name": n, "label": lab, "unit": u} for n, lab, u in maps_meta],
        "arrays": manifest_arrays, "encoding": "shuffle+deflate", "raw_bytes": offset,
    }
    return manifest, base64.b64encode(blob).decode("ascii")


def script_tags(manifest, data_b64):
    meta = json_for_script(manifest)
    return (f'<script type="application/json" id="inspector-meta">{meta}</script>\n'
            f'<script type="application/octet-stream" id="inspector-data">{data_b64}</script>\n')
