"""What crash-safe writing costs: ``tsnr run configs/f3.yaml`` with and without it.

Variants, each a fresh ``tsnr run`` process, interleaved so that a change in the host's
load hits them alike, and reported as medians and ratios of the same run:

* ``crash-safe``: this code as it is (full-size layout at creation, a flush and an fsync
  every 0.5 s of wall time);
* ``one flush``: this code with the periodic flushes switched off (sample 0 and the end
  only), which isolates the cost of flushing;
* ``before``: an older checkout given with ``--base DIR`` (e.g. ``git worktree add`` or
  ``git archive <commit> | tar -x -C DIR``), the growing-datasets writer this replaced.
  Its numba cache is compiled by the warm-up run.

Run from the repository root: ``python benchmarks/bench_flush.py [--repeats 7] [--base DIR]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

ONE_FLUSH = (
    "import sys, tsnr_cli.io.results as s, tsnr_cli.cli as c\n"
    "d = list(s.RunWriter.__init__.__defaults__); d[-1] = float('inf')\n"
    "s.RunWriter.__init__.__defaults__ = tuple(d)\n"
    "sys.argv = ['tsnr'] + sys.argv[1:]\n"
    "c.main()\n"
)


def command(variant: str, args: list[str]) -> tuple[list[str], dict]:
    env = dict(os.environ)
    if variant == "one flush":
        return [sys.executable, "-c", ONE_FLUSH, *args], env
    if variant == "before":
        env["PYTHONPATH"] = str(BASE)
    return [sys.executable, "-m", "tsnr_cli.cli", *args], env


def main() -> None:
    global BASE
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(REPO / "configs" / "f3.yaml"))
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--base", type=Path, help="an older checkout to compare with")
    opts = ap.parse_args()
    BASE = opts.base
    variants = ["crash-safe", "one flush"] + (["before"] if opts.base else [])
    times: dict[str, list[float]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(opts.repeats + 1):
            for v in variants:
                out = Path(tmp) / f"{v.replace(' ', '_')}.h5"
                cmd, env = command(v, ["run", opts.config, "-o", str(out), "--force", "-q"])
                t0 = time.perf_counter()
                subprocess.run(cmd, env=env, cwd=tmp, check=True, stdout=subprocess.DEVNULL)
                if rep:  # the first round warms numba's caches
                    times[v].append(time.perf_counter() - t0)
    ref = statistics.median(times["crash-safe"])
    print(f"tsnr run {Path(opts.config).name}: median of {opts.repeats} (interleaved, same host load)")
    for v in variants:
        med = statistics.median(times[v])
        print(f"  {v:<11} {med:6.3f} s   crash-safe / this = {ref / med:.3f}   "
              f"(min {min(times[v]):.3f}, max {max(times[v]):.3f})")


BASE: Path | None = None

if __name__ == "__main__":
    main()
