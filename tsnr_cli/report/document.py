"""Report documents of stored runs: one self-contained HTML file and, optionally, a PDF.

:func:`render_report` reads result files only (it never simulates), builds the figures of
:data:`FIGURES` that the runs have data for, and the tables of
:mod:`tsnr_cli.report.tables`; the HTML embeds every image as base64 PNG, the PDF holds
the same figures as vector pages, drawn by matplotlib's own PDF backend.
"""

from __future__ import annotations

import base64
import datetime as _dt
import io
import textwrap
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from tsnr_cli.analysis.metrics import check_window
from tsnr_cli.errors import ResultFileError
from tsnr_cli.report import figures as F
from tsnr_cli.report.runs import (
    ReportError, difference_rows, provenance, resolve_baseline, run_labels,
)
from tsnr_cli.report.style import PNG_DPI, drawing_into, run_colour, styled
from tsnr_cli.report.tables import Table, claims_tables, differences_table, metric_tables
from tsnr_cli.io.results import Result, load_result


def generated_now() -> str:
    """When a document is generated, as its first line says: UTC, to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


Built = list[tuple[str, str, object]]  # (key suffix, title suffix, Figure)


@dataclass(frozen=True)
class FigureSpec:
    """A figure a report may hold.

    Attributes
    ----------
    key : str
        Anchor and identifier (``fig-<key>`` in the HTML).
    title : str
        Short title.
    paper : str
        The paper figure it corresponds to ("fig 5", or "none").
    caption : str
        What is plotted (units are on the axes).
    build : callable
        ``build(results, labels, window) -> [(key_suffix, title_suffix, Figure), ...]``.
    skip : callable
        ``skip(results) -> reason or None``: why the runs cannot give this figure.
    """

    key: str
    title: str
    paper: str
    caption: str
    build: Callable[[list[Result], list[str], float], Built]
    skip: Callable[[list[Result]], str | None]


#: why a report of runs that stored no control step draws no figure
NO_STEPS = "no control step stored (the run stopped before its first step): nothing to draw"


def _one(fn):
    return lambda rs, labs, window: [("", "", fn(rs, labs))]


def _one_w(fn):
    return lambda rs, labs, window: [("", "", fn(rs, labs, window=window))]


def _has_net(res: Result) -> bool:
    return "net/node_position" in res and "net/elements" in res


def _build_net(rs, labs, window) -> Built:
    out = []
    for k, (res, lab) in enumerate(zip(rs, labs)):
        if _has_net(res):
            suffix = f"-{k + 1}" if len(rs) > 1 else ""
            out.append((suffix, f": {lab}" if len(rs) > 1 else "", F.net_snapshots(res)))
    return out


def _missing(rs: list[Result], ok: Callable[[Result], bool], what: str) -> str | None:
    if not any(ok(r) for r in rs):
        return f"no run has {what}"
    return None


FIGURES: list[FigureSpec] = [
    FigureSpec("trajectories", "3D formation trajectories", "figs 3, 14",
               "Paths of the spacecraft (solid, ○ start, □ end), their references τ_i (dotted), the reference of the "
               "geometric centre r(t) (black dashed) and the neighbour links at the start, middle and end.",
               _one(F.trajectories_3d), lambda rs: None),
    FigureSpec("net-snapshots", "Tethered net snapshots", "fig 4",
               "Net mesh (lumped-mass nodes and elements), towing cables and spacecraft at evenly spaced stored times.",
               _build_net, lambda rs: _missing(rs, _has_net, "net node data (plant = net with net/node_position)")),
    FigureSpec("centre-error", "Tracking error of the geometric centre", "fig 5 (fig 9 for delays)",
               "e_c = (1/M) Σ_i (τ_i − p_i) per axis and its norm on a log scale; grey band: the steady-state window "
               "of the tables.", _one_w(F.centre_error_figure), lambda rs: None),
    FigureSpec("formation-error", "Relative formation errors of neighbour pairs", "fig 6",
               "(p_i − p_j) − (d_i − d_j) for every neighbour pair: components and norm (one run) or norm per run.",
               _one_w(F.formation_error_figure), lambda rs: None if rs[0].pairs else "the runs have no neighbour pairs"),
    FigureSpec("estimation-error", "Observer estimation errors per spacecraft", "figs 7, 11",
               "Norms of the position and velocity parts of x_e = x − x_o (log scale).",
               _one(F.estimation_error_figure),
               lambda rs: _missing(rs, lambda r: "observer/x_e" in r or "observer/x_o" in r, "observer datasets")),
    FigureSpec("tracking-error", "Per-spacecraft tracking errors", "figs 8, 9, 12, 13",
               "‖τ_i − p_i‖ of every spacecraft (log scale), runs overlaid.",
               _one_w(F.tracking_error_figure), lambda rs: None),
    FigureSpec("gamma-sensitivity", "Observer sensitivity to A_ψ = γ I", "fig 10",
               "Position estimation error ‖x_e,p‖ for each γ (colour from dark to light with increasing γ).",
               _one(F.gamma_sensitivity_figure),
               lambda rs: None if len(rs) > 1 and F.differ_in_gamma(rs) else "needs several runs that differ in observer.a_psi"),
    FigureSpec("disturbance-estimate", "Disturbance and its observer estimate", "none (SPEC 5)",
               "Applied disturbance f_i(k−1) (including the net's force for the net plant) and the estimate "
               "pinv(B)(−ζ_i(k)) per axis; ζ(k) is computed from x_e(k), which holds f up to step k−1.",
               lambda rs, labs, w: [("", "", F.disturbance_estimate_figure(rs[0]))],
               lambda rs: ("shown in single-run reports" if len(rs) > 1 else
                           _missing(rs, lambda r: all(k in r for k in ("observer/zeta", "disturbance", "model/B")),
                                    "observer/zeta, disturbance and model/B"))),
    FigureSpec("safety", "Neighbour distances and the safety band", "none (sec. 4.2.1 claims the bounds hold)",
               "Every neighbour distance against time; green band: [R_min, R_max] from safety.r_min_m / r_max_m; "
               "red overlay: samples outside the band; star: the closest approach.",
               _one(F.safety_figure), lambda rs: None if rs[0].pairs else "the runs have no neighbour pairs"),
    FigureSpec("inputs", "Control inputs and the input bound", "none (input constraint of sec. 4.1)",
               "Applied inputs u_i per axis against ±u_max (controller.u_max_mps2).",
               _one(F.inputs_figure), lambda rs: None),
    FigureSpec("lyapunov", "Lyapunov function and contraction value", "none (Theorem 1)",
               "V_i = ½ χ'Q_χ χ + ½ e'Q_e e (log scale) and the contraction value f_l of the applied input "
               "(symmetric log; the constraint is f_l ≤ 0). Runs of the auxiliary variant store no f_l.",
               _one(F.lyapunov_figure), lambda rs: _missing(rs, lambda r: "lyapunov" in r, "a lyapunov dataset")),
    FigureSpec("solver", "Solver time and fallbacks", "none",
               "Histogram of the solver wall time per agent and step; markers: steps on which an agent applied the "
               "relaxed solution or fell back to the auxiliary input.",
               _one(F.solver_figure), lambda rs: _missing(rs, lambda r: "solver/wall_time_s" in r, "solver datasets")),
    FigureSpec("net-tension", "Towing cable tensions and net energy", "none (net model of table 1)",
               "Solid: the force each towing cable transmits to its spacecraft, mean over each control step "
               "(every snap of a cable shows, spread over its step; a slack cable still transmits the few mN that "
               "accelerate the share of its own mass the spacecraft carries); dashed: the cable's tension at the "
               "step end (a sample, which misses snaps shorter than a step); below, the kinetic and elastic energy "
               "of the net.",
               _one(F.net_tension_figure),
               lambda rs: _missing(rs, lambda r: "net/cable_tension" in r, "net data (net/cable_tension)")),
]


@dataclass
class RenderedFigure:
    """A figure of the document: its number, text and the embedded PNG."""

    number: int
    key: str
    title: str
    paper: str
    caption: str
    png_base64: str
    width_px: int
    height_px: int


def _encode_png(rgba: np.ndarray) -> tuple[str, int, int]:
    """Base64 PNG of an RGBA raster: RGB quantised to a 256-colour palette.

    Line plots on a white ground hold a few thousand distinct colours (antialiasing);
    a 256-colour adaptive palette looks the same and makes the PNG 3-4 times smaller
    and quicker to encode, and so the HTML document too.
    """
    from PIL import Image

    img = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
    img = img.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    img.save(buf, format="png", compress_level=6)
    h, w = rgba.shape[:2]
    return base64.b64encode(buf.getvalue()).decode("ascii"), w, h


def _raster(fig, body=None, dpi: float = PNG_DPI) -> np.ndarray:
    """Draw ``fig`` once with Agg at ``dpi`` and return its RGBA pixels (rows top first).

    The layout engine (constrained layout) runs in this draw; afterwards it is switched
    off so that saving the same figure again (the PDF page) reuses the positions instead
    of laying everything out again. ``body``: a sub-figure of ``fig``; only its pixels
    are returned.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    old_dpi = fig.dpi
    with styled():
        fig.set_dpi(dpi)
        try:
            canvas.draw()
            pixels = np.asarray(canvas.buffer_rgba())
            if body is not None:
                x0, y0, x1, y1 = body.bbox.extents
                height = pixels.shape[0]
                top, bottom = int(round(height - y1)), int(round(height - y0))
                pixels = pixels[max(0, top):min(height, bottom), max(0, int(round(x0))):int(round(x1))]
            pixels = pixels.copy()
        finally:
            fig.set_dpi(old_dpi)
    fig.set_layout_engine(None)  # laid out: later saves keep these positions
    return pixels


def _png(fig, body=None) -> tuple[str, int, int]:
    """Base64 PNG of a figure (or of its sub-figure ``body``) at :data:`PNG_DPI`: one draw."""
    return _encode_png(_raster(fig, body))


# --------------------------------------------------------------------------- PDF pages


class _Pdf:
    """A PdfPages file whose pages carry a footer with the page number."""

    A4_LANDSCAPE = (11.69, 8.27)

    def __init__(self, path: Path, title: str):
        from matplotlib.backends.backend_pdf import PdfPages

        self.path = path
        self.title = title
        self.pages = 0
        self._pdf = PdfPages(path, metadata={"Title": title, "Creator": "tsnr report"})

    def save(self, fig) -> None:
        """Add the page-number footer and write the page."""
        self.pages += 1
        fig.text(0.99, 0.008, f"page {self.pages}", ha="right", va="bottom", fontsize=8, color="0.35", in_layout=False)
        fig.text(0.01, 0.008, textwrap.shorten(self.title, 150, placeholder=" …"), ha="left", va="bottom", fontsize=8,
                 color="0.35", in_layout=False)
        with styled():
            self._pdf.savefig(fig)

    def close(self) -> None:
        # the fonts are embedded on close with the pdf.fonttype then active: it must match
        # the one the pages were drawn with, or viewers find broken glyph tables
        with styled():
            self._pdf.close()

    # pages ----------------------------------------------------------------
    def title_page(self, title: str, runs: list[tuple[str, Result]], generated: str, figures: list[str]) -> None:
        from matplotlib.figure import Figure

        with styled():
            fig = Figure(figsize=self.A4_LANDSCAPE)
            drop = _page_title(fig, title)
            fig.text(0.06, 0.79 - drop, f"tsnr report generated {generated} from {len(runs)} stored run(s); "
                                        "nothing was simulated to produce it.", fontsize=11, va="top")
            y = top = 0.71 - drop
            fig.text(0.06, y, "Runs", fontsize=13, weight="bold", va="top")
            y -= 0.045
            for k, (lab, res) in enumerate(runs[:18]):
                status = res.attrs.get("status", "unknown")
                fig.text(0.06, y, "■", color=run_colour(k), fontsize=12, va="top")
                fig.text(0.085, y, f"{lab}", fontsize=10.5, va="top", weight="bold")
                fig.text(0.085, y - 0.026, f"{Path(res.path).name}  ·  {status}  ·  {res.n_steps} steps  ·  "
                                           f"commit {str(res.attrs.get('git_commit') or '-')[:12]}", fontsize=9, va="top",
                         color="0.3")
                y -= 0.062
            if len(runs) > 18:
                fig.text(0.085, y, f"… and {len(runs) - 18} more (see the provenance pages)", fontsize=9.5, va="top")
            fig.text(0.60, top, "Contents", fontsize=13, weight="bold", va="top")
            items = ["Metric tables", *figures, "Provenance of each run"]
            for n, item in enumerate(items[:28]):
                fig.text(0.60, top - 0.045 - 0.022 * n, item, fontsize=9.5, va="top")
            self.save(fig)

    def summary_page(self, title: str, intro: str, items: list[tuple[str, str]]) -> None:
        """A first page of a title, one line about the document and ``(term, value)`` rows."""
        from matplotlib.figure import Figure

        with styled():
            fig = Figure(figsize=self.A4_LANDSCAPE)
            drop = _page_title(fig, title)
            fig.text(0.06, 0.79 - drop, "\n".join(textwrap.wrap(intro, 130)), fontsize=11, va="top")
            y = 0.69 - drop
            for term, value in items:
                lines = textwrap.wrap(value, 90) or ["-"]
                fig.text(0.06, y, term, fontsize=10, va="top", color="0.35")
                fig.text(0.36, y, "\n".join(lines), fontsize=10, va="top")
                y -= 0.034 * len(lines) + 0.012
            self.save(fig)

    def table_groups(self, tables: list[Table]) -> list[list[Table]]:
        """The tables of each tables page (known before anything is drawn)."""
        budget = 0.86  # page height fraction available for tables
        pages: list[list[Table]] = [[]]
        used = 0.0
        for t in tables:
            need = self._table_height(t)
            if pages[-1] and used + need > budget:
                pages.append([])
                used = 0.0
            pages[-1].append(t)
            used += need
        return pages

    def tables_pages(self, tables: list[Table]) -> None:
        from matplotlib.figure import Figure

        for group in self.table_groups(tables):
            with styled():
                fig = Figure(figsize=self.A4_LANDSCAPE)
                top = 0.95
                for t in group:
                    top = self._draw_table(fig, t, top)
                self.save(fig)

    @staticmethod
    def _wrap(text: str, width: int) -> str:
        return "\n".join(textwrap.wrap(text, width)) or text

    @classmethod
    def _wrap_header(cls, text: str, width: int) -> str:
        """:meth:`_wrap` for a column header: a dotted config path broken after its dots
        (``disturbance.`` / ``f1.`` / ``amplitude_mps2``; textwrap alone cut it wherever a line
        ended: ``disturbance.f`` / ``1.amplitude_m`` / ``ps2``), a part longer than a line cut."""
        if " " in text or "." not in text:
            return cls._wrap(text, width)
        lines = [""]
        for part in text.replace(".", ".\0").split("\0"):
            if lines[-1] and len(lines[-1]) + len(part) > width:
                lines.append("")
            lines[-1] += part
        return "\n".join(cls._wrap(line, width) for line in lines)

    LABEL_W = 0.24  # fraction of the table width taken by the run label column
    CHAR_IN = 0.07  # rough width of one 8.5 pt character [in]

    def _chars(self, t: Table) -> tuple[int, int]:
        """Characters per line of the label column and of a metric column."""
        width_in = 0.92 * self.A4_LANDSCAPE[0]
        col_in = width_in * (1.0 - self.LABEL_W) / max(1, len(t.columns))
        return int(width_in * self.LABEL_W / self.CHAR_IN) - 2, max(6, int(col_in / self.CHAR_IN) - 1)

    def _row_lines(self, t: Table) -> list[int]:
        label_chars, col_chars = self._chars(t)
        return [max([self._wrap(lab, label_chars).count("\n") + 1 + int(i == t.baseline)]
                    + [self._wrap(t.cell_text(i, j), col_chars).count("\n") + 1 for j in range(len(t.columns))])
                for i, lab in enumerate(t.row_labels)]

    def _header_lines(self, t: Table) -> int:
        col_chars = self._chars(t)[1]
        return max(self._wrap_header(h, col_chars).count("\n") + 1 for h in t.headers) if t.headers else 1

    def _table_height(self, t: Table) -> float:
        line = 0.024
        return 0.05 + line * (self._header_lines(t) + sum(self._row_lines(t))) + 0.022 * (len(t.notes) + 0.5)

    def _draw_table(self, fig, t: Table, top: float) -> float:
        line = 0.024
        fig.text(0.04, top, t.title, fontsize=12, weight="bold", va="top")
        top -= 0.04
        header_lines = self._header_lines(t)
        row_lines = self._row_lines(t)
        label_chars, col_chars = self._chars(t)
        height = line * (header_lines + sum(row_lines))
        ax = fig.add_axes((0.04, top - height, 0.92, height))
        ax.axis("off")
        cell_text = [[self._wrap(t.cell_text(i, j), col_chars) for j in range(len(t.columns))] for i in range(len(t.rows))]
        label_w = self.LABEL_W
        col_w = (1.0 - label_w) / max(1, len(t.columns))
        # the run label is an ordinary first column: matplotlib's rowLabels ignore the bbox
        rows = [[self._wrap(lab, label_chars)] + cells for lab, cells in zip(t.row_labels, cell_text)]
        table = ax.table(cellText=rows or None, colLabels=[t.label_header] + [self._wrap_header(h, col_chars) for h in t.headers],
                         loc="upper left", cellLoc="center", colWidths=[label_w] + [col_w] * len(t.columns),
                         bbox=(0.0, 0.0, 1.0, 1.0))
        table.auto_set_font_size(False)
        table.set_fontsize(8.5)
        total = header_lines + sum(row_lines)
        for (r, c), cell in table.get_celld().items():
            lines = header_lines if r == 0 else row_lines[r - 1]
            cell.set_height(lines / total)
            cell.set_edgecolor("0.75")
            if r == 0:
                cell.set_facecolor("#eef2f7")
                cell.get_text().set_weight("bold")
            elif c == 0:
                cell.set_facecolor("#f7f7f7")
                cell.get_text().set_horizontalalignment("left")
                cell.PAD = 0.02
                if t.baseline is not None and r - 1 == t.baseline:
                    cell.get_text().set_text(cell.get_text().get_text() + "\n(baseline)")
            elif t.rows[r - 1][c - 1].best:
                cell.set_facecolor("#dff3e4")
                cell.get_text().set_weight("bold")
                cell.get_text().set_text("★ " + cell.get_text().get_text())
        top -= height + 0.012
        for note in t.notes:
            fig.text(0.04, top, note, fontsize=8, va="top", color="0.3")
            top -= 0.022
        return top - 0.03

    HEAD_IN = 0.5  # header band of a figure page [in]

    def _caption_text(self, caption: str, paper: str, width: float) -> str:
        return "\n".join(textwrap.wrap(caption + f" Paper: {paper}.", max(60, int(width * 15))))

    def page_factory(self, caption: str, paper: str, pages: dict):
        """A :func:`~tsnr_cli.report.style.drawing_into` factory: figures drawn inside it
        become the body of a page with a header band and a caption band.

        ``pages`` maps ``id(body)`` to ``(page, header, footer_band)``.
        """
        from matplotlib.figure import Figure

        def factory(height: float, width: float):
            text = self._caption_text(caption, paper, width)
            foot = 0.45 + 0.17 * (text.count("\n") + 1)
            page = Figure(figsize=(width, height + self.HEAD_IN + foot), layout="constrained")
            top, body, bottom = page.subfigures(3, 1, height_ratios=[self.HEAD_IN, height, foot])
            bottom.text(0.01, 1.0 - 0.1 / foot, text, fontsize=9, va="top", color="0.15")
            pages[id(body)] = (page, top)
            return body

        return factory

    def figure_header(self, header, number: int, title: str) -> None:
        """Write the figure number and title into the header band of a page."""
        header.text(0.01, 0.5, f"Figure {number}. {title}", fontsize=12, weight="bold", va="center")

    def figure_page(self, page, header, number: int, title: str) -> None:
        """Write a page made by :meth:`page_factory` with its figure number and title."""
        self.figure_header(header, number, title)
        self.save(page)

    def provenance_pages(self, provs) -> None:
        from matplotlib.figure import Figure

        ROW = 0.023  # a row's height in page fractions (8.5 pt text, 1.6 line pitch)

        def rows(p):  # (name, wrapped lines) of one run's block
            return [(name, textwrap.wrap(str(value), 112) or ["-"]) for name, value in (
                ("file", p.path), ("run name", p.name), ("status", f"{p.status} ({p.steps} steps)"),
                ("started", p.started), ("wall time", "-" if p.wall_time_s is None else f"{p.wall_time_s:.2f} s"),
                ("seed", p.seed), ("git commit", p.git_commit),
                ("versions", ", ".join(f"{k_} {v}" for k_, v in p.versions.items())))]

        def height(p):  # the block's label, its rows and the gap after it, in page fractions
            return 0.035 + sum(ROW * len(lines) for _, lines in rows(p)) + 0.02

        # as many blocks a page as fit above the note at the foot (long paths wrap and take more)
        pages, used = [[]], 0.0
        for k, p in enumerate(provs):
            if pages[-1] and used + height(p) > 0.89 - 0.065:
                pages.append([])
                used = 0.0
            pages[-1].append(k)
            used += height(p)
        for page in pages:
            with styled():
                fig = Figure(figsize=self.A4_LANDSCAPE)
                fig.text(0.04, 0.95, "Provenance", fontsize=14, weight="bold", va="top")
                y = 0.89
                for k in page:
                    p = provs[k]
                    fig.text(0.04, y, "■", color=run_colour(k), fontsize=12, va="top")
                    fig.text(0.065, y, p.label, fontsize=11, weight="bold", va="top")
                    yy = y - 0.035
                    for name, lines in rows(p):
                        fig.text(0.065, yy, name, fontsize=8.5, va="top", color="0.35")
                        fig.text(0.17, yy, "\n".join(lines), fontsize=8.5, va="top", family="monospace")
                        yy -= ROW * len(lines)
                    y = yy - 0.02
                fig.text(0.04, 0.04, "The resolved config of each run is in the HTML report and in the file attribute "
                                     "config_resolved: `tsnr show FILE --config` prints it, to run again.",
                         fontsize=8.5, color="0.35")
                self.save(fig)


def _page_title(fig, title: str) -> float:
    """A first page's title at the top, wrapped to the page's width (at most three lines);
    returns how far the lines below it move down for the lines it added."""
    lines = textwrap.wrap(title, 56) or [""]
    if len(lines) > 3:
        lines = lines[:2] + [textwrap.shorten(" ".join(lines[2:]), 56, placeholder=" …")]
    fig.text(0.06, 0.86, "\n".join(lines), fontsize=22, weight="bold", va="top", linespacing=1.15)
    return 0.055 * (len(lines) - 1)


# --------------------------------------------------------------------------- drawing the figures


@dataclass
class _Job:
    """What drawing the figures of a document needs."""

    results: list[Result]
    labels: list[str]
    window: float
    title: str
    generated: str
    tables: list[Table]
    provs: list
    plan: list[FigureSpec]


def _build_unit(job: _Job, spec: FigureSpec, run: int | None) -> Built:
    if run is None:
        return spec.build(job.results, job.labels, job.window)
    lab = job.labels[run]
    several = len(job.results) > 1
    return [(f"-{run + 1}" if several else "", f": {lab}" if several else "", F.net_snapshots(job.results[run]))]


def _draw(job: _Job, pdf_doc, spec: FigureSpec, caption: str, run: int | None, number: int,
          head_pages: int) -> list[RenderedFigure] | ResultFileError:
    """Build the figure(s) of one unit, the HTML image and (with ``pdf_doc``) the PDF page."""
    pages: dict = {}
    target = drawing_into(pdf_doc.page_factory(caption, spec.paper, pages)) if pdf_doc is not None else nullcontext()
    try:
        with target:
            built = _build_unit(job, spec, run)
    except ResultFileError as exc:
        return exc
    out = []
    for suffix, title_suffix, fig in built:
        fig_title = spec.title + title_suffix
        if pdf_doc is not None:
            # each figure is built and laid out once: drawn into a PDF page (header,
            # body, caption), and the HTML image is the body of that page
            page, header = pages[id(fig)]
            pdf_doc.figure_header(header, number, fig_title)
            b64, w, h = _png(page, body=fig)
            pdf_doc.pages = head_pages + number - 1
            pdf_doc.save(page)
        else:
            b64, w, h = _png(fig)
        out.append(RenderedFigure(number, spec.key + suffix, fig_title, spec.paper, caption, b64, w, h))
        number += 1
    return out


def _render(job: _Job, pdf_path: Path | None):
    """Everything in this process, into one PDF; a failing build is skipped and said so."""
    pdf_doc = _Pdf(pdf_path, job.title) if pdf_path is not None else None
    rendered: list[RenderedFigure] = []
    skipped = []
    try:
        head_pages = 0
        if pdf_doc is not None:
            pdf_doc.title_page(job.title, list(zip(job.labels, job.results)), job.generated, [s.title for s in job.plan])
            pdf_doc.tables_pages(job.tables)
            head_pages = pdf_doc.pages
        for spec in job.plan:
            caption = spec.caption + _coverage_note(spec, job.results, job.labels)
            got = _draw(job, pdf_doc, spec, caption, None, len(rendered) + 1, head_pages)
            if isinstance(got, ResultFileError):
                skipped.append({"title": spec.title, "reason": str(got)})
                continue
            rendered.extend(got)
        if pdf_doc is not None:
            pdf_doc.pages = head_pages + len(rendered)
            pdf_doc.provenance_pages(job.provs)
    finally:
        if pdf_doc is not None:
            pdf_doc.close()
    return rendered, skipped, pdf_doc.pages if pdf_doc is not None else None


# --------------------------------------------------------------------------- entry point


def _load(paths: Sequence[Path | str | Result]) -> list[Result]:
    """The results of ``paths``, loaded here unless a caller loaded them already."""
    if not paths:
        raise ReportError("no result files given; pass one or more .h5 files written by `tsnr run`")
    seen = {}
    for p in paths:
        path = Path(p.path if isinstance(p, Result) else p)
        if path.resolve() in seen:  # a comparison of a run with itself, labelled twice alike
            raise ReportError(f"{path}: given twice (as {seen[path.resolve()]} too); give each result file once")
        seen[path.resolve()] = path
    return [p if isinstance(p, Result) else load_result(p) for p in paths]


def render_report(paths: Sequence[Path | str | Result], out_html: Path, pdf: bool = False, title: str | None = None,
                  baseline: str | None = None, window: float = 0.3,
                  figures: Sequence[str] | None = None, claims: Sequence | None = None) -> dict:
    """Write a report of stored runs: a self-contained HTML file and optionally a PDF.

    One run gives a single-run report; several give a comparison in which the runs are
    overlaid and tabulated side by side, labelled by what differs between their stored
    configs. Nothing is simulated.

    Parameters
    ----------
    paths : list of Path
        Result files written by ``tsnr run`` (or their loaded :class:`Result` objects).
    out_html : Path
        The HTML file to write (its folder is created).
    pdf : bool
        Also write ``out_html`` with the suffix ``.pdf``: a title page, the tables and
        the same figures as vector graphics, page-numbered.
    title : str, optional
        Document title; default from the run name(s).
    baseline : str, optional
        The run ratios refer to in a comparison: a label, run name, file name, stem or
        path; default the first run.
    window : float
        Steady-state window of the tables: the last ``window`` fraction of each run
        (0 < window <= 1).
    figures : sequence of str, optional
        Keys of :data:`FIGURES` to draw (default all); the others are listed under "Not
        shown", with a pointer to the full report.
    claims : sequence of Verdict, optional
        The paper's claims judged on these runs (:func:`tsnr_cli.analysis.claims.claims_of`),
        shown first (``tsnr reproduce``'s figure documents).

    Returns
    -------
    dict
        ``html`` (Path), ``pdf`` (Path or None), ``written`` (list of Path), ``runs``
        (list of dicts with ``path`` and ``label``), ``baseline`` (label or None),
        ``figures`` (list of dicts with ``number``, ``key``, ``title``, ``paper``),
        ``tables`` (list of dicts with ``key`` and ``title``) and ``skipped`` (list of
        dicts with ``title`` and ``reason``: figures not drawn: no data, or not asked for).

    Raises
    ------
    ResultFileError
        A file is missing or not a tsnr result.
    AnalysisError
        A bad ``window`` (:func:`~tsnr_cli.analysis.metrics.check_window`).
    ReportError
        No files, or a ``baseline`` that names none of the runs.
    """
    check_window(window)  # before any file is read
    results = _load(paths)
    labels = run_labels(results)
    comparison = len(results) > 1
    if baseline is not None and not comparison:  # it would be ignored: one run has no ratios
        raise ReportError(f"baseline {baseline!r}: a report of one run has no ratios to a baseline; give two or more "
                          f"runs (example: tsnr report a.h5 b.h5 --baseline a.h5)")
    base = resolve_baseline(baseline, results, labels) if comparison else None
    if title is None:
        title = (f"tsnr report: {labels[0]}" if not comparison
                 else f"tsnr comparison of {len(results)} runs")
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    generated = generated_now()

    tables = metric_tables(results, labels, window, base)
    if comparison:
        keys, rows = difference_rows(results)
        if keys:
            tables.insert(0, differences_table(keys, rows, labels))
    provs = [provenance(r, lab) for r, lab in zip(results, labels)]

    skipped = []
    plan = []
    if figures is not None:
        unknown = set(figures) - {spec.key for spec in FIGURES}
        if unknown:
            raise ReportError(f"unknown figure keys {sorted(unknown)}; known: {[spec.key for spec in FIGURES]}")
    for spec in FIGURES:
        if figures is not None and spec.key not in figures:
            skipped.append({"title": spec.title, "reason": "not part of this document; `tsnr report` of the same "
                                                            "files draws every figure"})
            continue
        reason = NO_STEPS if not any(r.n_steps for r in results) else spec.skip(results)
        if reason:
            skipped.append({"title": spec.title, "reason": reason})
        else:
            plan.append(spec)

    pdf_path = out_html.with_suffix(".pdf") if pdf else None
    claims = list(claims or [])
    job = _Job(results, labels, window, title, generated, claims_tables(claims) + tables, provs, plan)
    # drawn in this process, one figure after the other: sharing them among forked workers
    # saved 0.7 % of `tsnr reproduce --pdf` (benchmark of 2026-12-16), not worth its machinery
    rendered, more_skipped, n_pages = _render(job, pdf_path)
    skipped.extend(more_skipped)

    html = _html(title, generated, results, labels, base, window, tables, rendered, skipped, provs, claims)
    out_html.write_text(html, encoding="utf-8")
    written = [out_html] + ([pdf_path] if pdf_path is not None else [])
    return {
        "html": out_html,
        "pdf": pdf_path,
        "written": written,
        "runs": [{"path": Path(r.path), "label": lab} for r, lab in zip(results, labels)],
        "baseline": labels[base] if base is not None else None,
        "figures": [{"number": f.number, "key": f.key, "title": f.title, "paper": f.paper} for f in rendered],
        "tables": [{"key": t.key, "title": t.title} for t in tables],
        "skipped": skipped,
        "pages": n_pages,
    }


def _coverage_note(spec: FigureSpec, results: list[Result], labels: list[str]) -> str:
    """Say which runs a comparison figure leaves out for lack of data."""
    if len(results) < 2:
        return ""
    checks = {
        "net-snapshots": _has_net,
        "net-tension": lambda r: "net/cable_tension" in r,
        "solver": lambda r: "solver/wall_time_s" in r,
        "estimation-error": lambda r: "observer/x_e" in r or "observer/x_o" in r,
    }
    ok = checks.get(spec.key)
    notes = []
    if ok is not None:
        missing = [lab for r, lab in zip(results, labels) if not ok(r)]
        if missing:
            notes.append(f" Not in this figure (no data): {', '.join(missing)}.")
    if spec.key == "solver":
        aux = [lab for r, lab in zip(results, labels) if r.is_auxiliary]
        if aux and len(aux) < len(results):
            notes.append(f" No fallback row for the auxiliary variant (uhat by design): {', '.join(aux)}.")
    if spec.key == "safety":
        bands = {(r.config.safety.r_min_m, r.config.safety.r_max_m) for r in results}
        if len(bands) > 1:
            notes.append(f" The runs use different bands; the band shaded is that of '{labels[0]}'.")
    return "".join(notes)


def _html(title, generated, results, labels, base, window, tables, rendered, skipped, provs, claims) -> str:
    from jinja2 import Environment, PackageLoader, select_autoescape

    from tsnr_cli.about import __version__

    env = Environment(loader=PackageLoader("tsnr_cli", "report/templates"), autoescape=select_autoescape(["html", "j2"]),
                      trim_blocks=True, lstrip_blocks=True)
    template = env.get_template("report.html.j2")
    runs = [{"label": lab, "file": Path(r.path).name, "path": str(r.path), "colour": run_colour(k),
             "status": str(r.attrs.get("status", "unknown")), "complete": r.complete, "steps": r.n_steps,
             "duration": float(np.asarray(r["time"])[-1]) if np.asarray(r["time"]).size else 0.0}
            for k, (r, lab) in enumerate(zip(results, labels))]
    return template.render(
        title=title, generated=generated, version=__version__, runs=runs, comparison=len(results) > 1,
        baseline=labels[base] if base is not None else None, window=window, tables=tables,
        figures=rendered, skipped=skipped, provs=provs, claims=claims,
    )
