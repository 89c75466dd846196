"""Running a sweep's points as Dask tasks, with a per-point cache.

Every point is an independent task (``measure.measure_point``) that depends on the
truth task of its scene (``measure.truth``).  By default the tasks run on a
``distributed.LocalCluster`` on this machine (worker processes, one thread each,
listening on 127.0.0.1 only); ``scheduler=ADDRESS`` sends them to a running cluster
(``dask scheduler`` / ``dask worker ADDRESS`` on other machines: each needs this
package installed and the scene files at the same paths).

Timing points never disturb each other: the client keeps at most **one timing task
per machine** in flight (``timing_slots``: one worker per host), so on one machine the
points are timed one after the other, and a cluster of M machines times M at once,
one each.  Nor do the truths disturb them: the oracle's truth tasks (no timing) run
first, on every worker in parallel, and the first timing task starts only when all
of them have finished.  A timing task whose worker dies is run again elsewhere (``retries``;
``allow_other_workers``), and the slots are refreshed from the live workers after
every point.

Results are cached per point under ``<cache>/sweep/<key>.json``, ``key`` a digest of
the point, the scene's content hash and the code version (every source file of
``idm``, ``reference_mesh`` and the harness modules a point runs).  The client writes
each entry (atomically) as soon as its task finishes, so a rerun after an
interruption computes only the missing points, and a worker that dies loses only the
point it was running: the scheduler runs it again on another worker.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from ..atomic import atomic_file
from ..cluster import connect
from .analysis import point_label
from .grid import truth_spec

SWEEP_FORMAT = 1


def code_version():
    """Digest of every source file a sweep point's figures depend on: the measurement module and
    everything it imports (``harness.code_version``)."""
    from ..code_version import code_version as digest

    return digest("harness.sweep.measure")


def point_key(point, scene_hash, version):
    payload = json.dumps({"point": point, "scene": scene_hash, "version": version, "format": SWEEP_FORMAT},
                         sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:32]


class PointCache:
    """JSON results per point key under ``root``; ``enabled=False`` reads and writes nothing."""

    def __init__(self, root, enabled=True):
        self.root = Path(root)
        self.enabled = enabled

    def load(self, key):
        if not self.enabled:
            return None
        try:
            data = json.loads((self.root / f"{key}.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("key") != key or not isinstance(data.get("result"), dict):
            return None                      # a foreign or damaged entry: measure again
        return data["result"]

    def store(self, key, point, result):
        if not self.enabled:
            return False
        try:
            with atomic_file(self.root / f"{key}.json", "w", encoding="utf-8") as fh:
                json.dump({"key": key, "point": point, "result": result}, fh, default=float)
        except OSError:
            return False
        return True


def timing_slots(client):
    """One live worker per host (the first by address): the workers timing points may use."""
    hosts = {}
    for addr, w in sorted(client.scheduler_info().get("workers", {}).items()):
        hosts.setdefault(w.get("host", addr), addr)
    return list(hosts.values())


def run_points(points, *, scheduler=None, workers=None, cache=None, progress=None, truth_rays=None):
    """Measure every point; returns (rows, info).

    rows : one dict per point, in the order given: the point's fields plus its figures
        (``harness.sweep.measure.measure_point``) and ``cached`` (bool).
    info : {"computed", "cached", "wall_s", "scheduler", "workers", "version"}.
    """
    import idm

    from .measure import TRUTH_RAYS, measure_point, truth

    t0 = time.perf_counter()
    version = code_version()
    hashes = {}
    for p in points:
        if p["scene"] not in hashes:
            hashes[p["scene"]] = idm.load_scene(p["scene"]).content_hash()
    keys = [point_key(p, hashes[p["scene"]], version) for p in points]
    results = [cache.load(k) if cache is not None else None for k in keys]
    todo = [i for i, r in enumerate(results) if r is None]
    info = {"cached": len(points) - len(todo), "computed": len(todo), "scheduler": scheduler or "local",
            "version": version, "workers": 0}
    if progress is not None:
        progress.advance(info["cached"])
    if todo:
        from distributed import as_completed, wait

        client, cluster = connect(scheduler, workers)
        try:
            info["workers"] = len(client.scheduler_info().get("workers", {}))
            truths = {}
            for i in todo:
                spec = truth_spec(points[i])
                sk = json.dumps(spec, sort_keys=True)
                if sk not in truths:
                    truths[sk] = client.submit(truth, spec, truth_rays or TRUTH_RAYS, pure=False, retries=3)
            if progress is not None:
                progress.step(f"truth: the oracle on {len(truths)} scene variant(s)")
            wait(list(truths.values()))           # no truth runs beside a timed frame
            pending = list(todo)
            inflight = {}                       # future -> (point index, worker address)
            done, started = 0, time.perf_counter()
            stream = as_completed()

            def fill_slots():
                busy = {addr for _, addr in inflight.values()}
                for addr in timing_slots(client):
                    if not pending:
                        return
                    if addr in busy:
                        continue
                    i = pending.pop(0)
                    spec_key = json.dumps(truth_spec(points[i]), sort_keys=True)
                    fut = client.submit(measure_point, points[i], truths[spec_key], pure=False, retries=3,
                                        workers=[addr], allow_other_workers=True)
                    inflight[fut] = (i, addr)
                    busy.add(addr)
                    stream.add(fut)

            fill_slots()
            for fut in stream:
                i, _ = inflight.pop(fut)
                results[i] = fut.result()
                if cache is not None:
                    cache.store(keys[i], points[i], results[i])
                done += 1
                if progress is not None:
                    el = time.perf_counter() - started
                    eta = el / done * (len(todo) - done)
                    progress.advance()
                    progress.step(f"{point_label(points[i])}: done {done}/{len(todo)} "
                                  f"computed, ETA {int(eta) // 60}:{int(eta) % 60:02d}")
                fill_slots()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    rows = []
    for p, r, k, i in zip(points, results, keys, range(len(points))):
        rows.append({**p, **r, "key": k, "cached": i not in todo})
    info["wall_s"] = time.perf_counter() - t0
    return rows, info


__all__ = ["PointCache", "code_version", "point_key", "run_points"]
