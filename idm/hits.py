"""The result types every engine returns: ``Hits`` (per ray) and ``Frame`` (per pixel).

idm (both methods), the reference mesh and the brute-force oracle all fill the
same fields, so tests and the harness can loop over engines (``docs/design.md``, Hits and Frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

# Special-case flags (bit set in ``Hits.flags``), shared by every method.
POLE = 1 << 0             # the searched ray segment reached a pole (v = 0 or 1) of a sphere
EQUATOR = 1 << 1          # the ray crossed the equator (v = 1/2) inside the shell (sphere)
SEAM = 1 << 2             # the ray crossed the u seam (u = 0 = 1) inside the shell
AXIS_PLANE = 1 << 3       # the ray lies in a plane containing the axis (u constant or jumping by 1/2)
SILHOUETTE = 1 << 4       # the ray misses the inner offset bound (silhouette ray)
GRAZING = 1 << 5          # the ray is tangent (or nearly) to an offset bound or to the surface
THROUGH_AXIS = 1 << 6     # the ray passes through the axis inside the shell (paper case i)
INSIDE_SHELL = 1 << 7     # the ray's origin lies inside the shell between the bounds
OPEN_END = 1 << 8         # the ray met the open end of a cylinder/cone or the edge of a plane
TURNING_POINT = 1 << 9    # v has an interior extremum on the segment (paper case iii)
TANGENT = 1 << 10         # within float64's rounding floor of the surface, no provable crossing (reference)
BUDGET_EXHAUSTED = 1 << 15  # the search stopped at its step budget (result unreliable)

FLAG_NAMES = {
    POLE: "pole", EQUATOR: "equator", SEAM: "seam", AXIS_PLANE: "axis-plane",
    SILHOUETTE: "silhouette", GRAZING: "grazing", THROUGH_AXIS: "through-axis",
    INSIDE_SHELL: "inside-shell", OPEN_END: "open-end", TURNING_POINT: "turning-point",
    TANGENT: "tangent", BUDGET_EXHAUSTED: "budget-exhausted",
}


def flag_names(value):
    """Names of the flags set in one flags value."""
    return [name for bit, name in FLAG_NAMES.items() if int(value) & bit]


@dataclass
class Hits:
    """One row per ray.  Misses have hit False, t inf, object_id -1, NaN geometry.

    position : (N, 3) float64 world hit point
    normal : (N, 3) geometric unit normal (world)
    shading_normal : (N, 3) Blinn shading normal (world)
    uv : (N, 2) surface parameters; height : (N,) T at the hit
    flags : (N,) uint32 special cases met; steps : (N,) work counter
    bound : (N,) float64, world units: a proven bound on the distance along the ray between
        the reported hit and the exact first hit (0 for a proven miss, inf where no proof was
        found); NaN for engines that do not certify their hits
    uncertain : (N,) bool, True where a certifying engine could not prove its result
        (grazing rays, silhouettes, thin features); always False for the others
    """

    hit: np.ndarray
    t: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    shading_normal: np.ndarray
    uv: np.ndarray
    height: np.ndarray
    object_id: np.ndarray
    flags: np.ndarray
    steps: np.ndarray
    bound: np.ndarray = None
    uncertain: np.ndarray = None

    def __post_init__(self):
        n = len(self.hit)
        if self.bound is None:
            self.bound = np.full(n, np.nan)
        if self.uncertain is None:
            self.uncertain = np.zeros(n, bool)

    @classmethod
    def empty(cls, n):
        nan3 = np.full((n, 3), np.nan)
        return cls(hit=np.zeros(n, bool), t=np.full(n, np.inf), position=nan3.copy(),
                   normal=nan3.copy(), shading_normal=nan3.copy(), uv=np.full((n, 2), np.nan),
                   height=np.full(n, np.nan), object_id=np.full(n, -1, np.int64),
                   flags=np.zeros(n, np.uint32), steps=np.zeros(n, np.int64))

    def __len__(self):
        return len(self.hit)

    def take(self, index):
        return Hits(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def rows(self, index):
        """Rows ``index`` as a ``Hits`` whose fields are gathered when first read: ``take``
        without copying the fields nobody reads (the render driver hands the rows that hit
        to ``Engine.occluded``, which reads a few).  Valid while self is not modified."""
        return _HitRows(self, index)

    def assign(self, index, other):
        """Rows ``index`` of self take the rows of ``other`` (in place)."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(other, f.name)

    def merge_nearest(self, other):
        """Keep, per ray, the nearer hit of self and other (in place); flags and steps add up."""
        closer = other.t < self.t
        flags = self.flags | other.flags
        steps = self.steps + other.steps
        self.assign(closer, other.take(closer))
        self.flags, self.steps = flags, steps


class _Gathered:
    """A field of ``_HitRows``: ``base.<field>[index]``, gathered on first read and then kept
    in the instance (a non-data descriptor, so the kept value shadows it)."""

    def __init__(self, name):
        self.name = name

    def __get__(self, rows, owner=None):
        if rows is None:
            return self
        value = getattr(rows._base, self.name)[rows._index]
        rows.__dict__[self.name] = value
        return value


class _HitRows(Hits):
    """``Hits.rows``: each field is ``base.<field>[index]``, gathered when first read."""

    def __init__(self, base, index):      # no dataclass __init__: nothing is gathered yet
        self._base, self._index = base, index


for _f in fields(Hits):
    setattr(_HitRows, _f.name, _Gathered(_f.name))


@dataclass
class Frame:
    """Per-pixel results, shaped (H, W, ...); ``shadow`` is (H, W, n_lights) bool
    (True = the light is blocked), ``image`` (H, W, 3) linear RGB, ``stats`` a
    dict of timings (seconds per phase), rays cast, peak memory and, for the
    mesh, triangles and bytes.  ``bound`` (H, W) float64 and ``uncertain`` (H, W)
    bool are the per-pixel fields of ``Hits`` (NaN / False for engines that do
    not certify their hits)."""

    hit: np.ndarray
    t: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    shading_normal: np.ndarray
    uv: np.ndarray
    height: np.ndarray
    object_id: np.ndarray
    flags: np.ndarray
    steps: np.ndarray
    shadow: np.ndarray
    image: np.ndarray
    stats: dict = field(default_factory=dict)
    bound: np.ndarray = None
    uncertain: np.ndarray = None
    shadow_uncertain: np.ndarray = None

    def __post_init__(self):
        if self.bound is None:
            self.bound = np.full(self.hit.shape, np.nan)
        if self.uncertain is None:
            self.uncertain = np.zeros(self.hit.shape, bool)
        if self.shadow_uncertain is None:
            self.shadow_uncertain = np.zeros(self.shadow.shape, bool)

    @classmethod
    def from_hits(cls, hits, resolution, shadow, image, stats=None):
        W, H = resolution
        kw = {f.name: getattr(hits, f.name).reshape((H, W) + getattr(hits, f.name).shape[1:])
              for f in fields(Hits)}
        return cls(**kw, shadow=shadow.reshape(H, W, -1), image=image.reshape(H, W, 3),
                   stats=dict(stats or {}))

    @property
    def resolution(self):
        H, W = self.hit.shape
        return W, H
