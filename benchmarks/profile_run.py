"""Where the time of ``tsnr run configs/f3.yaml`` goes, stage by stage (no profiler overhead).

Runs the config in this process the way ``tsnr run`` does (``runner.execute``: scenario,
HDF5 writer, closed loop) with wall-clock timers wrapped around the stages that matter:
the plant, the controllers (and inside them the compiled solver call), the observer, the
neighbour trajectories and the HDF5 writes. Imports are timed before anything runs; the
rest of the loop (records, Lyapunov value, auxiliary inputs) is what is left of the loop
time. Prints the median over repeats of every stage, and the wall time of the same run as a
fresh ``tsnr run`` process for comparison. Run once before timing so that numba's cache is
warm (the script does a warm-up run itself).

Run from the repository root: ``python benchmarks/profile_run.py [config] [--repeats N]``
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

t_import = time.perf_counter()
import tsnr_cli.cli  # noqa: E402,F401  (what the command imports before it runs)
from tsnr_cli.experiments import run as runner
from tsnr_cli.io import results as store
from tsnr_cli.sim import loop as simulate  # noqa: E402
from tsnr_cli.config.loading import load_study  # noqa: E402
from tsnr_cli.control import dlmpc, dlmpc_kernels  # noqa: E402
from tsnr_cli.model.observer import Observer  # noqa: E402
from tsnr_cli.plants.net import NetPlant  # noqa: E402

IMPORT_S = time.perf_counter() - t_import


def _timed(owner, name, bucket, totals):
    """Replace ``owner.name`` by a wrapper that adds its wall time to ``totals[bucket]``."""
    inner = getattr(owner, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[bucket] += time.perf_counter() - start

    setattr(owner, name, wrapper)
    return inner


def profile_once(config: Path, out: Path) -> dict[str, float]:
    totals: dict[str, float] = defaultdict(float)
    patches = [
        (NetPlant, "step", "plant"),
        (dlmpc.DLMPCController, "compute", "controllers"),
        (dlmpc_kernels, "fast_step", "controllers: compiled solver call"),
        (Observer, "correction", "observer"),
        (Observer, "update", "observer"),
        (simulate, "_neighbour_trajs", "neighbour trajectories"),
        (simulate, "_warm_up", "kernel warm-up (numba cache load)"),
        (store.RunWriter, "append", "HDF5 writes"),
        (simulate, "build_scenario", "build scenario"),
        (simulate, "run_loop", "loop"),
    ]
    # dlmpc calls kern.fast_step through the module, so patching the module attribute counts it
    originals = [(owner, name, _timed(owner, name, bucket, totals)) for owner, name, bucket in patches]
    try:
        start = time.perf_counter()
        spec = load_study(config, [])[0]
        totals["load config"] = time.perf_counter() - start
        start = time.perf_counter()
        runner.execute(spec, out, force=True)
        totals["execute"] = time.perf_counter() - start
    finally:
        for owner, name, inner in originals:
            setattr(owner, name, inner)
    return dict(totals)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(REPO / "configs/f3.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="tsnr-profile-"))
    profile_once(Path(args.config), work / "warm.h5")
    runs = [profile_once(Path(args.config), work / f"r{r}.h5") for r in range(args.repeats)]
    med = {key: statistics.median(r.get(key, 0.0) for r in runs) for key in runs[0]}
    loop = med.pop("loop")
    execute = med.pop("execute")
    inside = ("plant", "controllers", "observer", "neighbour trajectories", "kernel warm-up (numba cache load)",
              "HDF5 writes")
    print(f"{args.config}: medians of {args.repeats} in-process runs [s]")
    print(f"  {'imports (tsnr_cli.cli and what a run loads)':44s} {IMPORT_S:7.3f}")
    print(f"  {'load config':44s} {med.pop('load config'):7.3f}")
    print(f"  {'build scenario':44s} {med.pop('build scenario'):7.3f}")
    for key in inside:
        print(f"  {key:44s} {med.get(key, 0.0):7.3f}")
        if key == "controllers":
            solver = med.get("controllers: compiled solver call", 0.0)
            print(f"  {'  of which the compiled solver call':44s} {solver:7.3f}")
            print(f"  {'  of which Python around it':44s} {med.get(key, 0.0) - solver:7.3f}")
    rest = loop - sum(med.get(k, 0.0) for k in inside if k != "HDF5 writes") - med.get("HDF5 writes", 0.0)
    print(f"  {'rest of the loop (records, Lyapunov, uhat)':44s} {rest:7.3f}")
    print(f"  {'execute() total':44s} {execute:7.3f}")
    cmd = [sys.executable, "-m", "tsnr_cli.cli", "run", args.config, "-o", str(work / "cli.h5"), "--force", "-q"]
    walls = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - start)
    print(f"  {'tsnr run as a fresh process (wall)':44s} {statistics.median(walls):7.3f}   "
          f"runs: {', '.join(f'{w:.3f}' for w in walls)}")


if __name__ == "__main__":
    main()
