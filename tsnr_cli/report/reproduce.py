"""Documents of `tsnr reproduce`: one report per figure and a summary of the nine claims.

The summary shows each claim's verdict with its numbers, and for every claim that does not
reproduce: where it fails (diagnosis of the run) and the sensitivity studies, all computed
from the stored runs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tsnr_cli.experiments.reproduce import DOCUMENT_FIGURES


def _sweep_runs(study):
    from tsnr_cli.analysis.metrics import summary
    from tsnr_cli.report.sweep import SweepRun
    from tsnr_cli.io.results import load_result

    runs = []
    for spec, path in zip(study.specs, study.paths):
        res = load_result(path)
        s = summary(res)
        runs.append(SweepRun({"run": spec.name, "label": spec.label, "fallback_count": s.get("fallback_count", "")},
                             dict(spec.overrides), s, path, res.complete))
    return runs


def figure_document(args):
    """One figure config's document, headed by the claims judged on its runs (judged here from
    the same stored runs as the summary's verdicts)."""
    from tsnr_cli.analysis.claims import claims_of
    from tsnr_cli.io.results import load_result
    from tsnr_cli.report import render_report

    paths, target, pdf, title, figures, config_name = args
    results = [load_result(p) for p in paths]  # loaded once, for the claims and the document
    render_report(results, target, pdf=pdf, title=title, figures=figures, claims=claims_of(config_name, results))
    return target


def figure_task(study, out: Path, pdf: bool) -> tuple:
    """What :func:`figure_document` needs to draw one study's document into ``out``."""
    return (list(study.paths), Path(out) / f"{study.config.stem}.html", pdf,
            study.specs[0].config.description or study.config.stem, DOCUMENT_FIGURES.get(study.config.name),
            study.config.name)


def write_documents(studies, sensitivity, verdicts, changes, out: Path, mode: str, pdf: bool, jobs: int = 1,
                    started=None, notes=(), beside=None) -> Path:
    """Write ``out/<figure>.html`` per figure config and ``out/summary.html`` (with ``pdf``, the PDFs
    beside them and ``out/summary.pdf``); return the summary path.

    ``started``: futures of the figure documents, already given to a process pool as their
    runs finished (``tsnr reproduce`` with ``--jobs`` > 1); the summary is computed here
    meanwhile. Without, the documents are drawn here one after the other, each sharing
    its figures among the CPUs. ``changes`` and ``notes``: what
    :func:`tsnr_cli.experiments.reproduce.compare_with_baseline` found. ``beside``: ``(variant, paper's
    verdicts)`` when ``verdicts`` judge another variant as the proposed method.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig_docs = {spec.name: f"{st.config.stem}.html" for st in studies for spec in st.specs}
    if started is None:
        for st in studies:
            figure_document(figure_task(st, out, pdf))
    html = _summary_html(studies, sensitivity, verdicts, changes, notes, mode, fig_docs, out, beside)
    if pdf:
        _summary_pdf(verdicts, changes, notes, mode, out / "summary.pdf", beside)
    for f in started or ():
        f.result()
    target = out / "summary.html"
    target.write_text(html)
    return target


def _title(beside) -> str:
    return "tsnr reproduce: the paper's claims" + (f", {beside[0]} as the proposed method" if beside else "")


def _all_equal(mode: str) -> str:
    """What the HTML and the PDF summary say when no verdict differs from the baseline."""
    from tsnr_cli.experiments.reproduce import BASELINE_FILE

    return f"every verdict equals the recorded baseline (configs/paper/{BASELINE_FILE}, mode {mode})"


def _baseline_lines(changes, notes, mode, beside) -> list[tuple[str, str]]:
    """How the verdicts compare with the recorded baseline, as (term, text) rows."""
    if beside:
        return [("baseline", f"none: the recorded baseline is the paper's method's, not {beside[0]}'s")]
    rows = [("changed against the baseline", c) for c in changes]
    rows += [("fragile, differs from the baseline", n) for n in notes]
    return rows or [("baseline", _all_equal(mode))]


def _summary_pdf(verdicts, changes, notes, mode, path: Path, beside=None) -> Path:
    """The summary's verdicts as a PDF: a first page, then the claims (claim, measured,
    threshold, verdict); the diagnoses and sensitivity studies are in the HTML only."""
    from tsnr_cli.about import __version__
    from tsnr_cli.report.document import _Pdf, generated_now
    from tsnr_cli.analysis.claims import tally
    from tsnr_cli.report.tables import claims_tables

    doc = _Pdf(path, _title(beside))
    generated = generated_now()
    doc.summary_page(_title(beside), f"Generated {generated} by tsnr {__version__} ({mode} mode) from stored runs of "
                                     "the figure configs in configs/paper. Thresholds are ours; the paper states none.",
                     [("claims", f"{tally(verdicts)}, under the faithful model of SPEC.md"),
                      *_baseline_lines(changes, notes, mode, beside),
                      ("more", "summary.html next to this file: where each claim that does not reproduce fails, "
                               "the sensitivity studies, links to each figure's document")])
    tables = claims_tables(verdicts)
    doc.tables_pages(tables)
    doc.close()
    return path


def _summary_html(studies, sensitivity, verdicts, changes, notes, mode, fig_docs, out: Path, beside=None) -> str:
    """The summary document: verdicts, diagnoses of the claims that fail, sensitivity studies."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    from tsnr_cli.about import __version__
    from tsnr_cli.analysis.claims import tally
    from tsnr_cli.analysis.diagnosis import diagnose
    from tsnr_cli.experiments.cache import computed_file
    from tsnr_cli.report.document import _png, generated_now
    from tsnr_cli.io.results import load_result
    from tsnr_cli.report.sweep import axis_figure

    failed = [v for v in verdicts if not v.reproduced]
    diagnoses = []
    seen = {}   # computed file -> the claim whose diagnosis shows it (copies share their data)
    for v in failed:
        for name in v.runs:
            path = next(p for st in studies for s, p in zip(st.specs, st.paths) if s.name == name)
            res = load_result(path)
            if res.is_auxiliary:
                continue
            computed = computed_file(res.attrs, path)
            if computed in seen and seen[computed]["run"] == name:
                break   # diagnosed above, for an earlier claim
            if computed in seen:
                diagnoses.append({"claim": v.number, "run": name, "same_as": seen[computed]})
            else:
                seen[computed] = {"claim": v.number, "run": name}
                diagnoses.append({"claim": v.number, "run": name, "d": diagnose(res)})
            break
    sens = []
    for st in sensitivity:
        runs = _sweep_runs(st)
        axes = [a for a in dict.fromkeys(k for s in st.specs for k in s.overrides)
                if len({repr(s.overrides.get(a)) for s in st.specs}) > 1]
        figs = []
        if len(axes) == 1:
            b64, w, h = _png(axis_figure(runs, axes[0]))
            figs.append({"png": b64, "w": w, "h": h, "title": f"Metrics against {axes[0]}"})
        rows = []
        for r in runs:
            rows.append({"label": r.row["label"], "metrics": r.metrics,
                         "fallback_share": r.metrics.get("fallback_share", 0.0)})
        sens.append({"title": st.specs[0].config.description or st.config.stem, "file": st.config.name,
                     "axes": axes, "rows": rows, "figures": figs})
    from tsnr_cli.experiments.audit import audit_link

    env = Environment(loader=PackageLoader("tsnr_cli.report", "templates"), autoescape=select_autoescape())
    return env.get_template("summary.html.j2").render(
        audit=audit_link(studies[0].config.parent, out, mode == "quick", [v.number for v in verdicts]) if studies else None,
        title=_title(beside),
        version=__version__, mode=mode, all_equal=_all_equal(mode),
        beside=beside and {"variant": beside[0], "pairs": list(zip(beside[1], verdicts))},
        generated=generated_now(),
        verdicts=verdicts, changes=changes, notes=notes, fig_docs=fig_docs, diagnoses=diagnoses, sensitivity=sens,
        tally=tally(verdicts), isnan=lambda x: isinstance(x, float) and np.isnan(x),
    )
