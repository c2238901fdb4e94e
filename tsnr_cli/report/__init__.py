"""Reports of stored runs: figures, tables, HTML and PDF documents, net animations.

Everything here reads result files written by ``tsnr run``; nothing simulates.

* :func:`render_report` writes a self-contained HTML document (and optionally a PDF) of
  one run or a comparison of several;
* :func:`animate` writes a GIF (or MP4) of the tethered net of a net-plant run;
* :mod:`tsnr_cli.report.figures` holds the figure functions (Result(s) -> Figure).
"""

from tsnr_cli.report.animation import animate
from tsnr_cli.report.document import FIGURES, render_report
from tsnr_cli.report.runs import ReportError, run_labels

__all__ = ["FIGURES", "ReportError", "animate", "render_report", "run_labels"]
