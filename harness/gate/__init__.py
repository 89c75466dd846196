"""``idm-harness gate``: a suite of scenes judged against metric thresholds.

* ``suite`` -- the suite file model and its validation (``load_suite``);
* ``judge`` -- ``Check`` (one scene, one metric) and ``judge``;
* ``junit`` -- the JUnit XML of a run;
* ``calibrate`` -- ``--calibrate``: measured values and suggested thresholds;
* ``run_suite`` (here) -- render every scene, judge it, write the report with
  ``summary.json`` and ``junit.xml``.  The command line is ``harness/commands/gate.py``.
"""

from __future__ import annotations

import json
import time

from .calibrate import calibration_rows, calibration_toml, suggest
from .judge import Check, fmt_number, json_number, judge
from .junit import junit_xml
from .suite import Suite, SuiteScene, Threshold, builtin_suites, load_suite


def duration(seconds):
    """``12.3 s`` under a minute, ``4 min 05 s`` above."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m} min {s:02d} s"


def _run_on_cluster(suite, options, cache, scheduler, progress):
    """Each scene as one task on the Dask cluster at ``scheduler`` (its workers need this
    package and the scene files; the reference cache folder is theirs, if they share it)."""
    from distributed import as_completed

    from ..cluster import connect
    from ..runner import run_scene

    client, _ = connect(scheduler)
    try:
        futures = {client.submit(run_scene, s.scene, s.label, cache=cache, pure=False, retries=2, **opts): i
                   for i, (s, opts) in enumerate(zip(suite.scenes, options))}
        results = [None] * len(futures)
        for fut in as_completed(list(futures)):
            results[futures[fut]] = fut.result()
            if progress is not None:
                progress.advance()
                progress.step(f"{results[futures[fut]].label}: done on the cluster")
    finally:
        client.close()
    if cache is not None:                  # the workers' own cache objects counted their lookups
        cache.hits = sum(1 for r in results if r.cached.get("reference"))
        cache.misses = len(results) - cache.hits if cache.enabled else 0
    return results


def run_suite(suite, *, out, cache, progress=None, engines=None, method=None, tolerance=None,
              annotated=True, calibrate=False, margin=3.0, command=None, scheduler=None, engine=None,
              engine_options=None):
    """Run every scene of ``suite``, judge the thresholds and write the report.

    scheduler : a Dask scheduler address: each scene runs as a task on that cluster
        (``engines`` overrides are local only and are not sent).
    engine, engine_options : the engine under test for every scene (instead of each scene's own
        ``engine`` or ``method``; a scene with a ``frame`` keeps its frame)

    Returns (results, breaches, wall seconds, index path).
    """
    from ..report import Section, build_report, table
    from ..runner import run_scene

    t0 = time.perf_counter()
    options = [dict(method=method or s.method, tolerance=tolerance if tolerance is not None else s.tolerance,
                    subdivisions=s.subdivisions, dicing_rate=s.dicing_rate, mesh_tolerance=s.mesh_tolerance,
                    refine=s.refine, bump=s.bump, engine=engine or s.engine,
                    engine_options=dict(s.engine_options if engine is None else engine_options or {}),
                    frame=s.frame) for s in suite.scenes]
    if scheduler:
        results = _run_on_cluster(suite, options, cache, scheduler, progress)
    else:
        results = []
        for s, opts in zip(suite.scenes, options):
            results.append(run_scene(s.scene, s.label, cache=cache, progress=progress, engines=engines, **opts))
            if progress is not None:
                progress.advance()
    for s, r in zip(suite.scenes, results):
        r.checks = judge(s.label, r.comparison.metrics, s.thresholds)
        if r.engine_error:                  # a failed engine is judged on nothing else: one breach
            r.checks = [Check(s.label, "engine_valid", 0.0, 1.0, "min", r.engine_error)]
        if r.reference_error:               # a failed reference judges nothing: one breach of its own
            r.checks.append(Check(s.label, "reference_valid", 0.0, 1.0, "min", r.reference_error))
    wall = time.perf_counter() - t0
    breaches = [c for r in results for c in r.checks if not c.ok]
    n_checks = sum(len(r.checks) for r in results)
    summary = {
        "suite": suite.name, "source": suite.source, "passed": not breaches, "calibrate": calibrate,
        "n_scenes": len(results), "n_checks": n_checks, "n_breaches": len(breaches), "wall_s": wall,
        "cache": {"enabled": bool(cache and cache.enabled), "hits": cache.hits if cache else 0,
                  "misses": cache.misses if cache else 0, "dir": str(cache.root) if cache else None},
        "breaches": [c.to_dict() for c in breaches],
        "scenes": {r.label: {"scene": r.scene.name, "params": r.params, "wall_s": r.wall, "cached": r.cached,
                             "checks": [c.to_dict() for c in r.checks],
                             "metrics": {k: json_number(v) for k, v in r.comparison.metrics.items()}}
                   for r in results},
    }
    files = {"summary.json": json.dumps(summary, indent=1), "junit.xml": junit_xml(suite, results, wall)}
    sections = []
    if calibrate:
        rows = calibration_rows(results, suite.scenes, margin)
        files["calibration.toml"] = calibration_toml(suite, rows, margin)
        from ..metrics import metric_info
        from .calibrate import note

        sections.append(Section("Calibration", "<p>Measured values and suggested thresholds "
                                f"(margin {margin:g}×; see <code>calibration.toml</code>), in the units the suite "
                                "file takes: fractions as fractions (the scene table above shows them as %).</p>"
                                + table(["scene", "metric", "unit", "bound", "measured", "current threshold",
                                         "suggested", "how"],
                                        [[a, b, metric_info(b)[1] or "—", c, d, "—" if e is None else e,
                                          "—" if f is None else f, note(b, d, c, margin).split("; ", 1)[-1]]
                                         for a, b, c, d, e, f in rows]), anchor="calibration"))
    gate = {"suite": suite.name, "breaches": breaches, "n_checks": n_checks, "calibrate": calibrate,
            "wall": f"scenes rendered and compared in {duration(wall)}"}
    index = build_report(out, results, title=f"idm-harness gate: {suite.name}", index_sections=sections,
                         root_files=files, gate=gate, command=command, progress=progress, annotated=annotated,
                         meta={"suite": suite.name})
    return results, breaches, wall, index


__all__ = ["Check", "Suite", "SuiteScene", "Threshold", "builtin_suites", "calibration_rows", "calibration_toml", "duration",
           "fmt_number", "json_number", "judge", "junit_xml", "load_suite", "run_suite", "suggest"]
