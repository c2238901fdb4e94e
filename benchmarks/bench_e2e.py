"""End-to-end timings of the commands a user runs, each as a fresh process (wall time).

Measures, with medians over repeats in one run:
  * ``tsnr --help`` (start-up, no CasADi / matplotlib / h5py);
  * ``tsnr run configs/f3.yaml`` (net plant, dlmpc, 100 s, HDF5 written), after one warm-up
    run so that numba's compiled kernels are cached;
  * ``tsnr sweep`` of 8 runs with ``--jobs 1`` and ``--jobs 2`` (speed-up on 2 cores);
  * ``tsnr reproduce --jobs 2 --no-report`` and with the reports (optional, ``--reproduce``).

Run from the repository root: ``python benchmarks/bench_e2e.py [--repeats N] [--reproduce]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from bench_launcher import REPO, TSNR, timed  # this directory is on sys.path when run as a script

SWEEP = """\
extends: {base}
simulation: {{duration_s: 20.0}}
monte_carlo:
  samples: 8
  seed: 1
  vary_seed: true
  draws:
    formation.initial_positions_m.3.0: {{uniform: [0.0, 1.0]}}
"""


def report(name: str, times: list[float]) -> float:
    med = statistics.median(times)
    print(f"{name:48s} median {med:8.3f} s   runs: {', '.join(f'{t:.3f}' for t in times)}", flush=True)
    return med


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reproduce", action="store_true", help="also time tsnr reproduce (minutes)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="tsnr-bench-"))
    try:
        report("tsnr --help", [timed(TSNR + ["--help"], work) for _ in range(args.repeats)])
        run = TSNR + ["run", str(REPO / "configs/f3.yaml"), "-o", str(work / "f3.h5"), "--force", "-q"]
        timed(run, work)  # warm-up: numba caches its kernels
        report("tsnr run configs/f3.yaml (net, dlmpc, 100 s)", [timed(run, work) for _ in range(args.repeats)])
        sweep = work / "sweep.yaml"
        sweep.write_text(SWEEP.format(base=REPO / "configs/f2.yaml"))
        per_jobs = {}
        for jobs in (1, 2):
            times = []
            for r in range(max(1, args.repeats // 2)):
                out = work / f"sweep-{jobs}-{r}"
                times.append(timed(TSNR + ["sweep", str(sweep), "--jobs", str(jobs), "--out", str(out), "-q"], work,
                                   work / f"store-sweep-{jobs}-{r}"))
            per_jobs[jobs] = report(f"tsnr sweep, 8 runs of 20 s on the net, --jobs {jobs}", times)
        print(f"{'sweep speed-up --jobs 2 / --jobs 1':48s} {per_jobs[1] / per_jobs[2]:.2f}x")
        if args.reproduce:
            for extra, label in ((["--no-report"], "tsnr reproduce --jobs 2 --no-report"), ([], "tsnr reproduce --jobs 2")):
                out = work / f"paper-{len(extra)}"
                cmd = TSNR + ["reproduce", "--jobs", "2", "--out", str(out), "--configs", str(REPO / "configs/paper"), *extra]
                env = {**os.environ, "TSNR_STORE": str(work / f"store-paper-{len(extra)}")}
                start = time.perf_counter()
                # not check=True: reproduce exits 1 when a verdict differs from the recorded ones
                subprocess.run(cmd, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
                report(label, [time.perf_counter() - start])
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
