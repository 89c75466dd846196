"""``idm-harness rays SCENE --out FILE``: the scene's exact camera rays as a file.

For renderers outside this project (any language): one origin and one unit direction per
pixel, row-major from the top-left pixel, the very rays ``run`` traces, with the lights and
the shadow-ray convention (``harness.frame_files.write_rays``; ``.npz`` holds them exactly in
float64, ``.exr`` as float32 channels with the camera's float64 parameters in its header).
Trace them, write the hits as a frame file, and judge it with ``idm-harness compare``.
An existing file is replaced only if it is a rays file this command wrote.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError
from ..safe_text import printable


def add_arguments(parser):
    parser.add_argument("scene", metavar="SCENE", help="scene file (format: docs/scenes.md) or built-in scene name")
    parser.add_argument("--out", metavar="FILE", required=True, help="the rays file to write (.npz or .exr)")
    parser.add_argument("--resolution", metavar="WxH", help="override the camera resolution, e.g. 128x128")
    from . import options as O

    O.add_quiet(parser, help="print nothing on success")


def _ours(path):
    """True if ``path`` is a rays file written by ``write_rays`` (so it may be replaced)."""
    try:
        if path.suffix.lower() == ".npz":
            import zipfile

            with zipfile.ZipFile(path) as zf:
                return {"origin.npy", "direction.npy", "shadow_convention.npy"} <= set(zf.namelist())
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            return False
        try:
            return bool(inp.spec().getattribute("idm_harness:rays"))
        finally:
            inp.close()
    except Exception:
        return False


def main(args):
    import idm

    from ..frame_files import FORMATS, write_rays
    from .run import parse_resolution, scene_overrides

    res = parse_resolution(args.resolution) if args.resolution else None
    over = scene_overrides(res)
    scene = idm.load_scene(args.scene, overrides=over or None)
    out = Path(args.out)
    if out.suffix.lower() not in FORMATS:
        raise UsageError(f"--out: expected a file name ending in {' or '.join(FORMATS)}, got {args.out!r}")
    if out.exists() and not (out.is_file() and _ours(out)):
        raise UsageError(f"--out: expected a new file (or a rays file written by idm-harness rays), got the "
                         f"existing {args.out!r}")
    from idm import limits

    W, H = scene.camera.resolution
    limits.check(float(W) * H * 6 * 8 * 3, f"{scene.name}: the rays of {W} x {H} pixels", "a smaller --resolution")
    write_rays(scene, out)
    if not args.quiet:
        print(f"{printable(scene.name, False)}: {W} x {H} rays (origin, direction per pixel, row-major from the "
              f"top-left), {len(scene.lights)} light{'s' * (len(scene.lights) != 1)}: {printable(str(out), False)}")
    return 0
