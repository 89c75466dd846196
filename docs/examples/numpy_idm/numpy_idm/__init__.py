"""numpy_idm: a small inverse displacement mapping engine in plain numpy, for idm-harness.

It implements the engine protocol of docs/engines.md (``first_hits``, ``occluded``, ``stats``)
with nothing of the project's IDM search: per object, each ray is taken to the object's local
frame and marched with a fixed step over the stretch where it is inside the shell's bounding
ball; the first sign change of g(t) = h - T(u, v) (the point's height above the base surface
less the texture's height at its (u, v), from the scene model's public ``Surface.to_uvh`` and
``HeightTexture.evaluate``) is bisected to ``tolerance``.  Normals and the Blinn shading normal
come from the model's ``idm.shading.surface_attributes``.  Shadow rays leave the hit point along
the normal's side by ``2 step`` and march the same way.

Options: ``step_texels`` (the march step as a fraction of the shortest texel, default 0.25),
``tolerance`` (on t, world units; default 1e-12 of the scene's size) and ``height_offset``
(added to every height, world units: a deliberately wrong engine for testing a gate).
"""

from __future__ import annotations

import numpy as np

api_version = 1


class NumpyIDM:
    api_version = 1
    label = "numpy_idm"

    def __init__(self, scene, step_texels=0.25, tolerance=None, height_offset=0.0):
        self.scene = scene
        size = float(scene.length_scale())
        self.tolerance = float(tolerance) if tolerance is not None else 1e-12 * size
        self.height_offset = float(height_offset)
        self.step_texels = float(step_texels)
        self.prepare_timings = {}
        self.last_phases = {}
        self.steps_taken = 0
        self.step = []
        for obj in scene.objects:
            rows, cols = obj.texture.heights.shape
            around = 2.0 * np.pi * obj.world_bounding_ball()[1]     # about a texel times the texels
            self.step.append(self.step_texels * around / max(rows, cols))

    def _g(self, obj, x_local):
        u, v, h = obj.surface.to_uvh(x_local)
        inside = obj.surface.in_domain(u, v)
        T, _, _ = obj.texture.evaluate(u, np.clip(v, 0.0, 1.0))
        return np.where(inside, h - T - self.height_offset, np.nan)

    def _march(self, k, origins, directions, t_lo, t_hi):
        """First root of g along each ray on (t_lo, t_hi) for object k (inf where none)."""
        obj = self.scene.objects[k]
        centre, radius = obj.world_bounding_ball()
        n = len(origins)
        b = np.einsum("ij,ij->i", origins - centre, directions)
        c = np.einsum("ij,ij->i", origins - centre, origins - centre) - radius * radius
        a = np.einsum("ij,ij->i", directions, directions)
        disc = b * b - a * c
        t = np.full(n, np.inf)
        live = (disc > 0) & (a > 0)
        sq = np.sqrt(np.where(live, disc, 0.0))
        start = np.maximum(t_lo, (-b - sq) / np.where(a > 0, a, 1.0))
        end = np.minimum(t_hi, (-b + sq) / np.where(a > 0, a, 1.0))
        live &= end > start
        step = self.step[k] / np.sqrt(np.where(a > 0, a, 1.0))
        rows = np.flatnonzero(live)
        t0 = start[rows]
        g0 = self._g(obj, obj.transform.to_local(origins[rows] + t0[:, None] * directions[rows]))
        lo_t = np.full(len(rows), np.nan)
        while len(rows):
            t1 = np.minimum(t0 + step[rows], end[rows])
            g1 = self._g(obj, obj.transform.to_local(origins[rows] + t1[:, None] * directions[rows]))
            self.steps_taken += len(rows)
            crossed = np.isfinite(g0) & np.isfinite(g1) & (np.sign(g0) != np.sign(g1))
            if np.any(crossed):
                r = rows[crossed]
                t[r] = self._bisect(obj, origins[r], directions[r], t0[crossed], t1[crossed], g0[crossed])
            keep = ~crossed & (t1 < end[rows])
            rows, t0, g0 = rows[keep], t1[keep], g1[keep]
        return t

    def _bisect(self, obj, o, d, a, b, ga):
        while True:
            wide = (b - a) > self.tolerance
            if not np.any(wide):
                return 0.5 * (a + b)
            m = 0.5 * (a + b)
            gm = self._g(obj, obj.transform.to_local(o + m[:, None] * d))
            left = (np.sign(gm) != np.sign(ga)) & wide
            right = ~left & wide
            b = np.where(left, m, b)
            a = np.where(right, m, a)
            ga = np.where(right, gm, ga)

    def _nearest(self, origins, directions, t_lo, t_hi):
        n = len(origins)
        t = np.full(n, np.inf)
        ids = np.full(n, -1, np.int64)
        for k in range(len(self.scene.objects)):
            tk = self._march(k, origins, directions, t_lo, np.minimum(t_hi, t))
            closer = tk < t
            t[closer], ids[closer] = tk[closer], k
        return t, ids

    def first_hits(self, origins, directions, t_min=0.0, t_max=np.inf):
        from idm.hits import Hits
        from idm.shading import surface_attributes

        n = len(origins)
        t_lo = np.broadcast_to(np.asarray(t_min, np.float64), (n,))
        t_hi = np.broadcast_to(np.asarray(t_max, np.float64), (n,))
        t, ids = self._nearest(origins, directions, t_lo, t_hi)
        hits = Hits.empty(n)
        hit = np.isfinite(t)
        hits.hit, hits.t = hit, t
        hits.position[hit] = origins[hit] + t[hit, None] * directions[hit]
        hits.object_id = ids
        for k, obj in enumerate(self.scene.objects):
            sel = np.flatnonzero(ids == k)
            if not len(sel):
                continue
            u, v, _ = obj.surface.to_uvh(obj.transform.to_local(hits.position[sel]))
            uv = np.stack([u, np.clip(v, 0.0, 1.0)], axis=-1)
            normal, shading_normal, T = surface_attributes(obj, uv)
            hits.uv[sel], hits.normal[sel], hits.shading_normal[sel], hits.height[sel] = uv, normal, shading_normal, T
        return hits

    def occluded(self, hits, light):
        from idm.engine import Occlusion

        l_dir, dist = light.towards(hits.position)
        side = np.sign(np.einsum("ij,ij->i", hits.normal, l_dir))[:, None]
        offset = 2.0 * min(self.step)
        start = hits.position + side * offset * hits.normal
        t, _ = self._nearest(start, l_dir, np.zeros(len(hits)), dist - offset)
        return Occlusion(np.isfinite(t), len(hits), 0)

    def stats(self):
        return {"method": "numpy march + bisection", "step_texels": self.step_texels, "tolerance": self.tolerance,
                "height_offset": self.height_offset, "march_steps": int(self.steps_taken)}
