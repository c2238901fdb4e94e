"""setuptools' ``build_py`` for tsnr (``[tool.setuptools] cmdclass`` in pyproject.toml): the
built package records its git commit and already holds numba's cache of the kernels.

numba stamps a cached kernel with a SHA-256 of its source file's content and keys it on
the signature, the CPU, the function's bytecode and numba's version (numba/core/caching.py),
not on the file's path or time: the cache that the build writes next to the sources in
``build_lib`` is valid where pip copies those files, for the same CPU and numba version.
Elsewhere numba finds no entry and compiles on first use as without it.

setuptools loads this file on its own (not as part of the package), so it imports nothing
from tsnr_cli: the compile runs ``kernel_compile.warm_up`` in a subprocess whose path
starts at ``build_lib``. Editable installs are left out (their kernels compile on first use,
or with ``tsnr warmup``); ``TSNR_BUILD_KERNELS=0`` leaves the cache out of a wheel meant for
other machines. A failed compile leaves the build working, with a warning.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from setuptools.command.build_py import build_py

#: set to 0 to build without the compiled kernels (a wheel for other CPUs or numba versions)
OPT_OUT = "TSNR_BUILD_KERNELS"

#: what the compile subprocess runs: every declared kernel, a helper process compiling in parallel
COMPILE = "from tsnr_cli.kernel_compile import warm_up; warm_up()"

REPO = Path(__file__).resolve().parents[1]


class BuildPy(build_py):
    """``build_py``, then the commit and (unless editable or opted out) the compiled kernels."""

    def run(self):
        super().run()
        package = Path(self.build_lib) / "tsnr_cli"
        record_commit(package)
        if getattr(self, "editable_mode", False):
            return
        # setuptools copies the checkout's __pycache__ directories (namespace packages to it),
        # with whatever numba cached there for this machine: the wheel holds only what the
        # build compiles, and nothing with TSNR_BUILD_KERNELS=0
        for cache in sorted(package.rglob("__pycache__"), reverse=True):
            shutil.rmtree(cache, ignore_errors=True)
        if os.environ.get(OPT_OUT, "1").strip() == "0":
            _say(f"{OPT_OUT}=0, the wheel holds no compiled kernels")
            return
        start = time.perf_counter()
        problem = compile_kernels(Path(self.build_lib))
        if problem:
            _say(f"warning: compiling the numba kernels into the build failed ({problem}); "
                 "they compile on first use instead")
        else:
            _say(f"numba kernels compiled into the build in {time.perf_counter() - start:.0f} s")


def _say(line: str) -> None:
    # stderr, not setuptools' log: its levels changed between versions (pip shows it with -v)
    print(f"tsnr build: {line}", file=sys.stderr, flush=True)


def record_commit(package: Path) -> None:
    """Write the checkout's commit to ``package/BUILD_COMMIT`` for ``tsnr --version`` (an
    installed wheel has no git history); nothing when there is no git checkout."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                cwd=REPO).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""  # no git: --version then says the commit is unknown
    if commit:
        package.mkdir(parents=True, exist_ok=True)
        (package / "BUILD_COMMIT").write_text(commit + "\n")


def compile_kernels(build_lib: Path) -> str | None:
    """Compile every kernel of the package in ``build_lib`` so that numba's cache (and
    kernel_cache's freshness stamps) land in its ``__pycache__`` directories; returns what
    went wrong, or None."""
    env = dict(os.environ)
    # pip's isolated build environment reaches its packages (numba) through PYTHONPATH: keep it
    env["PYTHONPATH"] = os.pathsep.join([str(build_lib)] + [p for p in [env.get("PYTHONPATH")] if p])
    env.pop("NUMBA_CACHE_DIR", None)       # the cache goes next to the sources, not elsewhere
    env["PYTHONDONTWRITEBYTECODE"] = "1"   # pip byte-compiles at install; only numba's files here
    try:
        # cwd: ``python -c`` puts it first on the path, ahead of the source tree
        done = subprocess.run([sys.executable, "-c", COMPILE], cwd=build_lib, env=env, capture_output=True,
                              text=True, timeout=1800, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        return str(exc)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        return lines[-1] if lines else f"exit status {done.returncode}"
    return None
