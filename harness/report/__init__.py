"""HTML reports: ``build_report(out, results, pages=..., index_sections=...)``.

Building blocks for other commands' pages are re-exported here: ``Section`` and
``Page`` (extension points), ``esc``/``fmt``/``table``/``svg_histogram``
(HTML), ``write_png``/``write_exr``/``heatmap`` (images), and
``report_folder`` (atomic output folders).  See ``builder.py`` for the layout.
"""

from .builder import Page, Section, build_report
from .html import esc, fmt, gradient_legend, svg_histogram, swatch_legend, table
from .images import heatmap, png_bytes, write_exr, write_png
from .outdir import MARKER, check_output_folder, is_report_folder, report_folder

__all__ = ["MARKER", "Page", "Section", "build_report", "check_output_folder", "esc", "fmt", "gradient_legend",
           "heatmap", "is_report_folder", "png_bytes", "report_folder",
           "svg_histogram", "swatch_legend", "table", "write_exr", "write_png"]
