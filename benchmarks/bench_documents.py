"""Does drawing one document's figures in two forked processes pay? (issue 14)

``tsnr reproduce --pdf`` (one job) draws each figure document with its figures shared out
among forked workers (``render_report(workers=None)``); the alternative draws them one
after the other (``workers=1``). Measured in one run of this script: the study's runs once
(``tsnr reproduce --no-report``, fresh process), then every figure document with PDF both
ways, alternated over ``--repeats``. Prints the wall time of ``tsnr reproduce --pdf`` each
way (runs + documents) and the share the parallel drawing saves.

Run from the repository root: ``python benchmarks/bench_documents.py [--quick] [--repeats N]``
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="20-s runs (tsnr reproduce --quick)")
    args = ap.parse_args()
    from tsnr_cli.experiments import reproduce as rp
    from tsnr_cli.report import render_report
    from tsnr_cli.report.reproduce import figure_task

    work = Path(tempfile.mkdtemp(prefix="tsnr-bench-docs-"))
    try:
        cmd = [sys.executable, "-m", "tsnr_cli.cli", "reproduce", "--no-report", "--out", str(work),
               "--configs", str(REPO / "configs/paper")] + (["--quick"] if args.quick else [])
        t0 = time.perf_counter()
        subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        runs = time.perf_counter() - t0
        studies = rp.load_studies(REPO / "configs/paper", rp.FIGURE_CONFIGS, work / "results", args.quick)
        times = {None: [], 1: []}
        for _ in range(args.repeats):
            for workers in (None, 1):
                t0 = time.perf_counter()
                for st in studies:
                    paths, target, pdf, title, _, figures = figure_task(st, work / f"docs-{workers}", True, 1)
                    render_report(paths, target, pdf=True, title=title, workers=workers, figures=figures)
                times[workers].append(time.perf_counter() - t0)
        par, seq = statistics.median(times[None]), statistics.median(times[1]),
        print(f"runs (tsnr reproduce --no-report{' --quick' if args.quick else ''})  {runs:7.2f} s")
        print(f"documents, figures in 2 forked workers   {par:7.2f} s   ({', '.join(f'{t:.2f}' for t in times[None])})")
        print(f"documents, figures one after the other   {seq:7.2f} s   ({', '.join(f'{t:.2f}' for t in times[1])})")
        print(f"tsnr reproduce --pdf: {runs + par:.2f} s parallel vs {runs + seq:.2f} s sequential: the parallel "
              f"drawing saves {1 - (runs + par) / (runs + seq):.1%} (keep it only at >= 25 %)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
