"""Cache entries are validated against their key and the scene (issue 14): an entry moved to
another key, NaN in t, a wrongly typed or shaped array are rejected and the frame recomputed."""

import numpy as np
import pytest

import reference_mesh
from harness.cache import FrameCache, validate_frame
from harness import runner

from harness_support import tiny_scene


@pytest.fixture(scope="module")
def frame_and_scene():
    scene = tiny_scene("sphere")
    return reference_mesh.render(scene, subdivisions=1, refine=False), scene


def rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    np.savez_compressed(path, **data)


def test_valid_entry_round_trips(tmp_path, frame_and_scene):
    frame, scene = frame_and_scene
    cache = FrameCache(tmp_path)
    assert cache.store("a" * 32, frame)
    back = cache.load("a" * 32, scene)
    assert back is not None and np.array_equal(back.t, frame.t) and cache.rejected == 0


@pytest.mark.parametrize("tamper, why", [
    ("moved", "key"),
    ("nan_t", "t holds NaN"),
    ("int_t", "t has dtype"),
    ("str_t", "t has dtype"),
    ("shape", "shape"),
    ("object_id", "object_id"),
    ("garbage", None),
])
def test_tampered_entries_are_rejected(tmp_path, frame_and_scene, tamper, why):
    frame, scene = frame_and_scene
    cache = FrameCache(tmp_path)
    key = "b" * 32
    cache.store("c" * 32 if tamper == "moved" else key, frame)
    if tamper == "moved":
        cache.path("c" * 32).rename(cache.path(key))
    p = cache.path(key)
    t = frame.t.copy()
    if tamper == "nan_t":
        t[np.nonzero(frame.hit)[0][0], np.nonzero(frame.hit)[1][0]] = np.nan
        rewrite(p, t=t)
    elif tamper == "int_t":
        rewrite(p, t=np.zeros(t.shape, np.int32))
    elif tamper == "str_t":
        rewrite(p, t=np.full(t.shape, "x"))
    elif tamper == "shape":
        rewrite(p, t=t[:-1])
    elif tamper == "object_id":
        rewrite(p, object_id=np.where(frame.hit, 7, -1))
    elif tamper == "garbage":
        p.write_bytes(b"PK\x03\x04 not a zip")
    assert cache.load(key, scene) is None
    assert cache.rejected == 1
    if why:
        assert why in cache.last_rejection


def test_run_scene_recomputes_a_rejected_entry(tmp_path, frame_and_scene):
    _, scene = frame_and_scene
    cache = FrameCache(tmp_path)
    engines = {"idm": lambda s, **kw: reference_mesh.render(s, subdivisions=1, refine=False),
               "bump": lambda s, **kw: reference_mesh.render(s, subdivisions=1, refine=False)}
    first = runner.run_scene(scene, cache=cache, engines=engines, subdivisions=1)
    (entry,) = tmp_path.glob("*.npz")
    t = first.frames["reference"].t.copy()
    t[first.frames["reference"].hit] = np.nan
    rewrite(entry, t=t)
    second = runner.run_scene(scene, cache=cache, engines=engines, subdivisions=1)
    assert second.cached["reference"] is False and cache.rejected == 1
    assert np.array_equal(second.frames["reference"].t, first.frames["reference"].t)
    third = runner.run_scene(scene, cache=cache, engines=engines, subdivisions=1)   # stored over it
    assert third.cached["reference"] is True


def test_validate_frame_without_scene_checks_consistency(frame_and_scene):
    frame, _ = frame_and_scene
    arrays = {k: getattr(frame, k) for k in ("hit", "t", "position", "normal", "shading_normal", "uv", "height",
                                             "object_id", "flags", "steps", "shadow", "image")}
    assert validate_frame(arrays) == ""
    arrays["image"] = np.full_like(frame.image, np.inf)
    assert "image" in validate_frame(arrays)
