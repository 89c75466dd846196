"""``idm-harness gate [SUITE]``: run a suite of scenes against metric thresholds.

A suite is a TOML file (or the name of a built-in suite in ``harness/suites/``,
default ``ci``)::

    name = "ci"
    description = "..."

    [defaults]                 # for every scene (each key may be overridden per scene)
    resolution = [64, 64]
    method = "minmax"          # IDM method: minmax | paper
    subdivisions = 4           # reference mesh grid steps per texel
    bump = false               # also render the bump-mapping baseline

    [thresholds]               # for every scene; a scene's own [scenes.thresholds] add/override
    coverage_mismatch_interior = 0.0              # a number: an upper bound ...
    image_psnr = 40.0                             # ... or a lower bound for higher-is-better metrics
    position_error_texels_p99 = { max = 0.05, note = "measured 0.012, margin 4x" }

    [[scenes]]
    scene = "fig13-cube"       # a built-in scene name, or a path relative to the suite file
    label = "sphere-cube"      # the report page's name (default: the scene's name)
    interpolation = "bicubic"  # shortcut for overrides.objects.displacement.interpolation
    tolerance = 1e-6           # passed to idm.render
    overrides = { camera = { fov_y_deg = 30.0 } }   # deep-merged into the scene

The gate writes the report (``--out``, default ``reports/gate-<suite>/``) with
``junit.xml`` and ``summary.json`` inside it, prints one line per breach (scene,
metric, value, threshold) and exits 1 on any breach.  Reference frames are
cached on disk (``harness/cache.py``; ``--no-cache`` turns that off).
``--calibrate`` prints the measured values with suggested thresholds (and
writes ``calibration.toml`` into the report) instead of judging them.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from xml.sax.saxutils import escape as xml_escape
from xml.sax.saxutils import quoteattr

from idm.reconstruction import INTERPOLATIONS
from idm.scene import SceneError

from ..cli import UsageError
from ..metrics import HIGHER_IS_BETTER, all_metric_names

_SUITE_KEYS = {"name", "description", "defaults", "thresholds", "scenes"}
_SCENE_KEYS = {"scene", "label", "resolution", "method", "tolerance", "subdivisions", "dicing_rate",
               "interpolation", "overrides", "bump", "thresholds"}
_DEFAULT_KEYS = _SCENE_KEYS - {"scene", "label", "thresholds"}
METHODS = ("minmax", "paper")


# --------------------------------------------------------------------------- suite model

@dataclass
class Threshold:
    metric: str
    value: float
    direction: str          # "max": value must be <= ; "min": value must be >=
    note: str = ""


@dataclass
class Check:
    """One (scene, metric) judgement."""

    scene: str
    metric: str
    value: float
    threshold: float
    direction: str
    note: str = ""

    @property
    def ok(self):
        v = self.value
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return False                       # a metric that could not be computed fails
        return v <= self.threshold if self.direction == "max" else v >= self.threshold

    def line(self):
        op = ">" if self.direction == "max" else "<"
        return (f"BREACH {self.scene} {self.metric} = {_num(self.value)} {op} threshold {_num(self.threshold)}"
                + (f" ({self.note})" if self.note else ""))

    def to_dict(self):
        return {"scene": self.scene, "metric": self.metric, "value": _json_num(self.value),
                "threshold": self.threshold, "direction": self.direction, "ok": self.ok, "note": self.note}


@dataclass
class SuiteScene:
    label: str
    scene: object                       # idm.Scene, loaded and validated
    method: str = "minmax"
    tolerance: float | None = None
    subdivisions: int | None = None
    dicing_rate: float | None = None
    bump: bool = False
    thresholds: dict = field(default_factory=dict)   # metric -> Threshold


@dataclass
class Suite:
    name: str
    description: str
    source: str
    scenes: list


def _num(v):
    if v is None:
        return "nan"
    v = float(v)
    return f"{v:.6g}"


def _json_num(v):
    if v is None:
        return None
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def builtin_suites():
    return sorted(p.name[:-5] for p in (resources.files("harness") / "suites").iterdir() if p.name.endswith(".toml"))


def _suite_path(text):
    p = Path(text)
    if p.exists() or text.endswith(".toml") or "/" in text:
        return p
    if text in builtin_suites():
        return Path(str(resources.files("harness") / "suites" / f"{text}.toml"))
    return p


class _V:
    """Validation with '<file>: <key>: expected ...' messages."""

    def __init__(self, source):
        self.source = source

    def fail(self, key, expected, got=None, have=False):
        raise UsageError(f"{self.source}: {key}: expected {expected}" + (f", got {got!r}" if have else ""))

    def table(self, d, key, allowed):
        if not isinstance(d, dict):
            self.fail(key, "a table", d, True)
        for k in d:
            if allowed is not None and k not in allowed:
                self.fail(f"{key}.{k}" if key else k, f"no such key (allowed: {', '.join(sorted(allowed))})")
        return d


def _threshold(v, key, metric, value):
    names = all_metric_names()
    if metric not in names:
        close = sorted(n for n in names if n.split("_")[0] == metric.split("_")[0])[:6]
        v.fail(key, "a metric name" + (f" such as {', '.join(close)}" if close else
                                        " (see harness/metrics.py: METRICS and SCALARS)"), metric, True)
    natural = "min" if metric in HIGHER_IS_BETTER else "max"
    if isinstance(value, dict):
        v.table(value, key, {"max", "min", "note"})
        dirs = [d for d in ("max", "min") if d in value]
        if len(dirs) != 1:
            v.fail(key, "exactly one of max or min")
        direction, num = dirs[0], value[dirs[0]]
        note = value.get("note", "")
        if not isinstance(note, str):
            v.fail(f"{key}.note", "a string", note, True)
    else:
        direction, num, note = natural, value, ""
    if isinstance(num, bool) or not isinstance(num, (int, float)) or not math.isfinite(num):
        v.fail(key, "a finite number or a table {max = ..} / {min = ..}", num, True)
    return Threshold(metric, float(num), direction, note)


def _scene_options(v, d, key, base):
    out = dict(base)
    if "resolution" in d:
        r = d["resolution"]
        if (not isinstance(r, list) or len(r) != 2 or any(isinstance(x, bool) or not isinstance(x, int) for x in r)
                or min(r) < 1):
            v.fail(f"{key}.resolution", "[width, height], two positive integers", r, True)
        out["resolution"] = r
    if "method" in d:
        if d["method"] not in METHODS:
            v.fail(f"{key}.method", f"one of {', '.join(METHODS)}", d["method"], True)
        out["method"] = d["method"]
    for k, lo_open in (("tolerance", True), ("dicing_rate", True)):
        if k in d:
            x = d[k]
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0 or not math.isfinite(x):
                v.fail(f"{key}.{k}", "a positive number", x, True)
            out[k] = float(x)
    if "subdivisions" in d:
        x = d["subdivisions"]
        if isinstance(x, bool) or not isinstance(x, int) or x < 1:
            v.fail(f"{key}.subdivisions", "a positive integer", x, True)
        out["subdivisions"] = x
    if "interpolation" in d:
        if d["interpolation"] not in INTERPOLATIONS:
            v.fail(f"{key}.interpolation", f"one of {', '.join(INTERPOLATIONS)}", d["interpolation"], True)
        out["interpolation"] = d["interpolation"]
    if "bump" in d:
        if not isinstance(d["bump"], bool):
            v.fail(f"{key}.bump", "true or false", d["bump"], True)
        out["bump"] = d["bump"]
    if "overrides" in d:
        if not isinstance(d["overrides"], dict):
            v.fail(f"{key}.overrides", "a table", d["overrides"], True)
        out["overrides"] = d["overrides"]
    return out


def load_suite(text):
    """Parse and validate a suite file (path or built-in name); scenes are loaded too,
    so every input error surfaces before any rendering.  Raises UsageError/SceneError."""
    import idm

    path = _suite_path(str(text))
    source = str(text)
    v = _V(source)
    if not path.is_file():
        raise UsageError(f"{source}: file: expected an existing suite file or one of the built-in suites "
                         f"({', '.join(builtin_suites())})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{source}: TOML syntax: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{source}: file: expected a readable UTF-8 TOML file ({exc})") from None
    v.table(data, "", _SUITE_KEYS)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        v.fail("name", "a non-empty string", name, True)
    desc = data.get("description", "")
    if not isinstance(desc, str):
        v.fail("description", "a string", desc, True)
    defaults = _scene_options(v, v.table(data.get("defaults", {}), "defaults", _DEFAULT_KEYS), "defaults", {})
    common = {}
    for metric, value in v.table(data.get("thresholds", {}), "thresholds", None).items():
        common[metric] = _threshold(v, f"thresholds.{metric}", metric, value)
    scenes_raw = data.get("scenes")
    if not isinstance(scenes_raw, list) or not scenes_raw:
        v.fail("scenes", "a non-empty array of tables ([[scenes]])")
    scenes, labels = [], set()
    for i, sd in enumerate(scenes_raw):
        key = f"scenes[{i}]"
        v.table(sd, key, _SCENE_KEYS)
        if "scene" not in sd or not isinstance(sd["scene"], str):
            v.fail(f"{key}.scene", "a scene file (relative to the suite) or a built-in scene name",
                   sd.get("scene"), "scene" in sd)
        opts = _scene_options(v, sd, key, defaults)
        over = dict(opts.get("overrides", {}))
        if "resolution" in opts:
            over = {**over, "camera": {**over.get("camera", {}), "resolution": opts["resolution"]}}
        if "interpolation" in opts:
            obj = dict(over.get("objects", {}))
            obj["displacement"] = {**obj.get("displacement", {}), "interpolation": opts["interpolation"]}
            over["objects"] = obj
        ref = sd["scene"]
        scene_path = path.parent / ref
        target = str(scene_path) if (scene_path.exists() or ref.endswith(".toml")) else ref
        try:
            scene = idm.load_scene(target, overrides=over or None)
        except SceneError as exc:
            raise SceneError(f"{source}: {key}.scene: {exc}") from None
        label = sd.get("label", scene.name)
        if not isinstance(label, str) or not label:
            v.fail(f"{key}.label", "a non-empty string", label, True)
        if label in labels:
            v.fail(f"{key}.label", f"a label not used by another scene ({label!r} is; set label = ...)")
        labels.add(label)
        thr = dict(common)
        own = sd.get("thresholds", {})
        v.table(own, f"{key}.thresholds", None)
        for metric, value in own.items():
            thr[metric] = _threshold(v, f"{key}.thresholds.{metric}", metric, value)
        scenes.append(SuiteScene(label=label, scene=scene, method=opts.get("method", "minmax"),
                                 tolerance=opts.get("tolerance"), subdivisions=opts.get("subdivisions"),
                                 dicing_rate=opts.get("dicing_rate"), bump=opts.get("bump", False),
                                 thresholds=thr))
    return Suite(name=name, description=desc, source=str(path), scenes=scenes)


# --------------------------------------------------------------------------- judging

def judge(label, metrics, thresholds):
    return [Check(label, t.metric, metrics.get(t.metric, math.nan), t.value, t.direction, t.note)
            for t in thresholds.values()]


def junit_xml(suite, results, wall):
    """JUnit XML: one testsuite, one testcase per (scene, metric)."""
    cases, n, failures = [], 0, 0
    for r in results:
        t = sum(r.wall.values())
        per = t / max(len(r.checks), 1)
        for c in r.checks:
            n += 1
            op = "<=" if c.direction == "max" else ">="
            case = (f"<testcase classname={quoteattr(f'{suite.name}.{r.label}')} name={quoteattr(c.metric)} "
                    f'time="{per:.3f}">')
            if not c.ok:
                failures += 1
                msg = f"{c.metric} = {_num(c.value)}, expected {op} {_num(c.threshold)}"
                case += f"<failure message={quoteattr(msg)} type=\"threshold\">{xml_escape(c.line())}</failure>"
            else:
                case += f"<system-out>{xml_escape(f'{c.metric} = {_num(c.value)} {op} {_num(c.threshold)}')}</system-out>"
            cases.append(case + "</testcase>")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f"<testsuites><testsuite name={quoteattr('idm-harness gate ' + suite.name)} tests=\"{n}\" "
            f'failures="{failures}" errors="0" time="{wall:.3f}">\n' + "\n".join(cases)
            + "\n</testsuite></testsuites>\n")


# Metrics that --calibrate measures and proposes thresholds for (besides those already in the suite).
CALIBRATION_METRICS = (
    "coverage_mismatch", "coverage_mismatch_interior", "shadow_mismatch", "shadow_mismatch_interior",
    "position_error_texels_p99", "normal_angle_deg_median", "normal_angle_deg_p99",
    "shading_normal_angle_deg_p99", "uv_error_texels_p99", "image_psnr", "image_ssim",
)
# Smallest proposed bound for a fraction of pixels: one to a few pixels of a 64x64 scene.
FRACTION_FLOOR = {"coverage_mismatch": 0.002, "shadow_mismatch": 0.002,
                  "coverage_mismatch_interior": 0.001, "shadow_mismatch_interior": 0.001}
# Image bounds are never stricter than this: a pixel or two that flips (which the
# fraction floors above allow) costs a 64x64 image about this much.
PSNR_CAP = 40.0
SSIM_CAP = 0.999


def _round_up(x, digits=2):
    if x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10 ** e - 1e-9) * 10 ** e


def suggest(metric, value, direction, factor):
    """A threshold from a measured value and a margin ``factor`` (the policy --calibrate uses).

    * errors (upper bounds): ``factor`` x the measured value, rounded up to two
      significant digits; fractions of pixels at least ``FRACTION_FLOOR`` (a
      measured 0 must not become a threshold of 0: one pixel would fail it);
    * image PSNR: the measured value minus 10 log10(factor) dB (``factor`` x the
      mean squared error), rounded down to 0.1 dB, at most ``PSNR_CAP``;
    * image SSIM: 1 - factor x (1 - measured), rounded down to 1e-4, at most ``SSIM_CAP``.
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    if direction == "max":
        bound = value * factor
        if metric in FRACTION_FLOOR:
            bound = max(bound, FRACTION_FLOOR[metric])
        return _round_up(max(bound, 1e-9))
    if metric == "image_ssim":
        return min(math.floor((1.0 - (1.0 - value) * factor) * 1e4) / 1e4, SSIM_CAP)
    if metric == "image_psnr":
        return min(math.floor((value - 10.0 * math.log10(factor)) * 10) / 10, PSNR_CAP)
    return value / factor


def calibration_rows(results, suite_scenes, margin):
    """[(label, metric, direction, measured, current threshold or None, suggested)]."""
    rows = []
    by_label = {s.label: s for s in suite_scenes}
    for r in results:
        thr = by_label[r.label].thresholds if r.label in by_label else {}
        names = list(CALIBRATION_METRICS) + [m for m in thr if m not in CALIBRATION_METRICS]
        for m in names:
            direction = thr[m].direction if m in thr else ("min" if m in HIGHER_IS_BETTER else "max")
            value = r.comparison.metrics.get(m, math.nan)
            rows.append((r.label, m, direction, value, thr[m].value if m in thr else None,
                         suggest(m, value, direction, margin)))
    return rows


def calibration_toml(suite, rows, margin):
    """Per-scene ``[scenes.thresholds]`` blocks, ready to paste under each ``[[scenes]]``."""
    lines = [f"# idm-harness gate --calibrate on suite {suite.name!r}: proposed thresholds, margin {margin:g}x",
             "# (policy: harness/commands/gate.py, suggest).  Paste each block under its [[scenes]].", ""]
    label = None
    for lab, m, direction, value, current, proposed in rows:
        if lab != label:
            lines += ["", f"# --- {lab}", "[scenes.thresholds]"]
            label = lab
        if proposed is None:
            lines.append(f"# {m}: measured {_num(value)}, no threshold proposed")
            continue
        lines.append(f'{m} = {{ {direction} = {proposed:.6g}, note = "measured {_num(value)}, margin {margin:g}x" }}')
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- command

def add_arguments(parser):
    parser.add_argument("suite", nargs="?", default="ci", metavar="SUITE",
                        help="suite file or built-in suite name (default: ci)")
    parser.add_argument("--out", metavar="DIR", help="report folder (default reports/gate-<suite>/)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write cached reference frames")
    parser.add_argument("--cache-dir", metavar="DIR", help="reference frame cache (default: $IDM_HARNESS_CACHE "
                        "or ~/.cache/idm-harness)")
    parser.add_argument("--method", choices=METHODS, help="override every scene's IDM method")
    parser.add_argument("--tolerance", type=float, help="override every scene's IDM tolerance")
    parser.add_argument("--only", metavar="LABEL", action="append",
                        help="run only the scenes with this label (repeatable)")
    parser.add_argument("--calibrate", action="store_true",
                        help="measure and suggest thresholds instead of judging (exit 0)")
    parser.add_argument("--margin", type=float, default=3.0,
                        help="with --calibrate: suggested threshold = margin x measured error (default 3)")
    parser.add_argument("--no-annotated", action="store_true",
                        help="skip the annotated (colour bar) PNG copies of the error maps")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress display")


def run_suite(suite, *, out, cache, progress=None, engines=None, method=None, tolerance=None,
              annotated=True, calibrate=False, margin=3.0, command=None):
    """Run every scene of ``suite``, judge the thresholds and write the report.

    Returns (results, breaches, wall seconds, index path).
    """
    from ..report import Section, build_report, table
    from ..runner import run_scene

    t0 = time.perf_counter()
    results = []
    for s in suite.scenes:
        r = run_scene(s.scene, s.label, method=method or s.method,
                      tolerance=tolerance if tolerance is not None else s.tolerance,
                      subdivisions=s.subdivisions, dicing_rate=s.dicing_rate, bump=s.bump, cache=cache,
                      progress=progress, engines=engines)
        r.checks = judge(s.label, r.comparison.metrics, s.thresholds)
        results.append(r)
        if progress is not None:
            progress.advance()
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
                             "metrics": {k: _json_num(v) for k, v in r.comparison.metrics.items()}}
                   for r in results},
    }
    files = {"summary.json": json.dumps(summary, indent=1), "junit.xml": junit_xml(suite, results, wall)}
    sections = []
    if calibrate:
        rows = calibration_rows(results, suite.scenes, margin)
        files["calibration.toml"] = calibration_toml(suite, rows, margin)
        sections.append(Section("Calibration", "<p>Measured values and suggested thresholds "
                                f"(margin {margin:g}×; see <code>calibration.toml</code>).</p>"
                                + table(["scene", "metric", "bound", "measured", "current threshold", "suggested"],
                                        [[a, b, c, d, "—" if e is None else e, "—" if f is None else f]
                                         for a, b, c, d, e, f in rows])))
    gate = {"suite": suite.name, "breaches": [] if calibrate else breaches, "n_checks": n_checks,
            "wall": f"{wall:.1f} s"}
    index = build_report(out, results, title=f"idm-harness gate: {suite.name}", index_sections=sections,
                         root_files=files, gate=gate, command=command, progress=progress, annotated=annotated,
                         meta={"suite": suite.name})
    return results, breaches, wall, index


def main(args):
    from ..cache import FrameCache
    from ..progress import Progress
    from ..report import check_output_folder
    from .. import runner
    from ..runner import command_line, slugify

    suite = load_suite(args.suite)
    if args.tolerance is not None and not 0 < args.tolerance < float("inf"):
        raise UsageError(f"--tolerance: expected a positive number, got {args.tolerance}")
    if not args.margin >= 1.0:
        raise UsageError(f"--margin: expected a number >= 1, got {args.margin}")
    if args.only:
        known = [s.label for s in suite.scenes]
        missing = [x for x in args.only if x not in known]
        if missing:
            raise UsageError(f"--only: expected scene labels of suite {suite.name!r} ({', '.join(known)}), "
                             f"got {', '.join(missing)}")
        suite.scenes = [s for s in suite.scenes if s.label in args.only]
    out = Path(args.out) if args.out else Path("reports") / f"gate-{slugify(suite.name)}"
    check_output_folder(out)
    if runner.ENGINES["idm"] is runner._idm_render:            # not replaced by a test
        for m in sorted({args.method or s.method for s in suite.scenes}):
            runner.check_method(m)
    cache = FrameCache(args.cache_dir, enabled=not args.no_cache)
    progress = Progress(total=len(suite.scenes), enabled=False if args.quiet else None)
    with progress:
        results, breaches, wall, index = run_suite(
            suite, out=out, cache=cache, progress=progress, method=args.method, tolerance=args.tolerance,
            annotated=not args.no_annotated, calibrate=args.calibrate, margin=args.margin,
            command=command_line("gate", [args.suite]))
    n_checks = sum(len(r.checks) for r in results)
    if args.calibrate:
        print(f"gate {suite.name}: calibration ({len(results)} scenes, {wall:.1f} s, margin {args.margin:g}x)")
        for label, m, direction, value, current, proposed in calibration_rows(results, suite.scenes, args.margin):
            print(f"  {label:26s} {m:30s} {direction} measured {_num(value):>11s}  suggested "
                  f"{_num(proposed):>11s}  current {'-' if current is None else _num(current)}")
        print(f"report: {index}")
        return 0
    for c in breaches:
        print(c.line())
    verdict = "FAIL" if breaches else "pass"
    print(f"gate {suite.name}: {verdict}, {len(breaches)} breach{'es' * (len(breaches) != 1)} in {n_checks} "
          f"checks over {len(results)} scenes ({wall:.1f} s; reference cache {cache.hits} hits, "
          f"{cache.misses} misses{'' if cache.enabled else ', off'})")
    print(f"report: {index}")
    return 1 if breaches else 0
