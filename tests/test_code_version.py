"""Cache keys come from the code: editing any source file an engine's frame depends on changes
its key, and a cached frame made by other code is not served."""

import shutil

import numpy as np
import pytest

from harness import code_version as cv
from harness.cache import FrameCache, frame_key
from idm.hits import Frame


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A copy of the project's packages, to edit."""
    root = tmp_path_factory.mktemp("src")
    for package in cv.PROJECT_PACKAGES:
        shutil.copytree(cv.ROOT / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def _version(root, module="reference_mesh.trace"):
    cv._digest.cache_clear()
    return cv.code_version(module, root=root)


def test_the_reference_depends_on_the_model_kernels_and_not_on_the_idm_engine():
    files = {f.relative_to(cv.ROOT).as_posix() for f in cv.source_files(["reference_mesh.trace"])}
    for needed in ("reference_mesh/_kernels_refine.py", "reference_mesh/refine.py", "idm/surfaces/_kernels.py",
                   "idm/texture/_kernels.py", "idm/_kernels_frame.py", "idm/_kernels_transform.py", "idm/scene.py",
                   "idm/hits.py", "idm/engine.py", "idm/_numba_config.py", "idm/tolerances.py"):
        assert needed in files, needed
    assert not any(f.startswith("idm/search/") for f in files), "the ground truth must not depend on the engine"
    assert not any(f.startswith("harness/") for f in files)


def test_editing_any_file_the_reference_imports_changes_its_key(tree):
    before = _version(tree)
    files = cv.source_files(["reference_mesh.trace"], root=tree)
    assert len(files) > 20
    for f in files:
        text = f.read_bytes()
        f.write_bytes(text + b"\n# edited\n")
        try:
            assert _version(tree) != before, f"editing {f.relative_to(tree)} kept the key"
        finally:
            f.write_bytes(text)
    assert _version(tree) == before
    # a file no import reaches does not move the key (the engine under test's search)
    other = tree / "idm" / "search" / "_kernels_minmax.py"
    other.write_bytes(other.read_bytes() + b"\n# edited\n")
    assert _version(tree) == before


def test_the_idm_engine_key_covers_its_search_kernels(tree):
    before = _version(tree, "idm.search.render")
    names = {f.relative_to(tree).as_posix() for f in cv.source_files(["idm.search.render"], root=tree)}
    assert {"idm/search/_kernels_minmax.py", "idm/search/_kernels_paper.py", "idm/search/minmax.py"} <= names
    f = tree / "idm" / "search" / "_kernels_paper.py"
    text = f.read_bytes()
    f.write_bytes(text + b"\n# edited\n")
    try:
        assert _version(tree, "idm.search.render") != before
    finally:
        f.write_bytes(text)


def test_a_frame_cached_by_other_code_is_not_served(tree, tmp_path):
    import idm

    scene = idm.load_scene("plane-noise").with_resolution(4, 3)
    H, W = 3, 4
    frame = Frame(hit=np.zeros((H, W), bool), t=np.full((H, W), np.inf), position=np.zeros((H, W, 3)),
                  normal=np.zeros((H, W, 3)), shading_normal=np.zeros((H, W, 3)), uv=np.zeros((H, W, 2)),
                  height=np.zeros((H, W)), object_id=np.full((H, W), -1, np.int32),
                  flags=np.zeros((H, W), np.uint32), steps=np.zeros((H, W), np.int64),
                  shadow=np.zeros((H, W, len(scene.lights)), bool), image=np.zeros((H, W, 3)))
    cache = FrameCache(tmp_path)
    old_key = frame_key(scene, "reference_mesh", {"k": 2}, _version(tree))
    assert cache.store(old_key, frame)
    assert cache.load(old_key, scene) is not None
    kernel = tree / "idm" / "surfaces" / "_kernels.py"
    kernel.write_bytes(kernel.read_bytes() + b"\n# a changed kernel\n")
    new_key = frame_key(scene, "reference_mesh", {"k": 2}, _version(tree))
    assert new_key != old_key
    assert cache.load(new_key, scene) is None, "a frame made by the old kernels was served"


def test_the_installed_reference_version_is_computed_once_per_process(monkeypatch):
    import harness.engines  # noqa: F401  (registers the reference)

    first = cv.engine_version("reference_mesh")
    monkeypatch.setattr(cv, "source_files", lambda *a, **k: pytest.fail("digest recomputed"))
    assert cv.engine_version("reference_mesh") == first
