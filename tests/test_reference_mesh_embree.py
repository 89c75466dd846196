"""reference_mesh.embree: Embree called from numba kernels, on a compact robust scene.

The independent truth is embreex's own ``EmbreeScene.run`` (its ray loop, on a robust
scene without the compact flag, with its own copies of the vertices and indices): the
hits must be the same, bit for bit (on the compact scene: the triangles hit and the rays
blocked; Embree's float32 barycentrics there depend on the CPU).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import idm
import reference_mesh
from harness import memory


def _scene():
    return idm.load_scene("fig1-spikes").with_resolution(64, 64)


def _rays(scene, n, seed):
    """Rays from around the object and from inside its shell: hits, misses and grazing rays."""
    rng = np.random.default_rng(seed)
    size = scene.length_scale()
    o = rng.normal(size=(n, 3))
    o *= (size * rng.uniform(0.2, 2.0, n) / np.linalg.norm(o, axis=1))[:, None]
    d = rng.normal(size=(n, 3)) - o / size
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def _embreex_hits(tracer, mesh, o, d, far=None):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene(robust=True)
    for m in mesh.objects:
        TriangleMesh(scene, ((m.vertices - tracer.centre) * tracer.unit).astype(np.float32),
                     m.faces.astype(np.int32))
    o32 = np.clip((o - tracer.centre) * tracer.unit, -3.4e38, 3.4e38).astype(np.float32)
    d32 = d.astype(np.float32)
    out = scene.run(o32, d32, query="INTERSECT", output=1)
    blocked = scene.run(o32, d32, dists=(far * tracer.unit).astype(np.float32), query="OCCLUDED") == 0
    return out, blocked


def _embreex_case():
    scene = _scene()
    mesh = reference_mesh.build(scene, 2)
    o, d = _rays(scene, 20_000, seed=3)
    far = np.random.default_rng(4).uniform(0.0, 3.0 * scene.length_scale(), len(o))
    far[::7] = np.inf
    return scene, mesh, o, d, far


def _embreex_leaves(mesh):
    """The mesh's Embree scene with embreex's own (non-compact) leaves."""
    from reference_mesh.embree import EmbreeTracer

    return EmbreeTracer([(m.vertices, m.faces) for m in mesh.objects], compact=False)


def test_hits_are_embreex_own_bit_for_bit_on_any_thread_count():
    # with embreex's own leaves (compact=False, as embreex builds its robust scenes) every
    # field of every hit is embreex's, which checks the kernels' ray slots end to end
    scene, mesh, o, d, far = _embreex_case()
    tracer = _embreex_leaves(mesh)
    out, blocked = _embreex_hits(tracer, mesh, o, d, far)
    hit = out["geomID"] >= 0
    assert 0.2 < hit.mean() < 0.9 and 0.1 < blocked.mean() < 0.9
    for threads in (1, 2):
        geom, prim, bu, bv = tracer.intersect(o, d, threads)
        np.testing.assert_array_equal(geom, out["geomID"])
        np.testing.assert_array_equal(prim, out["primID"])
        np.testing.assert_array_equal(bu[hit], out["u"][hit])
        np.testing.assert_array_equal(bv[hit], out["v"][hit])
        assert geom.dtype == prim.dtype == np.int64 and bu.dtype == np.float64
        np.testing.assert_array_equal(tracer.occluded(o, d, far, threads), blocked)


def test_compact_scene_finds_embreex_own_hits_and_the_same_reference():
    # the compact scene the reference uses: the same triangles hit and the same rays
    # blocked as embreex's scene; its float32 barycentrics may differ by CPU (Embree's
    # compact leaves take another code path on some), but they stay inside the triangle,
    # do not depend on the thread count, and the reference's hits, which re-solve them in
    # float64, are those of the non-compact scene bit for bit
    scene, mesh, o, d, far = _embreex_case()
    tracer = mesh.tracer()
    out, blocked = _embreex_hits(tracer, mesh, o, d, far)
    hit = out["geomID"] >= 0
    first = None
    for threads in (1, 2):
        geom, prim, bu, bv = tracer.intersect(o, d, threads)
        np.testing.assert_array_equal(geom, out["geomID"])
        np.testing.assert_array_equal(prim, out["primID"])
        np.testing.assert_array_equal(tracer.occluded(o, d, far, threads), blocked)
        assert np.all(bu[hit] >= 0.0) and np.all(bv[hit] >= 0.0)
        assert np.all(bu[hit] + bv[hit] <= 1.0 + 2.0 ** -22)           # float32 u + v, rounded
        if first is None:
            first = (bu, bv)
        else:
            np.testing.assert_array_equal(bu, first[0])
            np.testing.assert_array_equal(bv, first[1])
    compact = reference_mesh.intersect(scene, o, d, mesh=mesh, refine=False)
    plain = reference_mesh.intersect(scene, o, d, mesh=dataclasses.replace(mesh, _tracer=_embreex_leaves(mesh)), refine=False)
    assert compact.hit.sum() == hit.sum()
    for name in ("hit", "t", "position", "normal", "shading_normal", "uv", "height", "object_id"):
        np.testing.assert_array_equal(getattr(compact, name), getattr(plain, name), err_msg=name)


def test_empty_and_single_ray_queries():
    scene = _scene()
    tracer = reference_mesh.build(scene, 1).tracer()
    geom, prim, bu, bv = tracer.intersect(np.zeros((0, 3)), np.zeros((0, 3)))
    assert geom.shape == prim.shape == bu.shape == bv.shape == (0,)
    assert tracer.occluded(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)).shape == (0,)
    o = np.array([[0.0, 0.0, 0.0]])                        # the sphere's centre: every ray hits
    geom, _, _, _ = tracer.intersect(o, np.array([[0.0, 0.0, 1.0]]))
    assert geom[0] == 0


@pytest.mark.skipif(not memory.available(), reason="resident memory cannot be read here")
def test_embree_scene_is_compact_and_shares_the_mesh_faces():
    # Embree's robust default (Triangle4v leaves holding copies of the vertices, plus its own
    # copies of the vertex and index buffers) took ~97 bytes a triangle here; the compact scene
    # that reads the mesh's own int32 faces takes ~44
    from reference_mesh.embree import resident_bytes

    scene = idm.load_scene("fig13-cube").with_resolution(16, 16)
    mesh = reference_mesh.build(scene, 1)
    memory.trim()                                          # Embree's growth is then fresh pages
    before = resident_bytes()
    tracer = mesh.tracer()
    memory.trim()                                          # (the BVH build's freed temporaries)
    assert (resident_bytes() - before) / mesh.n_triangles < 65
    assert all(np.shares_memory(f, m.faces) for f, m in zip(tracer._faces, mesh.objects))


def test_ray_lengths_are_numpy_norms_bit_for_bit():
    # the kernels divide by these lengths in place of numpy's normalised copy (trace.check_rays)
    from reference_mesh._kernels_embree import ray_lengths

    rng = np.random.default_rng(8)
    d = rng.standard_normal((200_000, 3)) * np.exp(rng.uniform(-300.0, 300.0, (200_000, 3)))
    o = rng.standard_normal((200_000, 3))
    o[5, 1] = np.nan
    d[9, 2] = np.inf
    length, finite = np.empty(len(d)), np.empty(len(d), bool)
    ray_lengths(o, d, length, finite)
    np.testing.assert_array_equal(length, np.linalg.norm(d, axis=1))
    np.testing.assert_array_equal(finite, np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1))


@pytest.mark.parametrize("threads", [1, 2])
def test_blank_hits_are_hits_empty_with_one_step(threads):
    """The traced ``Hits`` start from the parallel blank kernel: every field must be
    ``Hits.empty``'s, bit for bit, with steps 1 (the one Embree query a ray costs)."""
    from dataclasses import fields

    from idm.hits import Hits
    from reference_mesh.trace import _blank_hits

    n = 1000
    got, want = _blank_hits(n, threads), Hits.empty(n)
    want.steps[:] = 1
    for f in fields(Hits):
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), f.name
