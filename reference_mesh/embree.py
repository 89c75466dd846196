"""Embree (embreex) ray casting of float64 meshes: recentring, float32 cast, threaded chunks.

One Embree scene holds every object's mesh (geometry id = position in the list
given), built in robust mode (``RTC_SCENE_FLAG_ROBUST``: measured here, 0 rays
leak out of a closed 4M-triangle sphere in 1M random rays from inside, against
4 without it).  Coordinates are recentred in float64 on the middle of the
bounding box of all vertices before the cast to float32, so their rounding is
set by the mesh's own size, not by where it sits in the world
(see ``tolerances``).

embreex's ``run`` is a serial loop over single rays that releases the GIL;
rays are cut into chunks of fixed size (``CHUNK``) traced on a thread pool, so
the results do not depend on the number of threads.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .tolerances import float32_ulp, shadow_offset

CHUNK = 1 << 14
"""Rays per task of the thread pool (fixed: results are independent of the thread count)."""

OCCLUDED = 0
"""embreex's OCCLUDED query returns 0 for a blocked ray and -1 for a free one."""


def _embreex():
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as exc:  # pragma: no cover - the package is a declared dependency
        raise ImportError("reference_mesh needs the embreex package (pip install embreex) to ray-cast "
                          "its meshes") from exc
    return rtcore_scene, TriangleMesh


def _row_chunks(n, size=1 << 16):
    """Slices of ``range(n)``, ``size`` rows each (elementwise work without full-size temporaries)."""
    return [slice(s, min(n, s + size)) for s in range(0, n, size)]


def resolve_threads(threads):
    """Thread count: ``os.cpu_count()`` for None, else a positive int (ValueError otherwise)."""
    if threads is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads: expected a positive integer or None, got {threads!r}")
    return int(threads)


def resident_bytes():
    """Resident memory of this process in bytes (Linux ``/proc/self/statm``), or None."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


class EmbreeTracer:
    """A committed Embree scene of one or more float64 triangle meshes.

    Parameters
    ----------
    meshes : list of ((n_i, 3) float64 vertices, (m_i, 3) int faces)
        World-space meshes; mesh ``g`` gets Embree geometry id ``g``.

    Attributes
    ----------
    centre : (3,) float64
        Subtracted from every coordinate before the float32 cast.
    extent : float
        Largest absolute recentred vertex coordinate.
    ulp : float
        float32 spacing at ``extent``.
    offset : float
        Shadow-ray offset (``tolerances.shadow_offset(extent)``).
    build_seconds : float
        Time to copy the meshes into Embree and build its BVH.
    embree_bytes : int or None
        Growth of the process's resident memory over the build: Embree's copy of the
        vertices and indices plus its BVH (about 80-90 bytes per triangle measured here);
        None where ``/proc/self/statm`` cannot be read.
    """

    def __init__(self, meshes):
        rtcore_scene, TriangleMesh = _embreex()
        start = time.perf_counter()
        rss_before = resident_bytes()
        lo = np.min([np.min(v, axis=0) for v, _ in meshes], axis=0)
        hi = np.max([np.max(v, axis=0) for v, _ in meshes], axis=0)
        self.centre = 0.5 * (lo + hi)
        self.extent = float(max(np.max(np.abs(v[s] - self.centre))
                                for v, _ in meshes for s in _row_chunks(len(v))))
        # a power of two (exact in float64 and float32) that brings the recentred extent to
        # [1/2, 1): Embree's float32 products of coordinates then neither underflow (a mesh
        # 1e-30 across has triangle determinants ~1e-90) nor overflow (one 1e30 across).
        # Rounding to float32 is relative, so the ulp bounds of ``tolerances`` scale with it.
        self.unit = math.ldexp(1.0, -math.frexp(self.extent)[1]) if self.extent > 0 else 1.0
        self.ulp = float32_ulp(self.extent)
        self.offset = shadow_offset(self.extent)
        self.n_triangles = int(sum(len(f) for _, f in meshes))
        self._scene = rtcore_scene.EmbreeScene(robust=True)
        for vertices, faces in meshes:
            v32 = np.empty(vertices.shape, np.float32)
            for s in _row_chunks(len(vertices)):          # (no full-size float64 temporaries)
                v32[s] = (vertices[s] - self.centre) * self.unit
            TriangleMesh(self._scene, v32, np.ascontiguousarray(faces, dtype=np.int32))
            del v32
        # embreex commits the scene on its first query: do it now, on one thread, so the BVH
        # build is timed here and concurrent queries never race to commit.
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))
        self.build_seconds = time.perf_counter() - start
        rss_after = resident_bytes()
        known = rss_before is not None and rss_after is not None
        self.embree_bytes = max(0, rss_after - rss_before) if known else None

    def _recentre(self, origins):
        """Ray origins in Embree's frame: recentred, scaled by ``unit``, float32 (far-away
        origins saturate to float32's largest finite value rather than inf)."""
        o = (np.asarray(origins, dtype=np.float64) - self.centre) * self.unit
        big = float(np.finfo(np.float32).max)
        return np.clip(o, -big, big).astype(np.float32)

    def _map_chunks(self, n, work, threads):
        chunks = [slice(s, min(n, s + CHUNK)) for s in range(0, n, CHUNK)]
        threads = resolve_threads(threads)
        if threads == 1 or len(chunks) <= 1:
            for sl in chunks:
                work(sl)
            return
        with ThreadPoolExecutor(max_workers=threads) as pool:
            for _ in pool.map(work, chunks):
                pass

    def intersect(self, origins, directions, threads=None):
        """Nearest hit of each ray (tnear = 0, tfar = inf).

        Parameters
        ----------
        origins, directions : (n, 3) float64
            World space; directions unit length (Embree's t is then a distance).
        threads : int or None

        Returns
        -------
        geom_id, prim_id : (n,) int64, -1 on a miss
        u, v : (n,) float64
            Embree's barycentrics: the hit is ``(1 - u - v) p0 + u p1 + v p2``.
        """
        n = len(origins)
        geom_id = np.full(n, -1, np.int64)
        prim_id = np.full(n, -1, np.int64)
        bu = np.zeros(n)
        bv = np.zeros(n)
        o32 = self._recentre(origins)
        d32 = np.asarray(directions, dtype=np.float32)

        def work(sl):
            out = self._scene.run(o32[sl], d32[sl], query="INTERSECT", output=1)
            geom_id[sl] = out["geomID"]
            prim_id[sl] = out["primID"]
            bu[sl] = out["u"]
            bv[sl] = out["v"]

        self._map_chunks(n, work, threads)
        return geom_id, prim_id, bu, bv

    def occluded(self, origins, directions, tfar, threads=None):
        """Whether anything lies on each ray between t = 0 and ``tfar``.

        Parameters
        ----------
        origins, directions : (n, 3) float64
            World space; directions unit length.
        tfar : (n,) float64
            End of each segment (inf for a directional light).
        threads : int or None

        Returns
        -------
        (n,) bool
            True where the segment is blocked.
        """
        n = len(origins)
        blocked = np.zeros(n, bool)
        o32 = self._recentre(origins)
        d32 = np.asarray(directions, dtype=np.float32)
        far = (np.asarray(tfar, dtype=np.float64) * self.unit).astype(np.float32)     # inf stays inf

        def work(sl):
            blocked[sl] = self._scene.run(o32[sl], d32[sl], dists=far[sl], query="OCCLUDED") == OCCLUDED

        self._map_chunks(n, work, threads)
        return blocked
