"""Measuring one point of a sweep, and the truth it is measured against.

**Truth.** The brute-force oracle (``harness.brute_force``, an engine independent of
every other) on a seeded sample of the camera's pixels: first hits, geometric normals
and the shadow of every light (``truth``).  It is computed once per scene, texture
size and resolution, and every point of that scene is judged on the same pixels.
(The oracle bisects each crossing to float64 precision, so errors down to ~1e-15 of the
scene size are resolved; what it cannot see is a feature thinner than its marching
step, which is a quarter of the shortest texel.)

**Time.** ``measure_point`` first warms the engine up on a small copy of the point's
scene (16 x 16 pixels, every height function resampled to 8 x 8 texels: the same
kernels, numba compilation and caches, but no large structure to build), reported as
``first_call_s`` and never mixed into the timing; then it renders ``repeats`` whole
frames, each timed end to end (preparation included: a pyramid, a mesh and its BVH),
stopping early once the timed frames have taken ``TIME_BUDGET_S`` in all (a frame of
half a minute varies by far less than the spread of short ones, and timing it three
times would triple the sweep's longest points); the median is the point's time (``harness.sweep.run`` keeps at most one timing task
per machine in flight).

**Memory.** ``peak_bytes`` is the most resident memory any timed frame added to the
process (``harness.memory.measure``: the allocator's free memory is handed back to
the system first, the kernel's high-water mark is reset, and read back after the
frame), so it counts every allocation of the frame -- numpy, numba's kernels and
Embree's BVH alike -- at no cost to the timing.  Where the mark cannot be reset
(not Linux) one more frame is rendered under ``tracemalloc`` instead and Embree's
own bytes are added (``peak_method`` says which).  ``structure_bytes`` holds only
the arrays the engine reports (deterministic); ``embree_bytes`` is the growth of
resident memory over the BVH build, which depends on what the process freed before,
so it is its own column.

**Error.** At the sampled pixels: position error |p - p_true| in scene-size units and
in texel units (``harness.metrics.texel_world_length``) over pixels both hit (p50, p99,
max), the normal angle in degrees (p50, p99), coverage mismatch (share of sampled
pixels where exactly one of the two hits) and shadow mismatch (share of (pixel, light)
pairs that disagree, over pixels both hit).
"""

from __future__ import annotations

import copy
import platform
import statistics
import time
import tracemalloc

import numpy as np

TRUTH_RAYS = 1500
TIME_BUDGET_S = 10.0     # timed repeats of a point stop once they have taken this long (>= 1 repeat)


def resample(scene, n):
    """A copy of ``scene`` whose every height function is resampled to ``n`` x ``n``
    (each object's reconstruction evaluated at the new texel centres, so the surface is
    the same function at another sampling)."""
    from idm.texture import HeightTexture

    scene = copy.copy(scene)
    objects = []
    for obj in scene.objects:
        tex = obj.texture
        u = (np.arange(n) + 0.5) / n
        uu, vv = np.meshgrid(u, u)
        samples = tex(uu.ravel(), vv.ravel()).reshape(n, n)
        new = HeightTexture(samples, interpolation=tex.interpolation, periodic_u=tex.periodic_u,
                            source=f"{tex.source} resampled to {n}x{n}")
        new.bounds()        # cached on the texture, as loading a scene does: not part of any frame
        o = copy.copy(obj)
        o.texture = new
        objects.append(o)
    scene.objects = objects
    return scene


def build_scene(spec):
    """The scene of a point: loaded, at its resolution, its height function resampled to
    ``texture_size`` squared where asked (``resample``)."""
    import idm

    scene = idm.load_scene(spec["scene"]).with_resolution(*spec["resolution"])
    n = spec.get("texture_size")
    return resample(scene, n) if n else scene


def _pixel_sample(scene, n, seed):
    W, H = scene.camera.resolution
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(W * H, size=min(n, W * H), replace=False))


def truth(spec, n_rays=TRUTH_RAYS, seed=0):
    """The oracle's answers on a pixel sample of the scene of ``spec`` (see the module docstring).

    Returns a dict of arrays: ``pixels`` (m,), ``hit`` (m,), ``position`` (m, 3),
    ``normal`` (m, 3), ``shadow`` (m, n_lights), plus ``seconds`` and ``rays``.
    """
    from ..engines import get_engine

    t0 = time.perf_counter()
    scene = build_scene(spec)
    pixels = _pixel_sample(scene, n_rays, seed)
    o, d = scene.camera.rays()
    oracle = get_engine("brute_force")(scene)
    hits = oracle.first_hits(o[pixels], d[pixels], 0.0, np.inf)
    shadow = np.zeros((len(pixels), len(scene.lights)), bool)
    rows = np.flatnonzero(hits.hit)
    if rows.size:
        sub = hits.take(rows)
        for k, light in enumerate(scene.lights):
            shadow[rows, k] = oracle.occluded(sub, light).blocked
    return {"pixels": pixels, "hit": hits.hit, "position": hits.position, "normal": hits.normal,
            "uv": hits.uv, "object_id": hits.object_id, "shadow": shadow,
            "seconds": time.perf_counter() - t0, "rays": int(len(pixels))}


def _pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def errors(scene, frame, ref):
    """Error figures of ``frame`` at the truth's pixels (see the module docstring)."""
    from .. import metrics as M

    px = ref["pixels"]
    hit = frame.hit.reshape(-1)[px]
    both = hit & ref["hit"]
    size = float(scene.length_scale())
    pos = frame.position.reshape(-1, 3)[px][both]
    dist = np.linalg.norm(pos - ref["position"][both], axis=1)
    texel = M.texel_world_length(scene, ref["object_id"][both], ref["uv"][both])
    with np.errstate(invalid="ignore", divide="ignore"):
        in_texels = dist / texel
    in_texels = in_texels[np.isfinite(in_texels)]
    ang = M.angle_deg(frame.normal.reshape(-1, 3)[px][both], ref["normal"][both])
    ang = ang[np.isfinite(ang)]
    shadow = frame.shadow.reshape(len(frame.hit.reshape(-1)), -1)[px][both]
    n_light = shadow.shape[1] if shadow.ndim == 2 else 0
    mism = float(np.mean(shadow != ref["shadow"][both])) if both.any() and n_light else 0.0
    return {
        "error_p50": _pct(dist, 50) / size, "error_p99": _pct(dist, 99) / size,
        "error_max": float(dist.max()) / size if dist.size else float("nan"),
        "error_texels_p50": _pct(in_texels, 50), "error_texels_p99": _pct(in_texels, 99),
        "error_texels_max": float(in_texels.max()) if in_texels.size else float("nan"),
        "normal_deg_p50": _pct(ang, 50), "normal_deg_p99": _pct(ang, 99),
        "coverage_mismatch": float(np.mean(hit != ref["hit"])) if len(px) else 0.0,
        "shadow_mismatch": mism,
        "pixels_compared": int(both.sum()), "pixels_sampled": int(len(px)),
    }


def warm_up_scene(scene, texels=8, pixels=16):
    """A small copy of ``scene``: the same objects, lights and camera at ``pixels``
    squared, every height function resampled to ``texels`` squared (``resample``)."""
    return resample(scene.with_resolution(pixels, pixels), texels)


def measure_point(point, ref):
    """Time, memory and errors of one point (a dict of figures, JSON-able)."""
    from .. import memory, service
    from ..roles import ROLE_ENGINES

    scene = build_scene(point)
    name, opts = point["engine"], point["options"]
    role = next((r for r, e in ROLE_ENGINES.items() if e == name and r != "idm"), "idm")

    def render(sc):
        return service.render(role, sc, engine=name, options=opts, measure_memory=False).frame

    t0 = time.perf_counter()
    render(warm_up_scene(scene))
    first_call = time.perf_counter() - t0
    rss = memory.available()
    times, peaks, frame = [], [], None
    for _ in range(max(1, int(point["repeats"]))):
        if rss:
            memory.trim()                          # outside the timed frame
        t0 = time.perf_counter()
        if rss:
            frame, mem = memory.measure(lambda: render(scene))
            peaks.append(mem["extra_rss_bytes"])
        else:
            frame = render(scene)
        times.append(time.perf_counter() - t0)
        if sum(times) >= TIME_BUDGET_S:
            break
    st = frame.stats
    embree = st.get("embree_bytes") or 0
    if rss and all(p is not None for p in peaks):
        peak, method = max(peaks), "rss"
    else:
        tracemalloc.start()
        try:
            render(scene)
            peak, method = tracemalloc.get_traced_memory()[1] + int(embree), "tracemalloc"
        finally:
            tracemalloc.stop()
    structure = int(st.get("structure_bytes", 0) or 0) + int(st.get("bytes", 0) or 0)
    median = statistics.median(times)
    rays = int(st["rays_cast"])
    timings = st["timings"]
    trace_s = timings.get("trace", 0.0) + timings.get("attributes", 0.0)
    out = {
        "time_s": median, "times_s": times, "first_call_s": first_call,
        "rays": rays, "primary_rays": int(st["primary_rays"]),
        "rays_per_s": rays / median if median > 0 else float("inf"),
        "primary_time_per_ray_s": trace_s / max(int(st["primary_rays"]), 1),
        "structure_bytes": structure, "texture_bytes": int(st.get("texture_bytes", 0)),
        "peak_bytes": int(peak), "peak_method": method, "embree_bytes": int(embree),
        "triangles": st.get("triangles"),
        "steps_mean": st.get("steps_mean"),
        "host": platform.node(),
    }
    out.update(errors(scene, frame, ref))
    return out


__all__ = ["build_scene", "errors", "measure_point", "resample", "truth", "warm_up_scene"]
