"""Does drawing the figure documents in the run pool pay? ``tsnr reproduce --jobs 2 --pdf``
two ways, alternated in one run of this script so that the host's speed cancels:

  * pool: as shipped, each figure's document is submitted to the pool as soon as its runs
    are stored, beside the runs still going;
  * after: the same command with the documents drawn in the parent once every run is done
    (``Launcher.parallel`` patched to False, which only that choice reads).

Each repetition computes its runs anew (an empty run store of its own). Issue 14 keeps
parallel document machinery only where it saves at least 25 % of the command's wall time.
Run from the repository root: ``python benchmarks/bench_reproduce_docs.py [--repeats N] [--full]``
(default ``--quick``: 20-s runs).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
AFTER = ("import sys; from tsnr_cli.experiments import launcher; "
         "launcher.Launcher.parallel = property(lambda self: False); "
         "from tsnr_cli.cli import main; sys.argv[0] = 'tsnr'; main()")


def timed(mode: str, work: Path, n: int, quick: bool) -> float:
    out, store = work / f"{mode}-{n}", work / f"store-{mode}-{n}"
    args = ["reproduce", "--jobs", "2", "--pdf", "--out", str(out)]
    args += ["--quick"] if quick else []
    cmd = [sys.executable, "-m", "tsnr_cli.cli", *args] if mode == "pool" else [sys.executable, "-c", AFTER, *args]
    start = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env={**os.environ, "TSNR_STORE": str(store)})
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="the 100-s and 150-s runs instead of --quick")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="tsnr-bench-docs-"))
    times = {"pool": [], "after": []}
    try:
        for n in range(args.repeats):
            for mode in (("pool", "after") if n % 2 == 0 else ("after", "pool")):
                times[mode].append(timed(mode, work, n, not args.full))
    finally:  # every repetition's runs and documents: hundreds of MB with --full
        shutil.rmtree(work, ignore_errors=True)
    pool, after = statistics.median(times["pool"]), statistics.median(times["after"])
    for mode in ("pool", "after"):
        print(f"documents {mode:5s}  median {statistics.median(times[mode]):6.1f} s   runs: "
              + ", ".join(f"{t:.1f}" for t in times[mode]))
    print(f"drawing them in the pool saves {(after - pool) / after:.1%} of the command's wall time "
          f"(issue 14 keeps it at >= 25 %)")


if __name__ == "__main__":
    main()
