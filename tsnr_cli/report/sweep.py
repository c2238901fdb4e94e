"""Report of a sweep directory (``tsnr report SWEEP_DIR``): metrics against each axis.

Reads the sweep's ``index.csv`` and the result files it lists; never simulates. For each
axis that takes several values, the figure shows every headline metric's median and its
5-95 % band over the runs that share the value (the Monte Carlo draws and the other
axes); a drawn (continuous) axis is shown as a scatter. Then success and
constraint-violation rates, the worst runs (linked), and the solver-time distribution.
"""

from __future__ import annotations

import csv
import json
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tsnr_cli.errors import ResultFileError
from tsnr_cli.report.style import new_figure, run_colour, set_log, styled

METRICS = (
    ("centre_rms_m", "centre error RMS [m]", True),
    ("formation_rms_m", "formation error RMS [m]", True),
    ("min_distance_m", "min neighbour distance [m]", False),
    ("fallback_share", "fallback share [-]", False),
)
#: numeric axes with more distinct values than this are drawn as scatter (Monte Carlo draws)
MAX_CATEGORIES = 6
#: axes that index the Monte Carlo draws rather than describe a parameter
INDEX_AXES = ("simulation.seed",)


@dataclass
class SweepRun:
    row: dict
    axes: dict
    metrics: dict
    path: Path
    ok: bool


def _num(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def _parse_axis(text: str):
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


def load_sweep(sweep_dir: Path) -> tuple[list[SweepRun], list[str]]:
    from tsnr_cli.experiments.sweep import INDEX_METRICS

    index = Path(sweep_dir) / "index.csv"
    if not index.exists():
        if any(Path(sweep_dir).glob("*.h5")):  # a sweep writes its index at the end: this one stopped before
            raise ResultFileError(f"{sweep_dir}: no index.csv, which a sweep writes when it ends: this one did not "
                                  f"end; run the same `tsnr sweep SWEEP.yaml -o {sweep_dir}` again to finish it (its "
                                  f"complete runs are kept), or report its files: tsnr report {sweep_dir}/*.h5")
        raise ResultFileError(f"{sweep_dir}: no index.csv; this is not a sweep directory (run `tsnr sweep SWEEP.yaml` first)")
    with index.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        fields = reader.fieldnames or []
    axes = fields[2:fields.index("status")] if "status" in fields else []
    runs = []
    for row in rows:
        m = {k: _num(row[k]) for k in INDEX_METRICS if row.get(k, "") != ""}
        runs.append(SweepRun(row, {a: _parse_axis(row[a]) for a in axes if row.get(a, "") != ""}, m,
                             Path(sweep_dir) / row["file"], row["status"] in ("complete", "reused")))
    return runs, axes


def _varying(runs: list[SweepRun], axes: list[str]) -> list[str]:
    return [a for a in axes if len({json.dumps(r.axes.get(a)) for r in runs}) > 1]


def _axis_groups(runs: list[SweepRun], axis: str) -> tuple[list, list[str], bool]:
    """The runs' values of ``axis``, its distinct values (JSON, in order) and whether the
    figure draws it as a scatter: what :func:`axis_figure` draws and its caption says."""
    values = [r.axes.get(axis) for r in runs]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    cats = sorted({json.dumps(v) for v in values}, key=lambda s: (json.loads(s) if numeric else s))
    return values, cats, numeric and len(cats) > MAX_CATEGORIES


def axis_caption(runs: list[SweepRun], axis: str) -> str:
    """The caption of :func:`axis_figure`: a scatter, bands over shared values, or one run per value."""
    values, cats, scatter = _axis_groups(runs, axis)
    if scatter:
        spread = ("every run has its own value of the axis" if len(cats) == len(values)
                  else f"the axis takes {len(cats)} distinct values, more than {MAX_CATEGORIES} to group by")
        return f"Each dot is one run; {spread}, so there is no median or band."
    sizes = sorted({sum(json.dumps(v) == c for v in values) for c in cats})
    if sizes == [1]:
        return "One run per value (dots, joined by the line); no band, as no two runs share a value."
    n = f"{sizes[0]}" if len(sizes) == 1 else f"{sizes[0]}-{sizes[-1]}"
    return f"Median (line) and 5-95 % band over the {n} runs that share each value; dots are single runs."


def axis_figure(runs: list[SweepRun], axis: str, left_out: int = 0):
    """Each metric against one axis: median and 5-95 % band (categories) or scatter (draws),
    over ``runs`` (the complete ones; ``left_out`` the others, named in the title)."""
    values, cats, scatter = _axis_groups(runs, axis)
    with styled():
        fig = new_figure(2.3 * len(METRICS) + 0.6)
        axs = fig.subplots(len(METRICS), 1, sharex=True)
        for ax, (key, label, log) in zip(axs, METRICS):
            y = np.array([r.metrics.get(key, float("nan")) for r in runs])
            if scatter:
                x = np.array(values, dtype=float)
                ax.plot(x, y, "o", ms=3.5, color=run_colour(0), alpha=0.7, label="one run")
            else:
                xs = np.arange(len(cats))
                groups = [y[[json.dumps(v) == c for v in values]] for c in cats]
                med = [np.nanmedian(g) if np.isfinite(g).any() else np.nan for g in groups]
                lo = [np.nanpercentile(g, 5) if np.isfinite(g).any() else np.nan for g in groups]
                hi = [np.nanpercentile(g, 95) if np.isfinite(g).any() else np.nan for g in groups]
                ax.fill_between(xs, lo, hi, color=run_colour(0), alpha=0.2, label="5-95 % of runs")
                ax.plot(xs, med, "o-", color=run_colour(0), label="median")
                for xi, g in zip(xs, groups):
                    ax.plot(np.full(g.shape, xi), g, ".", color="#555555", ms=2.5, alpha=0.5)
                ax.set_xticks(xs, [_fmt(json.loads(c)) for c in cats])
            ax.set_ylabel(label)
            fin = y[np.isfinite(y)]
            if log and fin.size and np.all(fin > 0) and fin.max() > 10 * fin.min():
                set_log(ax, "y")  # Unicode tick labels: matplotlib's default ones are mathtext
        axs[0].legend(loc="best")
        axs[-1].set_xlabel(axis)
        fig.suptitle(f"Metrics against {axis} ({len(runs)} run{'s' * (len(runs) != 1)}"
                     + (f"; {left_out} failed or incomplete left out)" if left_out else ")"))
    return fig


def _fmt(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def solver_time_figure(times_ms: np.ndarray):
    with styled():
        fig = new_figure(3.2)
        ax = fig.subplots()
        t = times_ms[np.isfinite(times_ms) & (times_ms > 0)]
        if t.size:
            bins = np.logspace(np.log10(t.min()), np.log10(t.max()) + 1e-9, 60)
            ax.hist(t, bins=bins, color=run_colour(0))
            set_log(ax, "x")
            for q, ls in ((50, "-"), (95, "--")):
                v = np.percentile(t, q)
                ax.axvline(v, color="k", ls=ls, lw=1, label=f"p{q} = {v:.3g} ms")
            ax.legend()
        ax.set_xlabel("per-agent solve wall time [ms]")
        ax.set_ylabel("solves")
        fig.suptitle(f"Solver time across the sweep ({t.size} solves)")
    return fig


def render_sweep_report(sweep_dir: Path, out_html: Path, pdf: bool = False, title: str | None = None,
                        window: float = 0.3) -> dict:
    """Write the HTML (and optionally PDF) report of a sweep directory."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    from tsnr_cli.about import __version__
    from tsnr_cli.analysis.metrics import check_window, solve_time_stats, summary
    from tsnr_cli.experiments.sweep import INDEX_METRICS, INDEX_WINDOW
    from tsnr_cli.io.results import load_result
    from tsnr_cli.report.document import _png, generated_now

    check_window(window)
    sweep_dir = Path(sweep_dir)
    runs, axes = load_sweep(sweep_dir)
    if not runs:
        raise ResultFileError(f"{sweep_dir}/index.csv lists no runs")
    walls = []
    for r in runs:
        if r.path.exists():
            try:
                res = load_result(r.path)
            except ResultFileError:
                continue
            # the index's metrics are of its own window; an index from before a metric was
            # added lacks it
            if window != INDEX_WINDOW or any(k not in r.metrics for k in INDEX_METRICS):
                s = summary(res, window)
                r.metrics.update({k: s[k] for k in INDEX_METRICS if k in s})
            if "solver/wall_time_s" in res:
                walls.append(np.asarray(res["solver/wall_time_s"], dtype=float).ravel())
    wall_s = np.concatenate(walls) if walls else np.zeros(0)
    varying = _varying(runs, axes)
    # a failed or cut-short run's metrics cover only the steps it stored: not a point of the scans
    ok = [r for r in runs if r.ok]
    figures = []
    for axis in [a for a in varying if a not in INDEX_AXES] if ok else []:
        fig = axis_figure(ok, axis, left_out=len(runs) - len(ok))
        figures.append({"key": f"axis-{len(figures)}", "title": f"Metrics against {axis}", "fig": fig,
                        "caption": axis_caption(ok, axis)})
    figures.append({"key": "solver-time", "title": "Solver time distribution", "fig": solver_time_figure(wall_s * 1e3),
                    "caption": "Every per-agent solve of every run (wall time around the solver call), log scale."})
    worst = sorted(ok, key=lambda r: -np.nan_to_num(r.metrics["centre_rms_m"], nan=np.inf))[:8]
    generated = generated_now()
    title = title or f"tsnr sweep: {sweep_dir.name}"
    solver = solve_time_stats(wall_s) if wall_s.size else None
    summary_items = _summary_items(runs, ok, varying, axes, solver, window)
    worst_table = _worst_table(worst, varying)
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    rendered = []
    for f in figures:
        b64, w, h = _png(f["fig"])
        rendered.append({**f, "png": b64, "w": w, "h": h})
    env = Environment(loader=PackageLoader("tsnr_cli.report", "templates"), autoescape=select_autoescape())
    html = env.get_template("sweep.html.j2").render(
        title=title, version=__version__, generated=generated, sweep_dir=sweep_dir, n_runs=len(runs),
        summary=summary_items, failed=[r for r in runs if not r.ok], worst=worst, worst_table=worst_table,
        figures=rendered, rel=lambda p: _relpath(p, out_html.parent),
    )
    out_html.write_text(html)
    written = {"html": out_html, "figures": [f["key"] for f in figures]}
    if pdf:
        from tsnr_cli.report.document import _Pdf

        doc = _Pdf(out_html.with_suffix(".pdf"), title)
        doc.summary_page(title, f"Generated {generated} by tsnr {__version__} from the {len(runs)} runs listed in "
                                f"{sweep_dir}/index.csv; nothing was simulated for this document.", summary_items)
        doc.tables_pages([worst_table])
        for number, f in enumerate(figures, 1):
            fig = f["fig"]
            # numbered as in the HTML, whose caption carries "Figure N. title"
            fig.suptitle(f"Figure {number}. {fig.get_suptitle()}", fontsize=12, weight="bold")
            # the HTML shows the caption under the image; the PDF page carries it below the
            # plots (the layout was frozen by the PNG's draw: laid out again with it)
            fig.set_layout_engine("constrained")
            # the empty last line keeps the caption off the page's footer line
            fig.supxlabel("\n".join(textwrap.wrap(f["caption"], int(fig.get_figwidth() * 13))) + "\n ", x=0.01,
                          ha="left", fontsize=9, color="0.25")
            doc.save(fig)
        doc.close()
        written["pdf"] = doc.path
    return written


def _summary_items(runs, ok, varying, axes, solver, window: float) -> list[tuple[str, str]]:
    """The sweep's summary as (term, value) rows: the HTML's list and the PDF's first page."""
    def share(selected) -> str:
        return f"{len(selected) / len(ok) * 100:.1f} %" if ok else "nan %"

    items = [
        ("runs", f"{len(runs)} ({len(ok)} completed, {len(runs) - len(ok)} failed or incomplete)"),
        ("runs with a neighbour-distance violation", share([r for r in ok if r.metrics["violation_samples"] > 0])),
        ("runs with at least one solver fallback", share([r for r in ok if r.metrics["fallback_count"] > 0])),
    ]
    if solver:
        items.append(("per-agent solve time", f"median {solver['median']:.3g} ms, p95 {solver['p95']:.3g} ms, "
                                              f"max {solver['max']:.3g} ms over {solver['n']} solves"))
    items.append(("steady-state window", f"the last {window:.0%} of each run (centre and formation errors)"))
    items.append(("axes that vary", ", ".join(varying) or "none"))
    items.append(("fixed overrides", ", ".join(a for a in axes if a not in varying) or "none"))
    return items


def _worst_table(worst: list[SweepRun], varying: list[str]):
    """The worst runs (largest steady-state centre error) with their axes and headline metrics."""
    from tsnr_cli.report.tables import Cell, Column, Table

    metrics = (("centre_rms_m", "centre RMS [m]", "{:.4g}"), ("formation_rms_m", "formation RMS [m]", "{:.4g}"),
               ("min_distance_m", "min distance [m]", "{:.4f}"), ("violation_samples", "violations [samples]", "{:.0f}"))
    columns = [Column(a, a) for a in varying] + [Column(k, h) for k, h, _ in metrics] + [Column("fallbacks", "fallbacks")]
    rows = [[Cell(_fmt(r.axes.get(a))) for a in varying] + [Cell(f.format(r.metrics[k])) for k, _, f in metrics]
            + [Cell(str(r.row["fallback_count"]))] for r in worst]
    return Table("worst", "Worst runs (largest steady-state centre error)", columns,
                 [r.row.get("label") or r.row["run"] for r in worst], rows)


def _relpath(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(Path(path).resolve(), Path(start).resolve())
