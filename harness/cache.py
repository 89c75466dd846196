"""On-disk cache of reference frames.

A reference render depends on the scene's content, the reference parameters
(subdivisions, dicing rate) and the code that made it.  The cache key is a
digest of all three: ``Scene.content_hash()``, the parameters as JSON, and the
*version* — a digest of every source file of every package the reference engine
imports, the scene model and its kernels included (``harness.code_version``), so
editing any of them invalidates its cached frames without anyone bumping a number.

Frames are stored as ``<key>.npz`` (every Frame array, ``stats`` as JSON, and
the key itself), written to a temporary file and renamed, so a crashed run never
leaves a half-written entry.  Nothing read back is trusted: an entry is used only
if it is readable, holds its own key, and every array has the dtype and shape of
a Frame of the scene it is looked up for, with finite values where a hit says so
(``validate_frame``); anything else counts as a miss (``rejected``) and the frame
is rendered again and stored over it.

Location: ``$IDM_HARNESS_CACHE`` if set, else ``$XDG_CACHE_HOME/idm-harness``,
else ``~/.cache/idm-harness``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import fields
from pathlib import Path

import numpy as np

from idm.hits import Frame

from .atomic import atomic_file

CACHE_FORMAT = 2


def default_cache_dir():
    env = os.environ.get("IDM_HARNESS_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "idm-harness"


def frame_key(scene, engine, params, version):
    payload = json.dumps({"scene": scene.content_hash(), "engine": engine, "params": params,
                          "version": version, "format": CACHE_FORMAT}, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:32]


def validate_frame(arrays, scene=None):
    """'' if ``arrays`` (Frame field -> array) can be a Frame of ``scene``, else what is wrong
    (``harness.engine_check.check_frame``: the one check of a frame, for cached frames as for
    engines' and files')."""
    from .engine_check import check_frame

    return check_frame(arrays, scene)


class FrameCache:
    """Frames on disk under ``root``; ``enabled=False`` makes every lookup miss and
    every store a no-op (the ``--no-cache`` flag)."""

    def __init__(self, root=None, enabled=True):
        self.root = Path(root) if root is not None else default_cache_dir()
        self.enabled = enabled
        self.hits = 0
        self.misses = 0
        self.rejected = 0              # entries read but not trusted (see validate_frame)
        self.last_rejection = ""

    def path(self, key):
        return self.root / f"{key}.npz"

    def load(self, key, scene=None):
        """The cached Frame for ``key``, or None (missing, unreadable or invalid).

        scene : when given, the frame must have its resolution, lights and objects
        """
        if not self.enabled:
            return None
        p = self.path(key)
        try:
            with np.load(p, allow_pickle=False) as z:
                stored_key = str(z["key"])
                arrays = {f.name: z[f.name] for f in fields(Frame) if f.name != "stats"}
                stats = json.loads(str(z["stats"]))
        except FileNotFoundError:
            self.misses += 1
            return None
        except Exception:                      # unreadable: OSError, a bad zip member, no such field
            self.misses += 1
            self.rejected += 1
            return None
        problem = "" if stored_key == key else f"entry holds key {stored_key[:12]}…"
        problem = problem or validate_frame(arrays, scene)
        if problem or not isinstance(stats, dict):
            self.misses += 1
            self.rejected += 1
            self.last_rejection = problem or "stats is not a table"
            return None
        self.hits += 1
        stats["cache"] = {"hit": True, "key": key}
        return Frame(**arrays, stats=stats)

    def store(self, key, frame):
        """Write atomically; a cache that cannot be written is skipped with no error
        (the render is still valid), and False is returned."""
        if not self.enabled:
            return False
        try:
            arrays = {f.name: getattr(frame, f.name) for f in fields(Frame) if f.name != "stats"}
            stats = json.dumps(frame.stats, default=str)
            with atomic_file(self.path(key)) as fh:
                np.savez_compressed(fh, stats=np.array(stats), key=np.array(key), **arrays)
        except OSError:
            return False
        return True
