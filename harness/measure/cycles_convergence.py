"""How Blender Cycles' true displacement converges to the certified reference.

``python -m harness.measure.cycles_convergence [--base 256x128 512x256 1024x512]
[--dicing 0.5] [--resolution 160x120] [--threads 2] [--out DIR]`` renders the bump
sphere (``BUMP_SPHERE``: a unit sphere with a 128x64 smoothed noise texture, scale 0.05,
bilinear) with the ``cycles`` engine at each base-mesh resolution, traces the certified
reference along the rays Cycles traced (``harness.cycles.compare``), and prints one row per
base resolution: the median, p95 and max depth error (world units, along Cycles' rays),
the ratio of the medians to the previous row (the base mesh's flat faces put the surface
off by O(h^2) of a face's size h, so about 4 per doubling), the median height error and
the coverage mismatch away from and near the silhouette.  With ``--out`` it also writes
the table as ``cycles_convergence.md`` and the rows as ``cycles_convergence.json`` (each
file complete or not at all).  Needs the ``[blender]`` extra (bpy).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time

BUMP_SPHERE = {
    "name": "cycles-bump-sphere",
    "description": "A unit sphere with 128x64 smoothed noise bumps (bilinear), for the cycles engine's convergence",
    "camera": {"eye": [0.0, -4.0, 0.8], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_y_deg": 35.0,
               "resolution": [160, 120]},
    "objects": [{"surface": "sphere", "radius": 1.0,
                 "displacement": {"texture": "noise", "params": {"size": [128, 64], "seed": 5, "smooth": 1},
                                  "scale": 0.05}}],
}

PROG = "python -m harness.measure.cycles_convergence"

COLUMNS = ("base_resolution", "dicing_rate", "depth_median", "ratio", "depth_p95", "depth_max", "height_median",
           "coverage_interior_px", "coverage_near_silhouette_px", "both_hit_px", "blender_s")


def measure(base_resolutions, dicing_rates=(0.5,), resolution=(160, 120), threads=2, progress=None):
    """One row (dict of COLUMNS) per dicing rate and base resolution (the ratio: to the row
    before at the same dicing rate)."""
    import idm
    from harness import cycles

    scene = idm.load_scene(BUMP_SPHERE).with_resolution(*resolution)
    rows = []
    for dicing_rate in dicing_rates:
        previous = None
        for base in base_resolutions:
            previous = _row(cycles, scene, base, dicing_rate, threads, previous, rows)
            if progress:
                progress(format_row(rows[-1]))
    return rows


def _row(cycles, scene, base, dicing_rate, threads, previous, rows):
    """Append the row of one base resolution and dicing rate to ``rows``; its median depth error."""
    cmp, frame, _ = cycles.compare(scene, dicing_rate=dicing_rate, base_resolution=base, threads=threads)
    m = cmp.metrics
    n_cov = m["coverage_mismatch_pixels"]
    near = round(m["coverage_mismatch_near_silhouette"] * n_cov)
    median = m["depth_error_median"]
    rows.append({"base_resolution": frame.stats["base_resolution"], "dicing_rate": dicing_rate,
                 "depth_median": median, "ratio": previous / median if previous else None,
                 "depth_p95": m["depth_error_p95"], "depth_max": m["depth_error_max"],
                 "height_median": m["height_error_median"],
                 "coverage_interior_px": int(n_cov - near), "coverage_near_silhouette_px": int(near),
                 "both_hit_px": int(m["both_hit_pixels"]), "blender_s": frame.stats["blender_seconds"]})
    return median


def _g(x):
    return "" if x is None else f"{x:.3g}"


def format_row(r):
    return (f"| {r['base_resolution']} | {r['dicing_rate']:g} | {_g(r['depth_median'])} | {_g(r['ratio'])} | "
            f"{_g(r['depth_p95'])} | {_g(r['depth_max'])} | {_g(r['height_median'])} | "
            f"{r['coverage_interior_px']} | {r['coverage_near_silhouette_px']} | {r['both_hit_px']} | "
            f"{r['blender_s']:.1f} |")


HEADER = ("| base mesh | dicing (px) | depth error median | ratio | p95 | max | height error median | "
          "coverage mismatch away from silhouette (px) | near silhouette (px) | pixels compared | Blender (s) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")


def table(rows):
    return "\n".join([HEADER] + [format_row(r) for r in rows])


def _commit():
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=os.path.dirname(os.path.abspath(__file__)), timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _write(path, text):
    from harness.atomic import atomic_file

    with atomic_file(path, "w", encoding="utf-8") as f:
        f.write(text)


def _resolution(text):
    try:
        w, h = (int(p) for p in text.lower().split("x"))
        if w > 0 and h > 0:
            return w, h
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected WxH (two positive integers, e.g. 160x120), got {text!r}")


def _positive(text):
    try:
        x = float(text)
        if x > 0:
            return x
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")


def main(argv=None):
    from harness.cli import OneLineErrors

    ap = OneLineErrors(prog=PROG,
                                 description="Cycles' median depth error against the certified reference, per "
                                             "base-mesh resolution (needs bpy)")
    ap.add_argument("--base", nargs="+", default=["256x128", "512x256", "1024x512"], metavar="NUxNV",
                    help="base-mesh resolutions (default: 256x128 512x256 1024x512)")
    ap.add_argument("--dicing", type=_positive, nargs="+", default=[0.5], metavar="PX",
                    help="dicing rates in pixels (default 0.5)")
    ap.add_argument("--resolution", type=_resolution, default=(160, 120), metavar="WxH",
                    help="image resolution (default 160x120)")
    ap.add_argument("--threads", type=int, default=2, help="Cycles render threads (default 2)")
    ap.add_argument("--out", metavar="DIR", help="also write cycles_convergence.md and .json into DIR")
    args = ap.parse_args(argv)
    from harness.cycles import CyclesError, CyclesUnsupported, blender_available
    from harness.cycles.export import parse_base_resolution

    for b in args.base:
        try:
            parse_base_resolution(b)
        except ValueError as e:
            ap.error(f"--base: {e}")
    if not blender_available():
        print(f"{PROG}: error: bpy is not installed (pip install -e '.[blender]')", file=sys.stderr)
        return 2
    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        print(f"{PROG}: error: --out {args.out}: expected a folder, found a file", file=sys.stderr)
        return 2
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    W, H = args.resolution
    dicing = ", ".join(f"{d:g}" for d in args.dicing)
    title = (f"Cycles against the certified reference: {BUMP_SPHERE['name']} at {W}x{H}, dicing {dicing} px "
             f"({stamp}, commit {_commit()})")
    print(title)
    print(HEADER, flush=True)
    t0 = time.perf_counter()
    try:
        rows = measure(args.base, args.dicing, args.resolution, args.threads, progress=lambda s: print(s, flush=True))
    except CyclesUnsupported as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except CyclesError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 1
    print(f"total {time.perf_counter() - t0:.0f} s")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        _write(os.path.join(args.out, "cycles_convergence.md"), f"{title}\n\n{table(rows)}\n")
        _write(os.path.join(args.out, "cycles_convergence.json"),
                      json.dumps({"title": title, "scene": BUMP_SPHERE, "rows": rows}, indent=1) + "\n")
        print(f"wrote {os.path.join(args.out, 'cycles_convergence.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
