"""The suite model of ``idm-harness gate``: a TOML file of scenes and thresholds (docs/suites.md).

A suite is a TOML file (or the name of a built-in suite in ``harness/suites/``,
default ``ci``)::

    name = "ci"
    description = "..."

    [defaults]                 # for every scene (each key may be overridden per scene)
    resolution = [64, 64]
    method = "minmax"          # IDM method: one of idm.search.METHODS
    subdivisions = 4           # reference mesh grid steps per texel
    # mesh_tolerance = 1e-3    # or: reference mesh diced to this certified bound (world units)
    # refine = false           # judge against the mesh's facet hits (default: certified, refined)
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
    # engine = "numpy_idm"     # the engine under test by name instead of method (docs/engines.md) ...
    # engine_options = { step_texels = 0.25 }        # ... and its options
    # frame = "frames/a.npz"   # or: an outside renderer's frame file (relative to the suite)

``load_suite`` validates everything (scenes included) with the project's one TOML
reader (``idm.toml_input``), so every input error surfaces as one line
``<file>: <key>: expected ...`` before any rendering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from idm.scene import SceneError
from idm.search import DEFAULT_METHOD, METHODS
from idm.texture.reconstruction import INTERPOLATIONS
from idm.toml_input import Reader, did_you_mean, read_toml

from ..errors import UsageError
from ..metrics import HIGHER_IS_BETTER, all_metric_names

_SUITE_KEYS = {"name", "description", "defaults", "thresholds", "scenes"}
_SCENE_KEYS = {"scene", "label", "resolution", "method", "tolerance", "subdivisions", "dicing_rate",
               "mesh_tolerance", "refine", "interpolation", "overrides", "bump", "thresholds", "engine",
               "engine_options", "frame"}
_DEFAULT_KEYS = _SCENE_KEYS - {"scene", "label", "thresholds", "frame"}


@dataclass
class Threshold:
    metric: str
    value: float
    direction: str          # "max": value must be <= ; "min": value must be >=
    note: str = ""


@dataclass
class SuiteScene:
    label: str
    scene: object                       # idm.Scene, loaded and validated
    method: str = DEFAULT_METHOD
    tolerance: float | None = None
    subdivisions: int | None = None
    dicing_rate: float | None = None
    mesh_tolerance: float | None = None
    refine: bool = True
    bump: bool = False
    thresholds: dict = field(default_factory=dict)   # metric -> Threshold
    engine: str | None = None                        # the engine under test by name (default: method)
    engine_options: dict = field(default_factory=dict)
    frame: tuple | None = None                       # harness.frame_files.read_frame's (Frame, FrameInfo, rays)


@dataclass
class Suite:
    name: str
    description: str
    source: str
    scenes: list


def builtin_suites():
    return sorted(p.name[:-5] for p in (resources.files("harness") / "suites").iterdir() if p.name.endswith(".toml"))


def _suite_path(text):
    p = Path(text)
    if p.exists() or text.endswith(".toml") or "/" in text:
        return p
    if text in builtin_suites():
        return Path(str(resources.files("harness") / "suites" / f"{text}.toml"))
    return p


def _threshold(rd, key, metric, value):
    names = all_metric_names()
    if metric not in names:
        rd.fail(key, "a metric name (harness/metrics.py: METRICS and SCALARS; docs/suites.md)", metric, True,
                did_you_mean(metric, names))
    natural = "min" if metric in HIGHER_IS_BETTER else "max"
    if isinstance(value, dict):
        rd.table(value, key, {"max", "min", "note"})
        dirs = [d for d in ("max", "min") if d in value]
        if len(dirs) != 1:
            rd.fail(key, "exactly one of max or min")
        direction, num = dirs[0], value[dirs[0]]
        note = rd.string(value, "note", f"{key}.note", default="")
    else:
        direction, num, note = natural, value, ""
    if isinstance(num, bool) or not isinstance(num, (int, float)) or not math.isfinite(num):
        rd.fail(key, "a finite number or a table {max = ..} / {min = ..}", num, True)
    return Threshold(metric, float(num), direction, note)


_DENSITY_KEYS = ("subdivisions", "dicing_rate", "mesh_tolerance")


def _scene_options(rd, d, key, base):
    out = dict(base)
    given = [k for k in _DENSITY_KEYS if k in d]
    if len(given) > 1:
        rd.fail(f"{key}.{given[1]}", f"at most one of {', '.join(_DENSITY_KEYS)} (the reference mesh's density), "
                f"got {' and '.join(given)}")
    if given:                                  # a scene's own density replaces the one of [defaults]
        for k in _DENSITY_KEYS:
            out.pop(k, None)
    if "resolution" in d:
        out["resolution"] = rd.resolution(d["resolution"], f"{key}.resolution")
    if "method" in d:
        out["method"] = rd.string(d, "method", f"{key}.method", choices=tuple(METHODS))
    for k in ("tolerance", "dicing_rate", "mesh_tolerance"):
        if k in d:
            out[k] = rd.number(d, k, f"{key}.{k}")              # its value: check_run_options below
    if "subdivisions" in d:
        out["subdivisions"] = rd.integer(d, "subdivisions", f"{key}.subdivisions")
    from ..service import check_run_options

    try:                                           # the knobs' values, checked as everywhere else
        check_run_options({k: out.get(k) for k in ("tolerance", *_DENSITY_KEYS)}, spell=lambda k: f"{key}.{k}")
    except ValueError as exc:
        raise rd.error(f"{rd.source}: {exc}") from None
    if "interpolation" in d:
        out["interpolation"] = rd.string(d, "interpolation", f"{key}.interpolation", choices=INTERPOLATIONS)
    if "bump" in d:
        out["bump"] = rd.boolean(d, "bump", f"{key}.bump")
    if "refine" in d:
        out["refine"] = rd.boolean(d, "refine", f"{key}.refine")
    if "overrides" in d:
        out["overrides"] = rd.table(d["overrides"], f"{key}.overrides", None)
    if "engine" in d:
        from idm.engine import get_engine

        out["engine"] = rd.string(d, "engine", f"{key}.engine")
        try:
            get_engine(out["engine"])
        except ValueError as exc:
            rd.fail(f"{key}.engine", f"an engine ({exc})")
    if "engine_options" in d:
        opts = rd.table(d["engine_options"], f"{key}.engine_options", None)
        for k, v in opts.items():
            if isinstance(v, (dict, list)) or not k.isidentifier():
                rd.fail(f"{key}.engine_options.{k}", "a scalar (number, boolean, string) under an identifier", v,
                        True)
        out["engine_options"] = dict(opts)
    return out


def load_suite(text, resolution=None):
    """Parse and validate a suite file (path or built-in name); scenes are loaded too,
    so every input error surfaces before any rendering.  Raises UsageError/SceneError.

    resolution : optional (width, height) for every scene, over the suite's own (``gate --resolution``)."""
    import idm

    path = _suite_path(str(text))
    source = str(text)
    rd = Reader(source, UsageError)
    if not path.is_file():
        raise UsageError(f"{source}: file: expected an existing suite file or one of the built-in suites "
                         f"({', '.join(builtin_suites())}){did_you_mean(source, builtin_suites())}")
    data = read_toml(path, source, UsageError)
    rd.table(data, "", _SUITE_KEYS)
    name = rd.string(data, "name", "name", default=path.stem)
    if not name:
        rd.fail("name", "a non-empty string", name, True)
    desc = rd.string(data, "description", "description", default="")
    defaults = _scene_options(rd, rd.table(data.get("defaults", {}), "defaults", _DEFAULT_KEYS), "defaults", {})
    common = {}
    for metric, value in rd.table(data.get("thresholds", {}), "thresholds", None).items():
        common[metric] = _threshold(rd, f"thresholds.{metric}", metric, value)
    scenes_raw = data.get("scenes")
    if not isinstance(scenes_raw, list) or not scenes_raw:
        rd.fail("scenes", "a non-empty array of tables ([[scenes]])")
    scenes, labels = [], set()
    for i, sd in enumerate(scenes_raw):
        key = f"scenes[{i}]"
        rd.table(sd, key, _SCENE_KEYS)
        if "scene" not in sd or not isinstance(sd["scene"], str):
            rd.fail(f"{key}.scene", "a scene file (relative to the suite) or a built-in scene name",
                    sd.get("scene"), "scene" in sd)
        opts = _scene_options(rd, sd, key, defaults)
        if resolution is not None:
            opts["resolution"] = [int(resolution[0]), int(resolution[1])]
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
        label = rd.string(sd, "label", f"{key}.label", default=scene.name)
        if not label:
            rd.fail(f"{key}.label", "a non-empty string", label, True)
        if label in labels:
            rd.fail(f"{key}.label", f"a label not used by another scene ({label!r} is; set label = ...)")
        labels.add(label)
        frame = None
        if "frame" in sd:
            from ..frame_files import read_frame

            ref_frame = rd.string(sd, "frame", f"{key}.frame")
            if "engine" in sd:
                rd.fail(f"{key}.frame", "a frame file or an engine, not both")
            try:
                frame = read_frame(path.parent / ref_frame, scene)
            except UsageError as exc:
                raise UsageError(f"{source}: {key}.frame: {exc}") from None
        thr = dict(common)
        for metric, value in rd.table(sd.get("thresholds", {}), f"{key}.thresholds", None).items():
            thr[metric] = _threshold(rd, f"{key}.thresholds.{metric}", metric, value)
        scenes.append(SuiteScene(label=label, scene=scene, method=opts.get("method", DEFAULT_METHOD),
                                 tolerance=opts.get("tolerance"), subdivisions=opts.get("subdivisions"),
                                 dicing_rate=opts.get("dicing_rate"), mesh_tolerance=opts.get("mesh_tolerance"),
                                 refine=opts.get("refine", True), bump=opts.get("bump", False),
                                 thresholds=thr, engine=opts.get("engine"),
                                 engine_options=opts.get("engine_options", {}), frame=frame))
    return Suite(name=name, description=desc, source=str(path), scenes=scenes)


__all__ = ["Suite", "SuiteScene", "Threshold", "builtin_suites", "load_suite"]
