"""Throughput of many short runs: warm workers against a fresh process per run.

The study is ``configs/sweeps/seeds_f1.yaml`` (40 runs of 30 s on the net plant). Measured
in one run of this script, so that the host's speed cancels in the ratios:
  * 40 fresh ``tsnr run`` processes, one per run of the sweep (each run's resolved config
    written to a file of its own: the same physics), in blocks run between the sweeps;
  * ``tsnr sweep`` of the same 40 runs with ``--jobs 1`` and with ``--jobs 2`` (fresh
    output directories: nothing reused), alternated over ``--repeats``;
  * in a warm process, the time from the start of a run to the end of its first step;
  * the compiled kernels alone (replayed from recorded calls): the floor of a run's cost,
    and the ratio a sweep with no other per-run cost at all would reach;
  * everything but the kernels (the same runs with the kernels' recorded outputs handed
    back instead of computed), and what the 0.3x target asks of it in these minutes.

Each ``--jobs 1`` sweep is also set against the two blocks of fresh processes before and
after it (their time per run, times 40), and the median of those ratios is the one judged:
the host's speed drifts by tens of percent within minutes, and a sweep and the fresh runs
around it see the same minutes.

Targets (issue 14): sweep --jobs 1 <= 0.3 x the 40 fresh processes; --jobs 2 >= 1.7x
faster than --jobs 1; a warm run's start <= 50 ms.
Run from the repository root: ``python benchmarks/bench_launcher.py [--repeats N]``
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
TSNR = [sys.executable, "-m", "tsnr_cli.cli"]
SWEEP = REPO / "configs/sweeps/seeds_f1.yaml"


def timed(args, cwd, store=None) -> float:
    """Wall time of a fresh process; ``store``: its own empty run store (TSNR_STORE), so that
    a sweep computes its runs instead of copying them from an earlier one's."""
    env = {**os.environ, "TSNR_STORE": str(store)} if store is not None else None
    start = time.perf_counter()
    subprocess.run(args, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return time.perf_counter() - start


def warm_start_ms(specs, work: Path) -> list[float]:
    """Start of a run to the end of its first step, in this process after warm()."""
    from tsnr_cli.experiments.launcher import warm
    from tsnr_cli.experiments.run import execute

    warm()
    out = []
    for spec in specs:
        t0, first = time.perf_counter(), []

        def progress(k, total):
            if not first:
                first.append(time.perf_counter())

        execute(spec, work / "warm.h5", force=True, progress=progress)
        out.append((first[0] - t0) * 1e3)
    return out


def kernel_and_glue_ms(specs, work: Path) -> tuple[float, float]:
    """Median time per run of (1) the compiled kernels alone (the net plant's
    ``advance_grid`` and the DLMPC step ``fast_step``), replayed from the calls of real runs
    of ``specs``: the floor of a run's cost, with no loop, records or file around the
    kernels; and (2) everything else alone: the same runs again with each kernel call
    replaced by a stub that writes back the outputs recorded for it (the results are
    checked to come out the same), so the loop, records, file and set-up are timed
    without the kernels' noise."""
    import numpy as np

    from tsnr_cli.control import dlmpc_backends
    from tsnr_cli.experiments.run import execute
    from tsnr_cli.io.results import load_result
    from tsnr_cli.plants import net

    class Stand:
        """Stands in for a kernel module: ``record`` keeps each call of ``name`` (its
        arguments before, the arrays it changed and its return value); ``replay`` hands
        the recorded outputs back in order instead of computing."""

        def __init__(self, module, name, calls, replay=False):
            self._module, self._name, self._calls, self._replay, self._next = module, name, calls, replay, 0

        def __getattr__(self, attr):
            fn = getattr(self._module, attr)
            if attr != self._name:
                return fn
            if self._replay:
                def replay(*args):
                    _, _, changed, ret = self._calls[self._next]
                    self._next += 1
                    for i, value in changed:
                        args[i][...] = value
                    return ret
                return replay

            def record(*args):
                before = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
                ret = fn(*args)
                changed = [(i, a.copy()) for i, (a, b) in enumerate(zip(args, before))
                           if isinstance(a, np.ndarray) and not np.array_equal(a, b, equal_nan=True)]
                self._calls.append((fn, before, changed, ret))
                return ret
            return record

    def execute_with(spec, path, calls, replay):
        saved = net.net_kernel, dlmpc_backends.kern
        net.net_kernel = Stand(saved[0], "advance_grid", calls["advance_grid"], replay)
        dlmpc_backends.kern = Stand(saved[1], "fast_step", calls["fast_step"], replay)
        try:
            start = time.perf_counter()
            execute(spec, path, force=True)
            return time.perf_counter() - start
        finally:
            net.net_kernel, dlmpc_backends.kern = saved

    kernels, glue = [], []
    for spec in specs:
        calls = {"advance_grid": [], "fast_step": []}
        execute_with(spec, work / "kernels.h5", calls, replay=False)
        total = 0.0
        for fn, args, _, _ in calls["advance_grid"] + calls["fast_step"]:
            fresh = [a.copy() if isinstance(a, np.ndarray) else a for a in args]  # the kernels write in place
            start = time.perf_counter()
            fn(*fresh)
            total += time.perf_counter() - start
        kernels.append(total * 1e3)
        glue.append(execute_with(spec, work / "glue.h5", calls, replay=True) * 1e3)
        computed, replayed = (load_result(work / name).data["state"] for name in ("kernels.h5", "glue.h5"))
        if not np.array_equal(computed, replayed):
            raise RuntimeError("the run with replayed kernels differs from the computed one")
    return statistics.median(kernels), statistics.median(glue)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    from tsnr_cli.config.loading import dump_config, load_study

    specs = load_study(SWEEP)
    work = Path(tempfile.mkdtemp(prefix="tsnr-bench-launcher-"))
    try:
        timed(TSNR + ["sweep", str(SWEEP), "-q", "--jobs", "2", "--out", str(work / "warmup")], work,
              work / "store-warmup")  # kernels cached
        configs = []
        for n, spec in enumerate(specs):
            path = work / f"run-{n}.yaml"
            path.write_text(dump_config(spec.config))
            configs.append(path)
        # the fresh processes run in blocks between the sweeps, so that both see the host's
        # speed over the same minutes (it drifts by tens of percent on a shared machine)
        blocks = [configs[b::2 * args.repeats] for b in range(2 * args.repeats)]
        block_s, j1, j2 = [], [], []
        for r in range(args.repeats):
            for b, (jobs, times) in enumerate(((1, j1), (2, j2))):
                start = time.perf_counter()
                for path in blocks[2 * r + b]:
                    subprocess.run(TSNR + ["run", str(path), "-q", "-o", str(work / f"fresh-{path.stem}.h5")], cwd=work,
                                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                block_s.append(time.perf_counter() - start)
                times.append(timed(TSNR + ["sweep", str(SWEEP), "-q", "--jobs", str(jobs),
                                           "--out", str(work / f"sweep-{jobs}-{r}")], work, work / f"store-{jobs}-{r}"))
        fresh = sum(block_s)
        print(f"{len(specs)} fresh tsnr run processes        {fresh:8.2f} s ({fresh / len(specs) * 1e3:.0f} ms per run, "
              f"in {len(blocks)} blocks between the sweeps)")
        m1, m2 = statistics.median(j1), statistics.median(j2)
        print(f"tsnr sweep --jobs 1 (median of {args.repeats})        {m1:8.2f} s   runs: {', '.join(f'{t:.2f}' for t in j1)}")
        print(f"tsnr sweep --jobs 2 (median of {args.repeats})        {m2:8.2f} s   runs: {', '.join(f'{t:.2f}' for t in j2)}")
        print(f"ratio sweep --jobs 1 / fresh processes    {m1 / fresh:8.3f}   (median sweep over all 40 fresh runs)")
        # each --jobs 1 sweep against the two fresh blocks on either side of it (the minutes
        # around it), scaled to 40 runs: the host's drift between repeats cancels
        bracket = [j1[r] / ((block_s[2 * r] + block_s[2 * r + 1])
                            / (len(blocks[2 * r]) + len(blocks[2 * r + 1])) * len(specs)) for r in range(args.repeats)]
        print(f"ratio, each sweep against the fresh runs around it  {statistics.median(bracket):8.3f}   "
              f"(target <= 0.3; per repeat: {', '.join(f'{x:.3f}' for x in bracket)})")
        print(f"speed-up --jobs 2 over --jobs 1           {m1 / m2:8.3f}x  (target >= 1.7)")
        k_ms, g_ms = kernel_and_glue_ms(specs[:5], work)
        start_ms = (fresh - m1) / len(specs) * 1e3  # what a fresh process adds to each run
        print(f"compiled kernels alone, per run (replayed) {k_ms:8.1f} ms: a sweep paying nothing but the kernels"
              f" would take {k_ms / (start_ms + k_ms):.3f}x the fresh processes")
        print(f"everything but the kernels, per run       {g_ms:8.1f} ms (warm process, kernels replayed)")
        # what the target asks, per run, of these minutes: a cut in the runs themselves also
        # shortens every fresh process, one in the sweep alone (index, run store) does not
        sweep_run, fresh_run = m1 / len(specs) * 1e3, fresh / len(specs) * 1e3
        if sweep_run > 0.3 * fresh_run:
            print(f"0.3x would take, per run                  {(sweep_run - 0.3 * fresh_run) / 0.7:8.1f} ms less in "
                  f"every run, or {sweep_run - 0.3 * fresh_run:.1f} ms less in the sweep alone")
        ms = warm_start_ms(specs[:10], work)
        print(f"warm run, start to end of first step      median {statistics.median(ms):.1f} ms, max {max(ms):.1f} ms"
              " (target <= 50 ms)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
