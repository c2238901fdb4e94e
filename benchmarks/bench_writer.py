"""What the HDF5 writer costs per run, this code against the writer of an older commit.

The run is the first of ``configs/sweeps/seeds_f1.yaml`` (30 s on the net plant, the
sweep of issue 14). It is executed once to capture what ``RunWriter`` receives (attributes,
layout, static datasets, every record); then, in this process and alternating:

* ``writer``: the captured records replayed into ``RunWriter`` (``__init__``, every
  ``append``, a flush after sample 0, one half-way and one at ``close``: the three flushes a
  real run of about 0.8 s makes), this code against ``--base``'s ``io/results.py``;
* ``--e2e N``: ``execute()`` of the sweep's first N runs in this warm process, with this
  ``RunWriter`` and with the base's, alternating (the rest of the code is this checkout's,
  so the difference is the writer's alone): the run, the time spent in the writer, and the
  time from ``execute()`` to the first record (a warm run's start, target <= 50 ms).

Medians over ``--repeats``. Run from the repository root:
``python benchmarks/bench_writer.py [--base REV] [--repeats 41] [--e2e 20]``
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "configs/sweeps/seeds_f1.yaml"


def base_writer(rev: str):
    """``io/results.py`` at ``rev``, imported as a module of its own."""
    src = subprocess.run(["git", "show", f"{rev}:tsnr_cli/io/results.py"], cwd=REPO, check=True,
                         capture_output=True, text=True).stdout
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "base_results.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location("base_results", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # its dataclasses look themselves up there
        spec.loader.exec_module(mod)
    return mod


def capture(spec, out: Path):
    """Run ``spec`` once; return the writer's arguments and every record it was given."""
    import tsnr_cli.io.results as results
    from tsnr_cli.experiments.run import execute

    seen = {}
    real = results.RunWriter

    class Recording(real):
        def __init__(self, path, attrs, layout, static, **kw):
            seen.update(attrs=attrs, layout=layout, static=static, records=[])
            super().__init__(path, attrs, layout, static, **kw)

        def append(self, record, step=True):
            seen["records"].append(({k: v.copy() if hasattr(v, "copy") else v for k, v in record.items()}, step))
            super().append(record, step)

    results.RunWriter = Recording
    try:
        execute(spec, out, force=True)
    finally:
        results.RunWriter = real
    return seen


def replay(cls, path: Path, run: dict) -> dict:
    """Times (s) of one run's writing: init, appends and flushes, close."""
    t0 = time.perf_counter()
    w = cls(path, run["attrs"], run["layout"], run["static"], flush_interval_s=float("inf"))
    t1 = time.perf_counter()
    records = run["records"]
    half = len(records) // 2
    for i, (rec, step) in enumerate(records):
        w.append(rec, step)  # sample 0 is flushed at once (the writer's first flush)
        if i == half:
            w.flush()
    t2 = time.perf_counter()
    w.close(complete=True, status="complete", finished="now", wall_time_s=0.0)
    t3 = time.perf_counter()
    return {"init": t1 - t0, "append+flush": t2 - t1, "close": t3 - t2, "total": t3 - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="HEAD", help="git revision whose writer to compare with (default: the last "
                    "commit, against the working tree's changes)")
    ap.add_argument("--repeats", type=int, default=41)
    ap.add_argument("--e2e", type=int, default=0, metavar="N", help="also time execute() of N runs of the sweep")
    ap.add_argument("--dir", type=Path, help="where to write (default: a temporary directory)")
    opts = ap.parse_args()

    import tsnr_cli.io.results as results
    from tsnr_cli.config.loading import load_study

    writers = {"base": base_writer(opts.base).RunWriter, "this": results.RunWriter}
    specs = load_study(SWEEP)
    with tempfile.TemporaryDirectory(prefix="tsnr-bench-") as tmp:
        work = opts.dir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        measure(opts, writers, specs, work)


def measure(opts, writers: dict, specs: list, work: Path) -> None:
    import tsnr_cli.io.results as results
    from tsnr_cli.experiments.run import execute

    run = capture(specs[0], work / "capture.h5")
    print(f"run {specs[0].name}: {len(run['layout'])} run-axis datasets, {len(run['static'])} static, "
          f"{len(run['records'])} records; base = {opts.base}")

    times = {v: [] for v in writers}
    for rep in range(opts.repeats + 1):
        for v, cls in writers.items():
            t = replay(cls, work / f"{v}.h5", run)
            if rep:  # the first round warms h5py and the caches
                times[v].append(t)
    print(f"writer per run, median of {opts.repeats} (ms):")
    for v in writers:
        print(f"  {v:<5}" + "".join(f"  {part} {1e3 * statistics.median(t[part] for t in times[v]):6.2f}"
                                    for part in ("init", "append+flush", "close", "total")))

    if opts.e2e:
        e2e = {v: {"run": [], "writer": [], "first record": []} for v in writers}
        for i, spec in enumerate(specs[: opts.e2e + 1]):
            for v, cls in writers.items():  # alternating, on the same run
                acc = {"writer": 0.0}
                results.RunWriter = timed(cls, acc)
                acc["t0"] = time.perf_counter()
                try:
                    execute(spec, work / f"e2e-{v}.h5", force=True)
                finally:
                    results.RunWriter = writers["this"]
                if i:  # the first run warms this process
                    e2e[v]["run"].append(time.perf_counter() - acc["t0"])
                    e2e[v]["writer"].append(acc["writer"])
                    e2e[v]["first record"].append(acc["first record"])
        print(f"execute() in a warm process, median of {opts.e2e} runs of {SWEEP.name} (ms):")
        for v in writers:
            print(f"  {v:<5}" + "".join(f"  {part} {1e3 * statistics.median(t):7.1f}" for part, t in e2e[v].items()))


def timed(cls, acc: dict):
    """``cls`` adding the time spent in it to ``acc["writer"]`` and noting when the first record
    came (from ``acc["t0"]``: a warm run's start)."""

    class Timed(cls):
        def __init__(self, *args, **kwargs):
            t = time.perf_counter()
            super().__init__(*args, **kwargs)
            acc["writer"] += time.perf_counter() - t

        def append(self, record, step=True):
            t = time.perf_counter()
            acc.setdefault("first record", t - acc["t0"])
            super().append(record, step)
            acc["writer"] += time.perf_counter() - t

        def close(self, **attrs):
            t = time.perf_counter()
            super().close(**attrs)
            acc["writer"] += time.perf_counter() - t

    return Timed

if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    main()
