"""Wall time of `tsnr audit --quick` (the issue's bound: 15 minutes with the default file on
this 2-core machine), cold (an empty run store: every run computed) and warm (the same
audit again: every run copied from the store, what a second audit or `reproduce` pays).

Prints the run counts the audit reports, both wall times, their ratio and the load average
before and after, since the machine is shared. Run from the repository root:
``python benchmarks/bench_audit.py [AUDIT.yaml] [--jobs N]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TSNR = [sys.executable, "-m", "tsnr_cli.cli"]


def audit(file: Path, out: Path, store: Path, jobs: int) -> tuple[float, dict]:
    env = {**os.environ, "TSNR_STORE": str(store)}
    out.mkdir()
    start = time.perf_counter()
    subprocess.run([*TSNR, "audit", str(file), "--quick", "--jobs", str(jobs), "--out", str(out / "audit"),
                    "--html", str(out / "audit.html"), "--configs", str(REPO / "configs" / "paper")],
                   cwd=out, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start, json.loads((out / "audit" / "audit.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", type=Path, default=REPO / "configs" / "paper" / "audit.yaml")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="tsnr-bench-audit-") as tmp:
        store = Path(tmp) / "store"
        load0 = os.getloadavg()
        cold, doc = audit(args.file.resolve(), Path(tmp) / "cold", store, args.jobs)
        # another output directory: its runs come from the store, as for another command
        warm, again = audit(args.file.resolve(), Path(tmp) / "warm", store, args.jobs)
        load1 = os.getloadavg()
    print(f"tsnr audit --quick --jobs {args.jobs} {args.file.name}: {doc['runs']} distinct runs")
    print(f"  cold (empty run store, {doc['computed']} computed): {cold:.1f} s")
    print(f"  warm (a new --out, {again['computed']} computed, the rest copied from the store): {warm:.1f} s  ({cold / warm:.1f}x faster)")
    print(f"  load average before / after: {load0[0]:.1f} / {load1[0]:.1f} (1 min)")


if __name__ == "__main__":
    main()
