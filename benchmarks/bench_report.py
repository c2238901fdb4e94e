"""Time `tsnr report` rendering: a 1-run and a 4-run document, HTML only and HTML + PDF.

Usage::

    python benchmarks/bench_report.py [--one RUN.h5] [--four A.h5 B.h5 C.h5 D.h5] [--repeats 3]

Defaults are the stored paper runs of ``tsnr reproduce`` in /tmp/paper_full/results
(fig03-07.h5 and the four fig13-*.h5); give your own files otherwise. Prints the median
(and min/max) wall and CPU time of each case over the repeats; the first, untimed render
warms the imports and font caches. No assertions: the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import glob
import statistics
import sys
import tempfile
import time
from pathlib import Path

DEFAULT = Path("/tmp/paper_full/results")


def _time(fn, repeats: int) -> tuple[list[float], list[float]]:
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return walls, cpus


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--one", type=Path, default=DEFAULT / "fig03-07.h5", help="result file of the 1-run report")
    ap.add_argument("--four", type=Path, nargs="+", default=None, help="result files of the comparison (default fig13-*)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    four = args.four or [Path(p) for p in sorted(glob.glob(str(DEFAULT / "fig13-*.h5")))]
    missing = [p for p in [args.one, *four] if not Path(p).exists()]
    if missing or not four:
        print(f"missing result files: {missing or 'fig13-*.h5'}; run `tsnr reproduce` first or pass --one/--four",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    from tsnr_cli.report import render_report
    print(f"import tsnr_cli.report: {time.perf_counter() - t0:.2f} s")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        render_report([args.one], out / "warm.html")  # imports, font cache
        cases = [(f"{len(paths)}-run {'HTML+PDF' if pdf else 'HTML'}", paths, pdf)
                 for paths in ([args.one], four) for pdf in (False, True)]
        print(f"{'case':16s} {'wall median':>12s} {'min':>7s} {'max':>7s} {'cpu median':>11s}  output")
        for name, paths, pdf in cases:
            target = out / (name.replace(" ", "_").replace("+", "_") + ".html")
            info = {}

            def run():
                info.update(render_report(list(paths), target, pdf=pdf))

            walls, cpus = _time(run, args.repeats)
            size = target.stat().st_size / 1e6
            extra = f", PDF {info['pdf'].stat().st_size / 1e6:.2f} MB, {info['pages']} pages" if pdf else ""
            print(f"{name:16s} {statistics.median(walls):10.2f} s {min(walls):6.2f}  {max(walls):6.2f}  "
                  f"{statistics.median(cpus):9.2f} s  {len(info['figures'])} figures, HTML {size:.2f} MB{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
