"""The document of `tsnr audit`: per claim its verdict at the base point, what it rests on or
what it would take, a small plot per scan (verdict band, flip points, the claim's threshold),
a heatmap per map (verdict colour, metric value, base point marked, each cell linked to its
result files). Draws only what :func:`tsnr_cli.experiments.audit.run_audit` computed and the
claims' thresholds as the audit document stored them (:func:`tsnr_cli.experiments.audit.stored_threshold`)."""

from __future__ import annotations

import math
import os
from pathlib import Path

HOLDS, FAILS, NONE = "#2e8b57", "#c0392b", "#bbbbbb"


def _is_log(values) -> bool:
    from tsnr_cli.experiments.audit import is_geometric

    return is_geometric(values)


#: the size of a scan plot [in]: near the width of its column in the HTML (three to a row at
#: PNG_DPI), so its text shows at the size the style gives it; the PDF draws it into a slot
SCAN_SIZE_IN = (2.6, 3.4)
THRESHOLD_COLOUR = "#6c3483"

#: how to read the plots, under the scans and maps of every claim in the HTML and the PDF
SCAN_LEGEND = ("Green: holds, red: fails (open: fragile); shaded where it holds; dashed: flip points (bisected); "
               "dotted: the claim's threshold on {metric}, where one decides it; blue: the base value")
MAP_LEGEND = "Green: holds, red: fails; the value is {metric}; framed: the base point"


def scan_figure(scan: dict, base, metric_name: str, threshold: tuple[str, float] | None = None,
                count: bool = False):
    """The claim's metric against one axis: points coloured by verdict, the axis shaded where
    the claim holds, dashed lines at the flip points, the base point's value marked, and the
    claim's ``threshold`` (comparison, value) as a labelled horizontal line; ``count``: the
    metric counts (violating samples), so its axis has whole-number ticks from 0."""
    import textwrap

    from matplotlib.ticker import ScalarFormatter

    from tsnr_cli.experiments.audit import is_numeric
    from tsnr_cli.report.style import new_figure

    fig = new_figure(*SCAN_SIZE_IN)
    ax = fig.subplots()
    values = scan["values"]
    numeric = is_numeric(values)
    xs = values if numeric else list(range(len(values)))
    ys = [m["value"] if m["value"] is not None else math.nan for m in scan["metric"]]
    for x, y, ok, fr in zip(xs, ys, scan["holds"], scan["fragile"]):
        ax.plot([x], [y], "o", color=HOLDS if ok else FAILS, mfc="white" if fr else None, ms=6)
    ax.plot(xs, ys, "-", color="#888888", lw=0.8, zorder=0)
    # the verdict band: shaded where the claim holds, to the flip points (or halfway) between values
    log = numeric and _is_log(values)

    def edge(i, j):
        if not numeric:
            return (xs[i] + xs[j]) / 2
        for f in scan["flips"]:
            if f["at"] is not None and sorted(f["between"]) == sorted([xs[i], xs[j]]):
                return f["at"]
        return math.sqrt(xs[i] * xs[j]) if log else (xs[i] + xs[j]) / 2

    for i, ok in enumerate(scan["holds"]):
        if ok:
            left = edge(i - 1, i) if i else xs[i] - (0 if numeric else 0.5)
            right = edge(i, i + 1) if i + 1 < len(xs) else xs[i] + (0 if numeric else 0.5)
            ax.axvspan(left, right, color=HOLDS, alpha=0.12, lw=0)
    for f in scan["flips"]:
        if f["at"] is not None:
            ax.axvline(f["at"], color="#444444", ls="--", lw=0.9)
    if threshold is not None:
        op, bound = threshold
        # axhline widens the view to the bound: the points are seen against what decides them
        ax.axhline(bound, color=THRESHOLD_COLOUR, ls=":", lw=1.4)
        words = {"<": "holds below", "<=": "holds at or below", "=": "holds at"}[op]
        ax.annotate(f"{words} {bound:g}", (1, bound), xycoords=ax.get_yaxis_transform(), xytext=(-3, 3),
                    textcoords="offset points", ha="right", va="bottom", color=THRESHOLD_COLOUR, fontsize=8.5)
    if numeric:
        ax.axvline(base, color="#0b5cad", lw=1.2, alpha=0.6)
        if _is_log(values):
            from matplotlib.ticker import NullFormatter

            ax.set_xscale("log")
            # ticks at the scanned values: matplotlib's minor labels overlapped on short spans
            ax.set_xticks(values, [f"{v:g}" for v in values])
            ax.xaxis.set_minor_formatter(NullFormatter())
        elif all(isinstance(v, int) for v in values):  # steps, horizons: no ticks between whole numbers
            ax.set_xticks(values, [str(v) for v in values])
        else:
            ax.xaxis.set_major_formatter(ScalarFormatter(useOffset=False))
    else:
        ax.set_xticks(xs, [str(v) for v in values])
    # ticks of the values themselves: an offset (1e-4+1.473 over ticks 2.5 ... 4.0) was unreadable
    ax.yaxis.set_major_formatter(ScalarFormatter(useOffset=False))
    if count:
        from matplotlib.ticker import MaxNLocator

        # a count of 0 everywhere was drawn on an axis from -0.04 to 0.04
        top = max([y for y in ys if math.isfinite(y)] + [threshold[1] if threshold else 0.0, 1.0])
        ax.set_ylim(-0.05 * top, 1.08 * top)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(scan["axis"])
    ax.set_ylabel(textwrap.fill(metric_name, 30), fontsize=9)
    return fig


def value_text(v, threshold: tuple[str, float] | None = None) -> str:
    """A metric value in 4 significant digits, or as many more as show which side of the
    claim's ``threshold`` it is on (0.99999994 against '< 1' read '1' in a cell that holds)."""
    from tsnr_cli.analysis.claims import decisive

    if not isinstance(v, float):
        return str(v)
    return decisive(v, None if threshold is None else threshold[1], 4, "g")


def map_figure(m: dict, base_point: dict, metric_name: str, threshold: tuple[str, float] | None = None):
    """A map as a heatmap for the PDF: verdict colour, metric value in each cell, base framed."""
    import numpy as np
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Rectangle

    from tsnr_cli.report.style import new_figure

    (a, b), (va, vb) = m["axes"], m["values"]
    fig = new_figure(3.2, 5.0)
    ax = fig.subplots()
    grid = np.array([[np.nan if h is None else float(h) for h in row] for row in m["holds"]])
    ax.imshow(grid, cmap=ListedColormap([FAILS, HOLDS]), vmin=0, vmax=1, aspect="auto", alpha=0.75)
    for i in range(len(va)):
        for j in range(len(vb)):
            cell = m["metric"][i][j]
            if cell is not None and cell["value"] is not None:
                ax.text(j, i, value_text(cell["value"], threshold), ha="center", va="center", fontsize=9)
            if va[i] == base_point[a] and vb[j] == base_point[b]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=2.2, ec="#0b5cad"))
    ax.set_xticks(range(len(vb)), [f"{v:g}" if isinstance(v, float) else str(v) for v in vb])
    ax.set_yticks(range(len(va)), [f"{v:g}" if isinstance(v, float) else str(v) for v in va])
    ax.set_xlabel(b)
    ax.set_ylabel(a)
    ax.set_title(metric_name, fontsize=10)
    return fig


def computed_text(doc: dict) -> str:
    """How many of the audit's distinct runs it computed itself, the others being reused."""
    if doc["computed"] == doc["runs"]:
        return "all computed by this audit"
    return f"{doc['computed']} computed by this audit, the others reused" if doc["computed"] else "all reused"


def _link(path: str, html: Path) -> str:
    return os.path.relpath(Path(path).resolve(), Path(html).resolve().parent)


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def write_audit_document(doc: dict, html: Path, pdf: bool = False) -> list[Path]:
    """Write the audit's HTML (and PDF next to it); return the files written."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    from tsnr_cli.about import __version__
    from tsnr_cli.experiments.audit import COUNTS, METRIC_NAMES, SUMMARY_TOP, more_text, stored_threshold, verdict_words
    from tsnr_cli.report.document import _png, generated_now
    from tsnr_cli.report.style import styled

    html = Path(html)
    html.parent.mkdir(parents=True, exist_ok=True)
    claims = []
    with styled():
        for c in doc["claims"]:
            name = METRIC_NAMES[c["id"]]
            scans = []
            for s in c["scans"]:
                entry = {"s": s, "png": None, "cells": []}
                if not s["skipped"] and s["values"]:
                    entry["png"], entry["w"], entry["h"] = _png(scan_figure(s, doc["base_point"][s["axis"]], name,
                                                                            stored_threshold(c), c["id"] in COUNTS))
                    entry["cells"] = [{"value": _short(v), "holds": h, "fragile": f, "metric": m,
                                       "links": [_link(p, html) for p in files],
                                       "base": v == doc["base_point"][s["axis"]]}
                                      for v, h, f, m, files in zip(s["values"], s["holds"], s["fragile"], s["metric"],
                                                                   s["files"])]
                scans.append(entry)
            maps = []
            for m in c["maps"]:
                entry = {"m": m, "rows": []}
                if not m["skipped"]:
                    (a, b), (va, vb) = m["axes"], m["values"]
                    entry["cols"] = [_short(v) for v in vb]
                    for i, x in enumerate(va):
                        entry["rows"].append({"value": _short(x), "cells": [
                            {"holds": m["holds"][i][j], "metric": m["metric"][i][j],
                             "text": value_text((m["metric"][i][j] or {}).get("value"), stored_threshold(c)),
                             "links": [_link(p, html) for p in m["files"][i][j]],
                             "base": x == doc["base_point"][a] and y == doc["base_point"][b]}
                            for j, y in enumerate(vb)]})
                maps.append(entry)
            claims.append({"c": c, "metric_name": name, "scans": scans, "maps": maps,
                           "base_links": [_link(p, html) for p in c["at_paper"].get("files", [])]})
    env = Environment(loader=PackageLoader("tsnr_cli.report", "templates"), autoescape=select_autoescape())
    text = env.get_template("audit.html.j2").render(
        title="tsnr audit: what each verdict rests on", version=__version__, doc=doc, claims=claims, short=_short,
        generated=generated_now(), verdict_words=verdict_words, more_text=more_text, top=SUMMARY_TOP,
        scan_legend=SCAN_LEGEND, map_legend=MAP_LEGEND, computed=computed_text(doc))
    html.write_text(text)
    written = [html]
    if pdf:
        written.append(_write_pdf(doc, html.with_suffix(".pdf")))
    return written


#: scan plots and heatmaps per PDF page (2 rows of 3)
PANELS_PER_PAGE = (2, 3)


def _write_pdf(doc: dict, path: Path) -> Path:
    """A first page (what was audited, how to read the plots), the verdicts as a table, then
    per claim its scan plots and heatmaps, six to a page under the claim's title, with how to
    read them beneath."""
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    from tsnr_cli.about import __version__
    from tsnr_cli.experiments.audit import COUNTS, METRIC_NAMES, outlook, set_text, stored_threshold, verdict_words
    from tsnr_cli.report.document import _Pdf, generated_now
    from tsnr_cli.report.style import drawing_into, styled
    from tsnr_cli.report.tables import Cell, Column, Table, numbers_text

    title = "tsnr audit" + (" (quick)" if doc["quick"] else "")
    pdf = _Pdf(path, title)
    mode = "quick mode: 20-s runs" if doc["quick"] else "the figure configs' runs"
    pdf.summary_page(f"{title}: what each verdict rests on", (
        f"Generated {generated_now()} by tsnr {__version__} from {doc['audit_file']} ({mode}): {doc['runs']} distinct "
        f"runs ({computed_text(doc)}), wall time {doc['wall_time_s']:.0f} s. "
        f"Code {doc['code']['git_commit'] or 'outside git'}. Each claim is judged on its own figure config's runs, "
        "as tsnr reproduce judges it, with one axis value (a scan) or two (a map) changed."), [
        *([("every run with set", set_text(doc))] if doc.get("set") else []),
        ("base point", ", ".join(f"{k} = {_short(v)}" for k, v in doc["base_point"].items())),
        ("scan plots", SCAN_LEGEND.format(metric="the claim's metric") + "."),
        ("heatmaps", MAP_LEGEND.format(metric="the claim's metric") + "."),
        ("more", f"{Path(path).with_suffix('.html').name} next to this file: every entry, the result files of each "
                 "point, the Morris screening when asked for")])
    columns = [Column("verdict", "at the base point"), Column("outlook", "rests on (nearest flip) / would hold with")]
    tables = []
    for first in range(0, len(doc["claims"]), 5):  # five claims a table: their texts wrap over several lines
        part = doc["claims"][first:first + 5]
        tables.append(Table(f"audit-{first}", f"The verdicts (claim{'s' if len(part) > 1 else ''} "
                            f"{numbers_text([c['id'] for c in part])})", columns,
                            [f"{c['id']}. {c['text']}" for c in part],
                            [[Cell(verdict_words(c["at_paper"])), Cell(": ".join(outlook(c)))] for c in part],
                            label_header="claim (paper)"))
    pdf.tables_pages(tables)
    rows, cols = PANELS_PER_PAGE
    for c in doc["claims"]:
        name = METRIC_NAMES[c["id"]]
        panels = [(scan_figure, (s, doc["base_point"][s["axis"]], name, stored_threshold(c), c["id"] in COUNTS))
                  for s in c["scans"] if not s["skipped"] and s["values"]]
        panels += [(map_figure, (m, doc["base_point"], name, stored_threshold(c))) for m in c["maps"] if not m["skipped"]]
        for start in range(0, len(panels), rows * cols):
            on_page = panels[start:start + rows * cols]
            legend = [SCAN_LEGEND if draw is scan_figure else MAP_LEGEND for draw, _ in on_page]
            with styled():
                # the bottom 6 % is the legend's and the footer's (page number, title)
                page = Figure(figsize=pdf.A4_LANDSCAPE, layout=ConstrainedLayoutEngine(rect=(0, 0.06, 1, 0.94)))
                page.suptitle(f"Claim {c['id']}: {c['text']}", fontsize=11, weight="bold")
                page.text(0.5, 0.032, ". ".join(dict.fromkeys(legend)).format(metric=name) + ".", ha="center",
                          va="bottom", fontsize=8, color="0.25", wrap=True, in_layout=False)
                slots = iter(page.subfigures(rows, cols).flat)
                # each plot draws into the next slot of the page instead of a figure of its own
                with drawing_into(lambda height, width: next(slots)):
                    for draw, args in on_page:
                        draw(*args)
            pdf.save(page)
    pdf.close()
    return path
