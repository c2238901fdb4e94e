"""Documents of `tsnr reproduce`: one report per figure and a summary of the nine claims.

The summary shows each claim's verdict with its numbers, and for every claim that does not
reproduce: where it fails (diagnosis of the run) and the sensitivity studies, all computed
from the stored runs.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np


def _sweep_runs(study):
    from tsnr_cli.metrics import summary
    from tsnr_cli.report.sweep import SweepRun
    from tsnr_cli.report.runs import load_run as load_result

    runs, steps = [], {}
    for spec, path in zip(study.specs, study.paths):
        res = load_result(path)
        s = summary(res)
        runs.append(SweepRun({"run": spec.name, "label": spec.label, "fallback_count": s.get("fallback_count", "")},
                             dict(spec.overrides), s, path, res.complete))
        steps[path] = res.n_steps * res.n_agents
    return runs, steps


def _figure_document(args):
    from tsnr_cli.report import render_report

    paths, target, pdf, title, workers = args
    render_report(paths, target, pdf=pdf, title=title, workers=workers)
    return target


def write_documents(studies, sensitivity, verdicts, changes, out: Path, mode: str, pdf: bool, jobs: int = 1) -> Path:
    """Write ``out/<figure>.html`` per figure config and ``out/summary.html``; return the summary path.

    The figure documents are independent, so they are rendered in ``jobs`` processes; with
    one job, each document shares its own figures among the CPUs instead.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig_docs = {}
    tasks = []
    for st in studies:
        target = out / f"{st.config.stem}.html"
        tasks.append((list(st.paths), target, pdf, st.specs[0].config.description or st.config.stem,
                      1 if jobs > 1 else None))
        for spec in st.specs:
            fig_docs[spec.name] = target.name
    pool, futures = None, []
    if jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        # the documents of most runs first, so that the last one to finish is a short one;
        # the summary below is computed here meanwhile
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))
        futures = [pool.submit(_figure_document, t) for t in sorted(tasks, key=lambda t: -len(t[0]))]
    else:
        for t in tasks:
            _figure_document(t)
    try:
        html = _summary_html(studies, sensitivity, verdicts, changes, mode, fig_docs)
        for f in futures:
            f.result()
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    target = out / "summary.html"
    target.write_text(html)
    return target


def _summary_html(studies, sensitivity, verdicts, changes, mode, fig_docs) -> str:
    """The summary document: verdicts, diagnoses of the claims that fail, sensitivity studies."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    from tsnr_cli import __version__
    from tsnr_cli.diagnose import diagnose
    from tsnr_cli.report.document import _png
    from tsnr_cli.report.runs import load_run as load_result
    from tsnr_cli.report.sweep import axis_figure

    failed = [v for v in verdicts if not v.reproduced]
    diagnoses = []
    seen = set()
    for v in failed:
        for name in v.runs:
            if name in seen:
                continue
            path = next(p for st in studies for s, p in zip(st.specs, st.paths) if s.name == name)
            res = load_result(path)
            if res.attrs.get("variant") == "auxiliary":
                continue
            seen.add(name)
            diagnoses.append({"claim": v.number, "run": name, "d": diagnose(res)})
            break
    sens = []
    for st in sensitivity:
        runs, steps = _sweep_runs(st)
        axes = [a for a in dict.fromkeys(k for s in st.specs for k in s.overrides)
                if len({repr(s.overrides.get(a)) for s in st.specs}) > 1]
        figs = []
        if len(axes) == 1:
            b64, w, h = _png(axis_figure(runs, axes[0], steps))
            figs.append({"png": b64, "w": w, "h": h, "title": f"Metrics against {axes[0]}"})
        rows = []
        for r in runs:
            n = steps.get(r.path) or 1
            rows.append({"label": r.row["label"], "metrics": r.metrics,
                         "fallback_share": (r.metrics.get("fallback_count", 0) or 0) / n})
        sens.append({"title": st.specs[0].config.description or st.config.stem, "file": st.config.name,
                     "axes": axes, "rows": rows, "figures": figs})
    env = Environment(loader=PackageLoader("tsnr_cli.report", "templates"), autoescape=select_autoescape())
    return env.get_template("summary.html.j2").render(
        title="tsnr reproduce: the paper's claims", version=__version__, mode=mode,
        generated=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        verdicts=verdicts, changes=changes, fig_docs=fig_docs, diagnoses=diagnoses, sensitivity=sens,
        n_ok=sum(v.reproduced for v in verdicts), isnan=lambda x: isinstance(x, float) and np.isnan(x),
    )
