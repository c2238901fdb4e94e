"""The first ``tsnr run configs/f3.yaml`` after a plain ``pip install .`` against the next ones.

For each variant (``--before REF``, default ``main``, the working tree's ``HEAD``, and
``HEAD`` installed editable, ``pip install -e .``) the script clones the commit (a clean
checkout: no caches, no build files), makes a fresh virtual environment and times the
install there (non-editable: the package, and numba's cache next to it, live in the venv's
site-packages; editable: in the clone), then records what ``tsnr --version`` says right
after it, then times, interleaving the variants so that the host's load hits all alike: the
first run (numba compiles the kernels unless the install brought them), then ``--warm``
more runs (the kernels cached). pip's download cache serves every install (warm: each
variant's packages were fetched before). With ``--rounds`` > 1 the cache files are deleted
from the installed package and the first run repeated. Prints per variant the install
time, the first run, the median warm run and their ratio (the target is <= 4), the CPU time
of the first run (the helper process included), where numba put its cache and what
``tsnr --version`` said after the install, and writes the numbers to
benchmarks/out/first_run.json.

Run from the repository root:
``python benchmarks/bench_first_run.py [--before main] [--warm 3] [--rounds 1] [--no-editable]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def export(ref: str, dest: Path) -> str:
    """A clean clone of this repository at commit ``ref`` in ``dest`` (as a user's checkout:
    no caches, no build files); returns the commit hash."""
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", ref], capture_output=True, text=True,
                            check=True).stdout.strip()
    subprocess.run(["git", "clone", "-q", "--shared", "--no-checkout", str(REPO), str(dest)], check=True)
    subprocess.run(["git", "-C", str(dest), "checkout", "-q", commit], check=True)
    return commit


def install(src: Path, venv: Path, editable: bool) -> tuple[Path, float]:
    """A fresh venv with ``pip install .`` (or ``-e .``) of ``src``; returns its ``tsnr`` script
    and the wall time of that install."""
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = venv / "bin" / "pip"
    subprocess.run([str(pip), "install", "-q", "--upgrade", "pip"], check=True)
    start = time.perf_counter()
    subprocess.run([str(pip), "install", "-q", *(["-e"] if editable else []), "."], cwd=src, check=True,
                   env=_env())
    return venv / "bin" / "tsnr", time.perf_counter() - start


def package_dir(tsnr: Path) -> Path:
    """Where the installed ``tsnr_cli`` is imported from (site-packages, or the clone when editable)."""
    python = tsnr.parent / "python"
    out = subprocess.run([str(python), "-c", "import tsnr_cli; print(tsnr_cli.__file__)"], capture_output=True,
                         text=True, check=True, cwd="/").stdout
    return Path(out.strip()).parent


def clear_kernel_cache(package: Path) -> int:
    """Delete numba's cache files (and the freshness stamps) of the installed package."""
    files = [p for pattern in ("*.nbi", "*.nbc", "*.kernel-sources") for p in package.rglob(pattern)]
    for p in files:
        p.unlink()
    return len(files)


def timed_run(tsnr: Path, workdir: Path) -> tuple[float, float]:
    """Wall and CPU time (children included) of one ``tsnr run configs/f3.yaml``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([str(tsnr), "run", "configs/f3.yaml", "-o", "out.h5", "--force", "-q"], cwd=workdir,
                   check=True, capture_output=True, env=_env())
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _env() -> dict:
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)  # numba's default: next to the installed sources
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="main", help="git ref of the 'before' variant")
    ap.add_argument("--after", default="HEAD", help="git ref of the 'after' variant")
    ap.add_argument("--warm", type=int, default=3, help="warm runs after each first run")
    ap.add_argument("--rounds", type=int, default=1, help="first runs per variant (cache deleted in between)")
    ap.add_argument("--no-editable", action="store_true", help="leave out the editable install of 'after'")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="tsnr-first-run-"))
    plan = [("before", args.before, False), ("after", args.after, False)]
    if not args.no_editable:
        plan.append(("after-editable", args.after, True))
    variants = {}
    try:
        for label, ref, editable in plan:
            src = root / label / "src"
            commit = export(ref, src)
            tsnr, install_s = install(src, root / label / "venv", editable)
            work = root / label / "work"
            shutil.copytree(src / "configs", work / "configs")
            version = subprocess.run([str(tsnr), "--version"], capture_output=True, text=True, env=_env(),
                                     cwd=work).stdout.strip()
            variants[label] = {"ref": ref, "commit": commit, "editable": editable, "tsnr": tsnr,
                               "package": package_dir(tsnr), "work": work, "install_s": install_s,
                               "version": version, "first": [], "first_cpu": [], "warm": []}
            print(f"{label}: {ref} = {commit[:10]} installed{' editable' if editable else ''} in "
                  f"{install_s:.1f} s ({root / label / 'venv'})", flush=True)
        for rnd in range(args.rounds):
            for v in variants.values():
                if rnd > 0:
                    clear_kernel_cache(v["package"])
                wall, cpu = timed_run(v["tsnr"], v["work"])
                v["first"].append(wall)
                v["first_cpu"].append(cpu)
            for _ in range(args.warm):
                for v in variants.values():
                    v["warm"].append(timed_run(v["tsnr"], v["work"])[0])
        out = {}
        for label, v in variants.items():
            first, warm = statistics.median(v["first"]), statistics.median(v["warm"])
            caches = sorted({str(p.parent.relative_to(v["package"].parent)) for p in v["package"].rglob("*.nbi")})
            out[label] = {"ref": v["ref"], "commit": v["commit"], "editable": v["editable"],
                          "install_s": v["install_s"], "version_after_install": v["version"],
                          "first_s": v["first"], "first_cpu_s": v["first_cpu"], "warm_s": v["warm"],
                          "ratio": first / warm, "cache_dirs": caches}
            print(f"\n{label} ({v['ref']}, {v['commit'][:10]}): install {v['install_s']:.1f} s, first run "
                  f"{first:.1f} s (CPU {statistics.median(v['first_cpu']):.1f} s), warm median {warm:.2f} s, "
                  f"ratio {first / warm:.1f} (target <= 4)")
            print(f"  first runs {', '.join(f'{t:.1f}' for t in v['first'])} s; warm "
                  f"{', '.join(f'{t:.2f}' for t in v['warm'])} s")
            print(f"  numba cache under {v['package'].parent}: {', '.join(caches) or 'none'}")
            print("  tsnr --version right after the install:\n    " + v["version"].replace("\n", "\n    "))
        b, a = out["before"], out["after"]
        print(f"\ninstall {b['install_s']:.1f} -> {a['install_s']:.1f} s, first run "
              f"{statistics.median(b['first_s']):.1f} -> {statistics.median(a['first_s']):.1f} s, "
              f"warm {statistics.median(b['warm_s']):.2f} -> {statistics.median(a['warm_s']):.2f} s, "
              f"ratio {b['ratio']:.1f} -> {a['ratio']:.1f}")
        dest = REPO / "benchmarks" / "out"
        dest.mkdir(exist_ok=True)
        (dest / "first_run.json").write_text(json.dumps(out, indent=2) + "\n")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
