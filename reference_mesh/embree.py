"""Embree ray casting of float64 meshes: recentring, float32 cast, rays cast from numba's threads.

One Embree scene holds every object's mesh (geometry id = position in the list
given), built in robust mode (``RTC_SCENE_FLAG_ROBUST``: measured here, 0 rays
leak out of a closed 4M-triangle sphere in 1M random rays from inside, against
4 without it) and compact (``RTC_SCENE_FLAG_COMPACT``: Embree's leaves keep vertex
indices instead of copies of the vertices, about half of its memory; the hits'
geometry and primitive ids are those of the robust scene without it, bit for bit; its
float32 barycentrics may differ by CPU, see ``EmbreeTracer``).
Coordinates are recentred in float64 on the middle of the bounding box of all
vertices before the cast to float32, so their rounding is set by the mesh's own
size, not by where it sits in the world (see ``tolerances``).

Embree's C library is the one the embreex package ships; it is called through
``ctypes`` to build the scene (Embree gets its own float32 vertices, and shares the
mesh's int32 faces as its index buffer instead of copying them) and from numba
kernels to cast the rays (``_kernels_embree``: ``rtcIntersect1`` / ``rtcOccluded1``
per ray, set up as embreex's ``EmbreeScene.run`` does, in parallel over fixed spans of
the rays), so the results do not depend on the number of threads.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
import time

import numpy as np

from .tolerances import float32_ulp, shadow_offset

SLOTS = 64
"""Spans of the rays cast in parallel (one ``RTCRayHit`` slot each; fixed, so which thread
casts a ray never matters)."""

SLOT_BYTES = 128
"""Bytes of one ray's ``RTCRayHit`` slot (``_kernels_embree.SLOT_WORDS`` float32 words)."""

_ROBUST, _COMPACT = 1 << 2, 1 << 1                     # RTCSceneFlags
_TRIANGLE = 0                                           # RTC_GEOMETRY_TYPE_TRIANGLE
_INDEX, _VERTEX = 0, 1                                  # RTCBufferType
_UINT3, _FLOAT3 = 0x5003, 0x9003                        # RTCFormat
_lib = None


def _embree():
    """Embree's C library (the one embreex ships), with the signatures used here."""
    global _lib
    if _lib is not None:
        return _lib
    try:
        import embreex
        from embreex import rtcore_scene  # noqa: F401  (loads the library and its TBB)
    except ImportError as exc:  # pragma: no cover - the package is a declared dependency
        raise ImportError("reference_mesh needs the embreex package (pip install embreex) to ray-cast "
                          "its meshes") from exc
    here = os.path.dirname(os.path.abspath(embreex.__file__))
    found = [p for pattern in (os.path.join(here, os.pardir, "embreex.libs", "libembree4*"),
                               os.path.join(here, ".dylibs", "libembree4*"),
                               os.path.join(here, os.pardir, "embreex.libs", "embree4*.dll"))
             for p in sorted(glob.glob(pattern))]
    if not found:  # pragma: no cover - depends on how the wheel was packaged
        raise ImportError(f"reference_mesh: Embree's library (libembree4) was not found next to embreex "
                          f"in {os.path.dirname(here)}")
    lib = ctypes.CDLL(os.path.normpath(found[0]))
    vp, uint, size, cint = ctypes.c_void_p, ctypes.c_uint, ctypes.c_size_t, ctypes.c_int
    for name, res, args in (
            ("rtcNewDevice", vp, [ctypes.c_char_p]), ("rtcReleaseDevice", None, [vp]),
            ("rtcGetDeviceError", cint, [vp]), ("rtcNewScene", vp, [vp]), ("rtcReleaseScene", None, [vp]),
            ("rtcSetSceneFlags", None, [vp, cint]), ("rtcCommitScene", None, [vp]),
            ("rtcNewGeometry", vp, [vp, cint]), ("rtcCommitGeometry", None, [vp]),
            ("rtcAttachGeometry", uint, [vp, vp]), ("rtcReleaseGeometry", None, [vp]),
            ("rtcSetNewGeometryBuffer", vp, [vp, cint, uint, cint, size, size]),
            ("rtcSetSharedGeometryBuffer", None, [vp, cint, uint, cint, vp, size, size, size])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    lib.intersect1 = ctypes.cast(lib.rtcIntersect1, vp).value
    lib.occluded1 = ctypes.cast(lib.rtcOccluded1, vp).value
    _lib = lib
    return lib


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
    compact : bool
        ``RTC_SCENE_FLAG_COMPACT`` (the default): Triangle4i leaves that read the vertex
        buffer, about half of Embree's memory.  ``False`` gives the leaves of embreex's
        own robust scenes (Triangle4v, copies of the vertices).  The hits (geometry and
        primitive ids) and the occlusion are the same either way; Embree's float32
        barycentrics are too on some CPUs but not on others (an AMD EPYC with AVX2 and
        no AVX-512: up to 3e-4 apart on fig1-spikes at k = 2, where other CPUs give the
        same bits).  The reference does not depend on them: its
        rebuild re-solves each hit's barycentrics in float64 on the triangle Embree found
        (``_kernels_rebuild``; Embree's only where the determinant is zero).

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
        Growth of the process's resident memory over the build: Embree's float32 vertices
        and its compact BVH (about 44 bytes a triangle measured here; the index buffers are
        the meshes' own int32 faces, kept in ``_faces``), plus whatever the build's freed
        temporaries leave resident; None where ``/proc/self/statm`` cannot be read.
    """

    def __init__(self, meshes, compact=True):
        lib = _embree()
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
        self._lib = lib
        self._device = lib.rtcNewDevice(None)
        self._scene = None
        self._faces = []                   # Embree reads these int32 faces as its index buffers
        if not self._device:
            raise RuntimeError("Embree: rtcNewDevice failed (unsupported CPU?)")
        self._scene = lib.rtcNewScene(self._device)
        lib.rtcSetSceneFlags(self._scene, _ROBUST | (_COMPACT if compact else 0))
        for g, (vertices, faces) in enumerate(meshes):
            faces = np.ascontiguousarray(faces, dtype=np.int32)
            geom = lib.rtcNewGeometry(self._device, _TRIANGLE)
            nv = len(vertices)
            # Embree's own vertex buffer: 16-byte float3 records (it may read the 4th float)
            buf = lib.rtcSetNewGeometryBuffer(geom, _VERTEX, 0, _FLOAT3, 16, nv)
            self._check("rtcSetNewGeometryBuffer")
            v32 = np.ctypeslib.as_array(ctypes.cast(buf, ctypes.POINTER(ctypes.c_float)), shape=(nv, 4))
            for s in _row_chunks(nv):                     # (no full-size float64 temporaries)
                v32[s, :3] = (vertices[s] - self.centre) * self.unit
                v32[s, 3] = 0.0
            del v32
            if len(faces):
                lib.rtcSetSharedGeometryBuffer(geom, _INDEX, 0, _UINT3, faces.ctypes.data, 0, 12, len(faces))
            else:
                lib.rtcSetNewGeometryBuffer(geom, _INDEX, 0, _UINT3, 12, 0)
            lib.rtcCommitGeometry(geom)
            gid = lib.rtcAttachGeometry(self._scene, geom)
            lib.rtcReleaseGeometry(geom)
            self._check("building the scene's geometry")
            if gid != g:  # pragma: no cover - Embree numbers a new scene's geometries 0, 1, ...
                raise RuntimeError(f"Embree: geometry {g} got id {gid}")
            self._faces.append(faces)
        lib.rtcCommitScene(self._scene)                   # the BVH build (ctypes releases the GIL)
        self._check("rtcCommitScene")
        self.build_seconds = time.perf_counter() - start
        rss_after = resident_bytes()
        known = rss_before is not None and rss_after is not None
        self.embree_bytes = max(0, rss_after - rss_before) if known else None

    def _check(self, what):
        code = self._lib.rtcGetDeviceError(self._device)
        if code:
            names = {1: "unknown error", 2: "invalid argument", 3: "invalid operation", 4: "out of memory",
                     5: "unsupported CPU", 6: "cancelled"}
            raise RuntimeError(f"Embree: {what} failed: {names.get(code, f'error {code}')}")

    def __del__(self):
        lib = getattr(self, "_lib", None)
        if lib is None:
            return
        if getattr(self, "_scene", None):
            lib.rtcReleaseScene(self._scene)
            self._scene = None
        if getattr(self, "_device", None):
            lib.rtcReleaseDevice(self._device)
            self._device = None

    def _cast(self, kernel, fn, n, threads, *args):
        """Run one of ``_kernels_embree``'s ray drivers on ``threads`` numba threads."""
        from idm._numba_config import parallel_region

        slots = max(1, min(SLOTS, n))
        raw = np.zeros(slots * SLOT_BYTES + 64, np.uint8)          # slots 64-byte aligned
        skip = -raw.ctypes.data % 64
        buf = raw[skip:skip + slots * SLOT_BYTES].view(np.float32).reshape(slots, -1)
        with parallel_region(resolve_threads(threads)):
            kernel(fn, self._scene, buf, *args)

    def intersect(self, origins, directions, threads=None, lengths=None):
        """Nearest hit of each ray (tnear = 0, tfar = inf).

        Parameters
        ----------
        origins, directions : (n, 3) float64
            World space; directions unit length (Embree's t is then a distance).
        threads : int or None
        lengths : (n,) float64, optional
            The directions are not unit: these are their lengths, divided by first (the
            numbers ``trace.check_rays`` would give).

        Returns
        -------
        geom_id, prim_id : (n,) int64, -1 on a miss
        u, v : (n,) float64
            Embree's barycentrics: the hit is ``(1 - u - v) p0 + u p1 + v p2`` (0 on a miss).
        """
        from ._kernels_embree import EmbreeRays, Nearest, intersect_rays

        origins, directions = _rays(origins), _rays(directions)
        n = len(origins)
        geom_id, prim_id = np.empty(n, np.int64), np.empty(n, np.int64)
        bu, bv = np.empty(n), np.empty(n)
        lengths = np.empty(0) if lengths is None else np.ascontiguousarray(lengths, dtype=np.float64)
        if n:
            self._cast(intersect_rays, self._lib.intersect1, n, threads,
                       EmbreeRays(origins, directions, lengths, self.centre, float(self.unit)),
                       Nearest(geom_id, prim_id, bu, bv))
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
        from ._kernels_embree import EmbreeRays, occluded_rays

        origins, directions = _rays(origins), _rays(directions)
        far = np.ascontiguousarray(tfar, dtype=np.float64)
        n = len(origins)
        blocked = np.zeros(n, bool)
        if n:
            self._cast(occluded_rays, self._lib.occluded1, n, threads,
                       EmbreeRays(origins, directions, np.empty(0), self.centre, float(self.unit)), far, blocked)
        return blocked


def _rays(a):
    """(n, 3) float64, C-contiguous (no copy when it already is)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, 3))
