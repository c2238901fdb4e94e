"""Metric tables of one or several runs, with best values and ratios to a baseline.

Every number comes from :func:`tsnr_cli.analysis.metrics.summary`; this module only arranges
them, decides which value of a column is best and divides by the baseline run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

from tsnr_cli.analysis.metrics import summary
from tsnr_cli.io.results import Result
from tsnr_cli.report.runs import stopped_after


@dataclass(frozen=True)
class Column:
    """One metric column.

    Attributes
    ----------
    key : str
        Identifier (usually the :func:`~tsnr_cli.analysis.metrics.summary` key).
    header : str
        Column title with its unit.
    better : {"min", "max", None}
        Which extreme is best; None: no best mark, no ratio.
    value : callable, optional
        ``value(summary_dict, result) -> float | str | None``; None for a table whose cells
        are given as text (a sweep's worst runs, the claims).
    fmt : str
        Format of a numeric value.
    nan_text : str
        Text of a nan value.
    """

    key: str
    header: str
    better: str | None = None
    value: Callable[[dict, Result], object] | None = None
    fmt: str = "{:.4g}"
    nan_text: str = "–"


@dataclass
class Cell:
    """A table cell: its text, its number (when it has one), best mark and ratio."""

    text: str
    value: float | None = None
    best: bool = False
    ratio: float | None = None


@dataclass
class Table:
    """A titled table: rows are runs, columns are metrics."""

    key: str
    title: str
    columns: list[Column]
    row_labels: list[str]
    rows: list[list[Cell]]
    baseline: int | None = None
    notes: list[str] = field(default_factory=list)
    label_header: str = "run"  # the title of the row-label column

    @property
    def headers(self) -> list[str]:
        """Column titles (with units)."""
        return [c.header for c in self.columns]

    def best_rows(self, key: str) -> list[int]:
        """Indices of the rows marked best in column ``key``."""
        j = [c.key for c in self.columns].index(key)
        return [i for i, row in enumerate(self.rows) if row[j].best]

    def cell_text(self, i: int, j: int, ratios: bool = True) -> str:
        """Text of cell (i, j) with its ratio to the baseline appended when there is one."""
        cell = self.rows[i][j]
        if ratios and cell.ratio is not None and self.baseline is not None and i != self.baseline:
            return f"{cell.text} (×{cell.ratio:.3g})"
        return cell.text


def _get(key: str) -> Callable[[dict, Result], object]:
    return lambda s, r: s.get(key)


def _solve_time(key: str) -> Callable[[dict, Result], object]:
    """A solve-time metric; none for the auxiliary law, which solves nothing (the time of its
    closed-form input took the best mark of a comparison)."""
    return lambda s, r: "n/a (no solver)" if r.is_auxiliary else s.get(key)


def _fallbacks(s: dict, res: Result):
    if "fallback_count" not in s:
        return None
    if res.is_auxiliary:
        return "n/a (uhat by design)"
    return s["fallback_count"]


def _completion(s: dict, res: Result) -> str:
    if res.complete:
        return f"complete ({s['steps']} steps)"
    return stopped_after(res)


def _fuel_each(s: dict, res: Result) -> str:
    return ", ".join(f"{v:.3g}" for v in s["fuel_mps"])


def _violations(s: dict, res: Result) -> float:
    return s["violation_samples"]


ACCURACY = [
    Column("centre_rms_m", "centre RMS [m]", "min", _get("centre_rms_m")),
    Column("centre_max_m", "centre max [m]", "min", _get("centre_max_m")),
    Column("formation_rms_m", "formation RMS [m]", "min", _get("formation_rms_m")),
    Column("formation_max_m", "formation max [m]", "min", _get("formation_max_m")),
    Column("tracking_rms_m", "per-spacecraft RMS [m]", "min", _get("tracking_rms_m")),
    Column("settling_time_s", "centre settling time [s]", "min", _get("settling_time_s"), "{:.3g}", "not settled"),
]
SAFETY = [
    Column("min_distance_m", "min distance [m]", "max", _get("min_distance_m"), "{:.4f}"),
    Column("max_distance_m", "max distance [m]", "min", _get("max_distance_m"), "{:.4f}"),
    Column("violation_samples", "violations [samples]", "min", _violations, "{:.0f}"),
    Column("violation_max_m", "largest violation [m]", "min", _get("violation_max_m")),
]
EFFORT = [
    Column("fuel_total_mps", "fuel total Δv [m/s]", "min", _get("fuel_total_mps")),
    Column("fuel_mps", "Δv per spacecraft [m/s]", None, _fuel_each),
    Column("solve_ms_median", "solve median [ms]", "min", _solve_time("solve_ms_median"), "{:.3g}"),
    Column("solve_ms_p95", "solve p95 [ms]", "min", _solve_time("solve_ms_p95"), "{:.3g}"),
    Column("solve_ms_max", "solve max [ms]", "min", _solve_time("solve_ms_max"), "{:.3g}"),
    Column("fallback_count", "fallbacks [steps×agents]", "min", _fallbacks, "{:.0f}"),
    Column("completion", "completion", None, _completion),
]


def _cell(col: Column, value) -> Cell:
    if value is None:
        return Cell("–")
    if isinstance(value, str):
        return Cell(value)
    v = float(value)
    return Cell(col.nan_text if math.isnan(v) else col.fmt.format(v), v)


def _simulated_s(res: Result) -> float:
    """The simulated time a run's file reaches [s]."""
    return float(res["time"][-1]) if len(res["time"]) else 0.0


def verdict_text(v) -> str:
    """A claim's verdict as the documents write it, with why it is undecided when it is."""
    text = "reproduced" if v.reproduced else "NOT reproduced"
    return f"{text}; fragile, read as undecided: {v.fragile}" if v.fragile else text


def numbers_text(numbers: Sequence[int]) -> str:
    """'1-5' for consecutive numbers, else '1, 5' (a range read as every claim in it)."""
    numbers = list(numbers)
    if len(numbers) > 2 and numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"{numbers[0]}-{numbers[-1]}"
    return ", ".join(map(str, numbers))


def claims_tables(verdicts: Sequence, per_table: int = 5) -> list[Table]:
    """The claims (:class:`~tsnr_cli.analysis.claims.Verdict`: claim, measured, threshold,
    verdict), ``per_table`` to a table (their texts wrap over several lines): the reproduce
    summary's, and the top of each figure document."""
    columns = [Column(k, k) for k in ("measured", "threshold", "verdict")]
    tables = []
    for first in range(0, len(verdicts), per_table):
        part = verdicts[first:first + per_table]
        numbers = numbers_text([v.number for v in part])
        tables.append(Table(f"claims-{first}", f"The paper's claim{'s' if len(part) > 1 else ''} ({numbers})", columns,
                            [f"{v.number}. {v.claim}" for v in part],
                            [[Cell(v.measured), Cell(v.threshold), Cell(verdict_text(v))] for v in part],
                            label_header="claim (paper)"))
    return tables


def comparable_runs(results: Sequence[Result]) -> list[bool]:
    """Which runs best marks compare: the complete runs of the longest simulated time among
    them. An interrupted or shorter run's metrics cover another stretch of time (an
    interrupted run got the best tracking error of a comparison for having stopped early)."""
    ends = [_simulated_s(r) for r in results]
    longest = max((e for e, r in zip(ends, results) if r.complete), default=None)
    return [r.complete and longest is not None and abs(e - longest) <= 1e-9 * max(1.0, longest)
            for e, r in zip(ends, results)]


def _mark(table: Table, baseline: int | None, comparable: Sequence[bool]) -> None:
    for j, col in enumerate(table.columns):
        if col.better is None:
            continue
        cells = [row[j] for row in table.rows]
        finite = [c.value for c, ok in zip(cells, comparable) if ok and c.value is not None and math.isfinite(c.value)]
        if len(table.rows) > 1 and len(finite) >= 2 and len(set(finite)) > 1:
            best = min(finite) if col.better == "min" else max(finite)
            for c, ok in zip(cells, comparable):
                c.best = ok and c.value is not None and c.value == best
        if baseline is not None and comparable[baseline]:
            # a ratio of metrics over different stretches of time says nothing
            ref = cells[baseline].value
            for c, ok in zip(cells, comparable):
                if (ok and c.value is not None and ref is not None and math.isfinite(c.value) and ref != 0
                        and math.isfinite(ref)):
                    c.ratio = c.value / ref


def metric_tables(results: Sequence[Result], labels: Sequence[str], window: float = 0.3,
                  baseline: int | None = None, settle_tol_m: float = 0.1) -> list[Table]:
    """Accuracy, safety and effort tables of the runs.

    Parameters
    ----------
    results : sequence of Result
        The runs (rows).
    labels : sequence of str
        Row labels.
    window : float
        Steady-state window: the last ``window`` fraction of each run.
    baseline : int or None
        Row the ratios refer to; None gives no ratios (a single run).
    settle_tol_m : float
        Centre-error tolerance of the settling time [m].

    Returns
    -------
    list of Table
        ``accuracy``, ``safety`` and ``effort``, best values marked when there are
        several runs.
    """
    sums = [summary(r, window, settle_tol_m) for r in results]
    pct = f"{window:.0%}"
    specs = [
        ("accuracy", f"Tracking accuracy (steady state: last {pct} of each run)", ACCURACY,
         [f"RMS and max of the error norm over the window; settling: the centre error stays below {settle_tol_m:g} m."]),
        ("safety", "Neighbour distances and safety violations (whole run)", SAFETY,
         ["A violation is a sample of a neighbour distance outside [R_min, R_max]; its size is the distance outside the band. "
          "Best: the largest minimum and the smallest maximum distance."]),
        ("effort", "Fuel, solver time and completion", EFFORT,
         ["Δv = Σ_k ||u_i(k)||_2 T. Solve time: wall time per agent and step. A fallback is a step on which an agent "
          "did not apply the optimal solution (relaxed or auxiliary path)."]),
    ]
    comparable = comparable_runs(results)
    left_out = [f"'{lab}' ({'complete' if r.complete else r.attrs.get('status', 'incomplete')}, "
                f"{_simulated_s(r):g} s simulated)"
                for lab, r, ok in zip(labels, results, comparable) if not ok]
    tables = []
    for key, title, cols, notes in specs:
        rows = [[_cell(c, c.value(s, r)) for c in cols] for s, r in zip(sums, results)]
        table = Table(key, title, list(cols), list(labels), rows, baseline if len(results) > 1 else None, list(notes))
        _mark(table, table.baseline, comparable)
        if table.baseline is not None:
            table.notes.append(f"Best value per column in bold (★); (×r) is the ratio to the baseline run "
                               f"'{labels[table.baseline]}'.")
            if left_out:
                table.notes.append("★ and (×r) compare only the complete runs of the longest simulated time; not "
                                   + ", ".join(left_out) + ": their metrics cover another stretch of time.")
        tables.append(table)
    return tables


def differences_table(keys: Sequence[str], rows: Sequence[Sequence[str]], labels: Sequence[str]) -> Table:
    """The config keys that differ between runs, as a :class:`Table` (no best marks)."""
    cols = [Column(k, k, None, _get(k)) for k in keys]
    return Table("differences", "What differs between the runs (resolved configs)", cols, list(labels),
                 [[Cell(v) for v in row] for row in rows], None, [])
