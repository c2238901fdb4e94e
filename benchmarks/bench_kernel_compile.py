"""Compile time of tsnr's numba kernels on an empty cache, this working tree against a commit.

Each round compiles every kernel of :func:`tsnr_cli.kernel_compile.signatures`, in its
declared order, in a fresh process with a fresh ``NUMBA_CACHE_DIR`` (nothing cached, no
helper process), once for the commit ``--before`` (default ``main``, exported with ``git
archive`` and put first on ``PYTHONPATH``) and once for the working tree, alternating so
that the host's load hits both alike. Prints per variant the median wall and CPU time of
each kernel (a kernel's time includes the callees it compiles first) and of the whole
set, and the ratio after / before of the medians. CPU time is the steadier of the two on
a shared host (numba compiles on one thread).

Run from the repository root: ``python benchmarks/bench_kernel_compile.py [--before main] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: run in the child: compile each kernel, report {name: [wall s, cpu s]} as JSON
CHILD = """
import json, time
from tsnr_cli import kernel_compile as k
out = {}
for name in k.signatures():
    t, c = time.perf_counter(), time.process_time()
    k.compile_kernel(name)
    out[name] = [time.perf_counter() - t, time.process_time() - c]
print(json.dumps(out))
"""


def compile_once(pythonpath: str | None) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        if pythonpath:
            env["PYTHONPATH"] = pythonpath
        proc = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=tempfile.gettempdir(),
                              capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="main", help="git commit to compare with (default main)")
    ap.add_argument("--rounds", type=int, default=3, help="compiles per variant (default 3)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tree:
        archive = subprocess.run(["git", "archive", args.before, "tsnr_cli"], cwd=ROOT, capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", tree], input=archive, check=True)
        variants = {f"before ({args.before})": tree, "after (working tree)": str(ROOT)}
        runs = {name: [] for name in variants}
        for r in range(args.rounds):
            for name, path in variants.items():
                runs[name].append(compile_once(path))
                total = sum(v[1] for v in runs[name][-1].values())
                print(f"round {r + 1} {name}: {total:.1f} s CPU", flush=True)
    medians = {}
    for name, rounds in runs.items():
        kernels = list(rounds[0])
        medians[name] = {k: [statistics.median(r[k][i] for r in rounds) for i in (0, 1)] for k in kernels}
        medians[name]["total"] = [statistics.median(sum(v[i] for v in r.values()) for r in rounds) for i in (0, 1)]
    before, after = medians.values()
    print(f"\nmedians of {args.rounds} rounds, wall / CPU [s]")
    print(f"{'kernel':34s} {'before':>13s} {'after':>13s}  ratio (CPU)")
    for k in before:
        print(f"{k:34s} {before[k][0]:6.1f}/{before[k][1]:5.1f} {after[k][0]:6.1f}/{after[k][1]:5.1f}  "
              f"{after[k][1] / max(before[k][1], 1e-9):.2f}")


if __name__ == "__main__":
    main()
