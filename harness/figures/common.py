"""What every figure panel uses: the panel model, the render context and image helpers."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idm.shading import srgb_preview

# Camera resolution of every figure scene unless ``--resolution`` says otherwise: enough for the
# paper's points to show, and the whole gallery stays within minutes on two cores.
DEFAULT_RESOLUTION = (256, 256)

# Metrics of IDM (and bump mapping) against the reference shown in every panel, in order.
PANEL_METRICS = (
    "coverage_mismatch", "coverage_mismatch_interior", "position_error_texels_p99",
    "position_error_attributable_texels_p99", "position_error_texels_attributable_share", "normal_angle_deg_p99",
    "shading_normal_angle_deg_p99", "shadow_mismatch", "image_error_p99", "image_psnr", "image_ssim",
    # the reference's own error: its proven per-pixel bound and the pixels it could not prove
    "reference_bound_p99", "reference_bound_max", "reference_uncertain", "reference_certified",
)


@dataclass
class Image:
    """One picture of a panel: ``name`` is its PNG's file stem."""

    name: str
    rgb: np.ndarray
    title: str
    caption: str = ""
    width: int = 288          # display width in the page (CSS px)
    legend: object = None     # the Heatmap of a colour-mapped picture: its colour bar is drawn under it


@dataclass
class Result:
    """What a panel's ``make`` returns: rows of images in the paper's pairing, the
    comparisons against the reference, notes (trusted HTML) and data for the claims."""

    rows: list                                   # [(row title, [Image, ...])]
    comparisons: list = field(default_factory=list)   # [Comparison row dicts, see Context.compare]
    notes: list = field(default_factory=list)
    data: dict = field(default_factory=dict)


@dataclass
class Panel:
    """One panel of the gallery: a row of the issue's table of the paper's figures."""

    key: str                  # slug, e.g. "fig13-14"
    figures: tuple            # the paper's figure labels it stands for ("13", "14a", "14b")
    captions: tuple           # (label, the paper's caption) per figure
    quote: str                # what the paper says about it, briefly
    section: str              # where it says so
    scenes: tuple             # built-in scene names
    make: object              # make(ctx) -> Result


class Context:
    """Scenes and frames shared by the panels and the claims of one gallery run.

    resolution : (W, H) of every figure scene's camera (None: each scene's own)
    progress : harness.progress.Progress or None
    """

    def __init__(self, resolution=DEFAULT_RESOLUTION, progress=None):
        self.resolution = resolution
        self.progress = progress
        self._scenes = {}
        self._frames = {}
        self.wall = {}

    def step(self, text):
        if self.progress is not None:
            self.progress.step(text)

    def scene(self, name, interpolation=None, resolution=None):
        """The built-in scene ``name`` (camera resolution: ``resolution``, else the
        context's override, else the scene's own), optionally with another reconstruction."""
        import idm

        res = resolution or self.resolution
        key = (name, interpolation, res)
        if key not in self._scenes:
            over = {"objects": {"displacement": {"interpolation": interpolation}}} if interpolation else None
            scene = idm.load_scene(name, overrides=over)
            self._scenes[key] = scene.with_resolution(*res) if res else scene
        return self._scenes[key]

    def frame(self, name, engine, interpolation=None):
        """The frame of engine ``engine`` (a registry name) on scene ``name``, rendered once.

        Every frame comes from the render service (``harness.service.render``) in its role, as
        ``run`` renders it: the reference refined and certified (per-pixel proven bound), IDM at
        its default tolerance."""
        from .. import service
        from ..engines import method_names
        from ..roles import BASELINE, ORACLE, REFERENCE

        key = (name, engine, interpolation)
        if key not in self._frames:
            self.step(f"{name}: rendering {engine}" + (f" ({interpolation})" if interpolation else ""))
            roles = {REFERENCE: "reference", BASELINE: "bump", ORACLE: "oracle"}
            role = roles.get(engine, "idm")
            if role == "idm" and engine not in method_names():
                raise ValueError(f"engine: expected one of {', '.join([*method_names(), *roles])}, got {engine!r}")
            options = service.reference_options() if role == "reference" else None   # certified
            r = service.render(role, self.scene(name, interpolation), engine=engine, options=options,
                               measure_memory=False)
            self._frames[key] = r.frame
            self.wall[key] = r.wall
        return self._frames[key]

    def compare(self, name, engine, label, interpolation=None, baseline="bump", baseline_label=None):
        """Comparison row: ``engine`` (and ``baseline`` if given) against the reference mesh;
        ``label`` / ``baseline_label`` head their columns in the panel's metric table."""
        from ..compare import compare

        scene = self.scene(name, interpolation)
        ref = self.frame(name, "reference_mesh", interpolation)
        test = self.frame(name, engine, interpolation)
        row = {"label": label, "scene": name, "scene_obj": scene, "engine": engine, "interpolation": interpolation,
               "comparison": compare(test, ref, scene), "reference": ref,
               "wall": {engine: self.wall[(name, engine, interpolation)],
                        "reference_mesh": self.wall[(name, "reference_mesh", interpolation)]}}
        if baseline:
            b = self.frame(name, baseline, interpolation)
            row["baseline"] = compare(b, ref, scene)
            row["baseline_label"] = baseline_label or f"{baseline} vs reference"
            row["wall"][baseline] = self.wall[(name, baseline, interpolation)]
        return row


# --------------------------------------------------------------------------- images

def preview(frame):
    """8-bit sRGB preview of a frame's image."""
    return srgb_preview(frame.image)


def project(camera, points):
    """Pixel coordinates (x from the left, y from the top, continuous: pixel k spans
    [k, k + 1)) of world points, the inverse of ``Camera.pixel_directions``."""
    import math

    p = np.atleast_2d(np.asarray(points, dtype=np.float64)) - camera.eye
    W, H = camera.resolution
    tan_half = math.tan(math.radians(camera.fov_y_deg) / 2)
    z = p @ camera.forward
    sx = (p @ camera.right) / z
    sy = (p @ camera.true_up) / z
    x = (sx / (tan_half * W / H) + 1) * W / 2
    y = (1 - sy / tan_half) * H / 2
    return np.stack([x, y], axis=1)


def crop(rgb, cx, cy, size, zoom=3):
    """A ``size`` x ``size`` crop centred near (cx, cy) (kept inside the image), enlarged
    ``zoom`` times by pixel repetition."""
    H, W = rgb.shape[:2]
    size = max(4, min(int(size), W, H))
    x0 = int(np.clip(round(cx - size / 2), 0, W - size))
    y0 = int(np.clip(round(cy - size / 2), 0, H - size))
    c = rgb[y0:y0 + size, x0:x0 + size]
    return np.repeat(np.repeat(c, zoom, axis=0), zoom, axis=1), (x0, y0, size)


def side_by_side(images, gap=4, fill=255):
    """Images of one height (uint8 RGB) concatenated left to right with a ``gap``."""
    h = max(im.shape[0] for im in images)
    parts = []
    for k, im in enumerate(images):
        if im.shape[0] < h:
            im = np.concatenate([im, np.full((h - im.shape[0],) + im.shape[1:], fill, np.uint8)], axis=0)
        parts.append(im)
        if k < len(images) - 1:
            parts.append(np.full((h, gap, 3), fill, np.uint8))
    return np.concatenate(parts, axis=1)


def outline(rgb, box, colour=(0, 255, 255)):
    """A copy of ``rgb`` with the rectangle ``box`` = (x0, y0, size) outlined."""
    out = rgb.copy()
    x0, y0, s = box
    x1, y1 = x0 + s - 1, y0 + s - 1
    out[y0, x0:x1 + 1] = colour
    out[y1, x0:x1 + 1] = colour
    out[y0:y1 + 1, x0] = colour
    out[y0:y1 + 1, x1] = colour
    return out


def figure_rgb(fig, dpi=100):
    """A matplotlib figure rendered to an (H, W, 3) uint8 array (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def new_figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h))


def png(rgb):
    """PNG bytes of an RGB array (OpenImageIO, ``harness.report.images``)."""
    from ..report.images import png_bytes

    return png_bytes(rgb)


def heat(values, unit, vmax=None, scale="auto"):
    """Heatmap RGB of an error map (``harness.report.images.heatmap``) and the heatmap."""
    from ..report.images import heatmap

    hm = heatmap(values, unit=unit, vmax=vmax, scale=scale)
    return hm.rgb, hm


def surface_plot(heights, extent, view, title="", window=(900, 560), z_scale=1.0, cmap="terrain"):
    """A height field as a smooth-shaded surface rendered off-screen with pyvista (VTK).

    heights : (H, W) samples, row 0 at v = 0; extent : (width, depth) of the grid in
    the plot's units; view : "perspective" or "plan" (looking down, still in perspective).
    """
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkLogger

    pv.OFF_SCREEN = True
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)     # no "bad X server" warning: EGL/OSMesa draws
    A = np.asarray(heights, dtype=np.float64)
    H, W = A.shape
    x = (np.arange(W) + 0.5) / W * extent[0]
    y = (np.arange(H) + 0.5) / H * extent[1]
    X, Y = np.meshgrid(x, y)
    grid = pv.StructuredGrid(X, Y, A * z_scale)
    grid["T"] = A.ravel(order="F")
    plotter = pv.Plotter(off_screen=True, window_size=window)
    try:
        plotter.set_background("white")
        plotter.add_mesh(grid, scalars="T", smooth_shading=True, cmap=cmap, show_scalar_bar=False,
                         specular=0.3)
        cx, cy = extent[0] / 2, extent[1] / 2
        span = max(extent)
        zc = float(np.mean(A)) * z_scale
        if view == "plan":
            plotter.camera_position = [(cx, cy - 0.15 * span, zc + 1.45 * span), (cx, cy, zc), (0, 1, 0)]
        else:
            plotter.camera_position = [(cx + 0.7 * span, cy - 1.25 * span, zc + 0.75 * span), (cx, cy, zc),
                                       (0, 0, 1)]
        plotter.camera.view_angle = 30.0
        if title:
            plotter.add_text(title, font_size=10, color="black")
        return np.asarray(plotter.screenshot(None, return_img=True))[..., :3].copy()
    finally:
        plotter.close()


def pairing(images, title=""):
    """The images of one panel row side by side with their titles, as one RGB picture
    (for a paper: the paper's pairing in one file)."""
    import textwrap

    fig = new_figure(3.4 * len(images), 4.3)
    for k, im in enumerate(images):
        ax = fig.add_subplot(1, len(images), k + 1)
        ax.imshow(im.rgb, interpolation="nearest")
        ax.set_title("\n".join(textwrap.wrap(im.title, 34)), fontsize=9)
        ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.92 if title else 1))
    return figure_rgb(fig, dpi=110)
