"""One look for every tsnr figure: sizes, fonts, colours, and a pyplot-free Figure factory.

Figures are built with :class:`matplotlib.figure.Figure` directly (no pyplot), so that
rendering many of them in one process keeps no global state and needs no GUI backend.
Tick labels are created lazily at draw time from the rcParams then active, so both
building and saving a figure happen inside :func:`styled`.
"""

from __future__ import annotations

import contextvars
import functools
from contextlib import contextmanager

import numpy as np

#: Width of a full-page figure [in]; heights are chosen per figure.
WIDTH_IN = 10.0

#: DPI of the PNG images embedded in the HTML document.
PNG_DPI = 110

RC = {
    "font.size": 10.0,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "legend.framealpha": 0.85,
    "figure.titlesize": 12.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.3,
    "axes.formatter.limits": (-3, 4),
    "axes.formatter.use_mathtext": False,  # mathtext parsing dominated the rendering time
    "pdf.fonttype": 42,
    "svg.fonttype": "none",
    "savefig.bbox": None,  # constrained layout already fits everything; "tight" costs a second draw
}

#: Okabe-Ito palette (colour-blind safe) for runs in a comparison.
RUN_COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442"]
#: Colours of spacecraft S1..SM (matplotlib's tab10).
AGENT_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
#: Colours of the x, y, z components.
AXIS_COLOURS = ["#1b9e77", "#d95f02", "#7570b3"]
AXIS_NAMES = ("x", "y", "z")
#: Colour of constraint bounds and violations.
BOUND_COLOUR = "#c0392b"
SAFE_BAND_COLOUR = "#2ecc71"
WINDOW_COLOUR = "#999999"


def run_colour(i: int) -> str:
    """Colour of the i-th run (0-based) of a comparison."""
    return RUN_COLOURS[i % len(RUN_COLOURS)]


def agent_colour(i: int) -> str:
    """Colour of the i-th spacecraft (0-based)."""
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


@contextmanager
def styled():
    """Context in which tsnr figures are built and saved (rcParams of :data:`RC`)."""
    import matplotlib as mpl

    with mpl.rc_context(RC):
        yield


def with_style(fn):
    """Decorator: run a figure builder inside :func:`styled`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with styled():
            return fn(*args, **kwargs)

    return wrapper


_TARGET: contextvars.ContextVar = contextvars.ContextVar("tsnr_figure_target", default=None)


def new_figure(height_in: float, width_in: float = WIDTH_IN):
    """A constrained-layout :class:`~matplotlib.figure.Figure` of the given size [in].

    Inside :func:`drawing_into` the figure is whatever the factory given there returns
    (the PDF document draws figures into a sub-figure of a page that also holds the
    header and the caption).
    """
    factory = _TARGET.get()
    if factory is not None:
        return factory(height_in, width_in)
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), layout="constrained")


@contextmanager
def drawing_into(factory):
    """Make :func:`new_figure` return ``factory(height_in, width_in)`` within the block."""
    token = _TARGET.set(factory)
    try:
        yield
    finally:
        _TARGET.reset(token)


def width_in(fig) -> float:
    """Width of a Figure or SubFigure [in]."""
    return float(fig.bbox.width / fig.dpi)


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _log_formatter_class():
    from matplotlib.ticker import LogFormatter

    class UnicodeLogFormatter(LogFormatter):
        """Log tick labels as 10⁻³ or 2×10⁻³ in plain Unicode (no mathtext: much faster)."""

        def __call__(self, x, pos=None):
            # LogFormatter labels |x|: put the sign back for the negative side of symlog
            s = super().__call__(x, pos)
            return "−" + s if x < 0 and s not in ("", "0") else s

        def _num_to_string(self, x, vmin, vmax):
            if x <= 0:
                return f"{x:g}"
            exp = int(np.floor(np.log10(x) + 1e-9))
            mant = x / 10.0**exp
            power = f"10{str(exp).translate(_SUPERSCRIPT)}"
            return power if abs(mant - 1.0) < 1e-6 else f"{mant:.2g}×{power}"

    return UnicodeLogFormatter


def set_log(ax, axis: str = "y", symlog_threshold: float | None = None) -> None:
    """Log (or symmetric-log) scale with Unicode tick labels on ``axis`` of ``ax``."""
    cls = _log_formatter_class()
    target = ax.yaxis if axis == "y" else ax.xaxis
    setter = ax.set_yscale if axis == "y" else ax.set_xscale
    if symlog_threshold is None:
        setter("log")
    else:
        setter("symlog", linthresh=symlog_threshold)
    target.set_major_formatter(cls(labelOnlyBase=False, linthresh=symlog_threshold))
    target.set_minor_formatter(cls(labelOnlyBase=False, linthresh=symlog_threshold))


def positive(values: np.ndarray) -> np.ndarray:
    """Copy of ``values`` with non-positive entries replaced by nan, for log axes."""
    out = np.array(values, dtype=float, copy=True)
    out[~(out > 0)] = np.nan
    return out


def grid_shape(n: int, max_cols: int = 2) -> tuple[int, int]:
    """Rows and columns of a grid of ``n`` panels at most ``max_cols`` wide."""
    cols = max(1, min(max_cols, n))
    return int(np.ceil(n / cols)), cols
