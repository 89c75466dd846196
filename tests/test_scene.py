"""Scene loading: the contract's structure and every class of bad input (one clear error each)."""

import copy
import math

import numpy as np
import pytest

import idm
from idm import SceneError, load_scene

from conftest import base_scene


def test_load_scene_builtin_scenes_all_load():
    names = idm.builtin_scenes()
    assert {"default", "fig13-cube", "fig6-spikes", "cylinder-noise", "cone-noise", "plane-noise"} <= set(names)
    for name in names:
        s = load_scene(name)
        assert s.objects and s.camera.resolution[0] > 0


def test_load_scene_default_is_figure13_cube():
    s = load_scene("default")
    obj = s.objects[0]
    assert obj.surface.name == "sphere" and obj.texture.shape == (400, 800)
    # cube heights: T = h / max|d| - R; the face centre (d = +x) has T = 0.62 - 1
    t_min, t_max = obj.height_bounds
    assert t_min == pytest.approx(0.62 - 1.0, abs=1e-3)
    assert t_max == pytest.approx(0.62 * math.sqrt(3) - 1.0, abs=2e-2)


def _write_png(path, A):
    """An 8-bit image file of the (H, W, channels) array ``A`` (row 0 the top of the file)."""
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(A.shape[1], A.shape[0], A.shape[2], oiio.UINT8))
    out.write_image(A)
    out.close()


def test_load_scene_file_relative_texture_and_row_flip(tmp_path):
    A = np.zeros((4, 6, 1), dtype=np.uint8)   # OpenImageIO writes (H, W, channels)
    A[0, :] = 255          # top row of the image file
    _write_png(tmp_path / "h.png", A)
    d = base_scene(texture="h.png", params={})
    del d["objects"][0]["displacement"]["params"]
    (tmp_path / "s.toml").write_text(_to_toml(d))
    s = load_scene(tmp_path / "s.toml")
    samples = s.objects[0].texture.samples
    assert samples.shape == (4, 6)
    # 8-bit normalised to [0, 1]; image top row becomes row H-1 (v near 1)
    assert np.all(samples[-1] == 1.0) and np.all(samples[:-1] == 0.0)


def test_load_scene_of_a_loaded_scene_with_overrides_is_the_scene_loaded_with_them(tmp_path):
    """``load_scene(scene, overrides)`` re-reads the scene's own table: lights of both kinds and an
    image texture (stored resolved) load again, to the same content as loading the file with them."""
    _write_png(tmp_path / "h.png", (np.arange(24, dtype=np.uint8) * 10).reshape(4, 6, 1))
    d = base_scene(texture="h.png", params={})
    del d["objects"][0]["displacement"]["params"]
    d["lights"].append({"kind": "directional", "direction": [0.0, 1.0, -1.0], "intensity": 0.5})
    (tmp_path / "s.toml").write_text(_to_toml(d))
    over = {"camera": {"resolution": [10, 12]}}
    again = load_scene(load_scene(tmp_path / "s.toml"), over)
    direct = load_scene(tmp_path / "s.toml", over)
    assert again.camera.resolution == (10, 12)
    assert [(l.kind, l.vector.tolist(), l.intensity) for l in again.lights] == \
        [(l.kind, l.vector.tolist(), l.intensity) for l in direct.lights]
    assert np.array_equal(again.objects[0].texture.samples, direct.objects[0].texture.samples)
    assert again.content_hash() == direct.content_hash()


def test_load_scene_tiles_repeat_texture():
    d = base_scene(params={"size": [4, 2], "seed": 3})
    d["objects"][0]["displacement"]["tiles"] = [3, 2]
    s = load_scene(d)
    single = load_scene(base_scene(params={"size": [4, 2], "seed": 3})).objects[0].texture.samples
    assert np.array_equal(s.objects[0].texture.samples, np.tile(single, (2, 3)))


def test_load_scene_overrides_apply_to_every_object():
    s = load_scene("plane-noise", overrides={"objects": {"displacement": {"interpolation": "bicubic"}},
                                             "camera": {"resolution": [10, 12]}})
    assert all(o.texture.interpolation == "bicubic" for o in s.objects)
    assert s.camera.resolution == (10, 12)


def test_content_hash_changes_with_content():
    a = load_scene(base_scene())
    b = load_scene(base_scene(scale=0.21))
    assert a.content_hash() == load_scene(base_scene()).content_hash()
    assert a.content_hash() != b.content_hash()


def _to_toml(d, prefix=""):
    """A tiny TOML writer for test scenes (tables, arrays of tables, scalars, lists)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_val(v)}")
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines.append(f"[{name}]")
            lines.append(_to_toml(v, name + "."))
        else:
            for item in v:
                lines.append(f"[[{name}]]")
                lines.append(_to_toml(item, name + "."))
    return "\n".join(lines)


def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return repr(v)


def _mut(fn):
    d = base_scene()
    fn(d)
    return d


BAD = [
    ("unknown top key", lambda d: d.update(colour=1), "colour"),
    ("unknown object key", lambda d: d["objects"][0].update(radiuss=1.0), "objects[0].radiuss"),
    ("wrong type", lambda d: d["objects"][0].update(radius="big"), "objects[0].radius"),
    ("negative radius", lambda d: d["objects"][0].update(radius=-1.0), "objects[0].radius"),
    ("fold through centre", lambda d: (d["objects"][0].update(radius=0.1),
                                                 d["objects"][0]["displacement"].update(offset=-0.2)), "objects[0].radius"),
    ("zero resolution", lambda d: d["camera"].update(resolution=[0, 10]), "camera.resolution"),
    ("eye = look_at", lambda d: d["camera"].update(eye=[0.0, 0.0, 0.0]), "camera.look_at"),
    ("up parallel", lambda d: d["camera"].update(eye=[0.0, -4.0, 0.0], up=[0.0, 1.0, 0.0]), "camera.up"),
    ("unknown interpolation", lambda d: d["objects"][0]["displacement"].update(interpolation="cubic"),
     "objects[0].displacement.interpolation"),
    ("no objects", lambda d: d.update(objects=[]), "objects"),
    ("singular transform", lambda d: d["objects"][0].update(scale=[1.0, 0.0, 1.0]), "objects[0].scale"),
    ("unknown surface", lambda d: d["objects"][0].update(surface="torus"), "objects[0].surface"),
    ("missing texture file", lambda d: d["objects"][0]["displacement"].update(texture="nope.png", params={}),
     "objects[0].displacement.texture"),
    ("unknown generator param", lambda d: d["objects"][0]["displacement"]["params"].update(octaves=3),
     "objects[0].displacement.params.octaves"),
    ("bad tiles", lambda d: d["objects"][0]["displacement"].update(tiles=[0, 1]), "objects[0].displacement.tiles"),
    ("nan in vector", lambda d: d["camera"].update(eye=[float("nan"), 0.0, 0.0]), "camera.eye"),
    ("bad light kind", lambda d: d["lights"][0].update(kind="spot"), "lights[0].kind"),
    ("missing camera", lambda d: d.pop("camera"), "camera"),
    ("cylinder z order", lambda d: d["objects"][0].update(surface="cylinder", z_min=1.0, z_max=0.0),
     "objects[0].z_max"),
    ("cone folds", lambda d: (d["objects"][0].update(surface="cone", half_angle_deg=10.0, z_min=0.1, z_max=1.0),
                             d["objects"][0]["displacement"].update(offset=-0.1)),
     "objects[0].z_min"),
    ("plane negative size", lambda d: d["objects"][0].update(surface="plane", size=[1.0, -2.0]),
     "objects[0].size"),
]


@pytest.mark.parametrize("label,mutate,key", BAD, ids=[b[0] for b in BAD])
def test_load_scene_bad_input_names_file_and_key(label, mutate, key):
    d = _mut(mutate)
    with pytest.raises(SceneError) as exc:
        load_scene(d)
    msg = str(exc.value)
    assert msg.startswith("<dict>: ")
    assert f" {key}: " in msg or msg.startswith(f"<dict>: {key}:")
    assert "expected" in msg and "\n" not in msg


def test_load_scene_toml_syntax_error_names_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[camera\neye = [1, 2, 3]\n")
    with pytest.raises(SceneError, match=r"broken\.toml: TOML syntax"):
        load_scene(p)


def test_load_scene_missing_file():
    with pytest.raises(SceneError, match="no-such-scene.toml: file: expected"):
        load_scene("no-such-scene.toml")


def test_load_scene_unreadable_texture_file(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"this is not a png")
    d = base_scene(texture="bad.png")
    del d["objects"][0]["displacement"]["params"]
    with pytest.raises(SceneError, match=r"objects\[0\]\.displacement\.texture: expected a"):
        load_scene(d, base_dir=tmp_path)


def test_load_scene_non_finite_heights(tmp_path):
    import OpenImageIO as oiio
    A = np.zeros((4, 4, 1), dtype=np.float32)
    A[1, 2] = np.nan
    path = str(tmp_path / "nan.exr")
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(4, 4, 1, oiio.FLOAT))
    out.write_image(A)
    out.close()
    d = base_scene(texture="nan.exr")
    del d["objects"][0]["displacement"]["params"]
    with pytest.raises(SceneError, match=r"objects\[0\]\.displacement\.texture: expected finite heights"):
        load_scene(d, base_dir=tmp_path)


def test_transform_round_trip_and_normals():
    d = base_scene()
    d["objects"][0].update(translate=[1.0, 2.0, 3.0], rotate_deg=[10.0, -20.0, 30.0], scale=[1.0, 2.0, 0.5])
    tf = load_scene(d).objects[0].transform
    x = np.random.default_rng(0).normal(size=(10, 3))
    assert np.allclose(tf.to_local(tf.to_world(x)), x, atol=1e-13)
    # normals transform by M^-T: a tangent vector stays orthogonal to the normal
    n = np.array([[0.0, 0.0, 1.0]])
    t = np.array([[1.0, 1.0, 0.0]])
    assert abs(np.dot(tf.normal_to_world(n)[0], tf.vector_to_world(t)[0])) < 1e-13


def test_transform_maps_of_many_rows_match_the_matrix_products():
    """The numba loops behind to_local / vector_to_local / normal_to_world (from 64 rows
    on) agree with the matrix products they replace, and small inputs take numpy's."""
    rng = np.random.default_rng(5)
    tf = idm.Transform(rng.normal(size=3), rng.uniform(-180, 180, 3), rng.uniform(0.3, 3, 3))
    eps = np.finfo(float).eps
    for n in (1, 63, 64, 5000):
        x = rng.normal(size=(n, 3)) * 3
        want = (x - tf.translate) @ tf.M_inv.T
        assert np.all(np.abs(tf.to_local(x) - want) <= 4 * eps * (np.abs(x - tf.translate) @ np.abs(tf.M_inv.T)))
        want = x @ tf.M_inv.T
        assert np.all(np.abs(tf.vector_to_local(x) - want) <= 4 * eps * (np.abs(x) @ np.abs(tf.M_inv.T)))
        nn = x @ tf.normal_matrix.T
        want = nn / np.linalg.norm(nn, axis=-1, keepdims=True)
        assert np.allclose(tf.normal_to_world(x), want, rtol=0, atol=1e-14)
    assert tf.to_local(x[0]).shape == (3,) and tf.normal_to_world(x[:2].reshape(1, 2, 3)).shape == (1, 2, 3)
