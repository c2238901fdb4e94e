"""Compile tsnr's numba kernels on a fresh install: part of them in a second process.

numba compiles a kernel on its first call and caches the result in files next to the
sources, where any later process loads it. ``pip install .`` runs :func:`warm_up` while it
builds the wheel (:mod:`tsnr_cli.build_hook`), so a plain install brings the cache along;
an editable install, another CPU or numba version, or a read-only site-packages leave the
first ``tsnr run`` of the net plant to compile, which is most of its time, on one core. :class:`BackgroundCompile`
hands the kernels of :data:`HELPER_KERNELS` that the run will need and that are not yet
cached to a second process (``python -m tsnr_cli.kernel_compile NAME ...``) while the run
compiles the controller's own kernels; a run about to compile one of those kernels itself
first waits for the helper to report it, and then loads it from the cache.

The helper knows no scenario, so it compiles each kernel for the one signature a run uses,
declared in :func:`signatures` (every array C-contiguous).
``tests/unit/test_kernel_compile.py`` checks after a real run that each kernel has exactly
that one specialisation, so a changed argument type shows up there rather than as a
silent second compile.
"""

from __future__ import annotations

import functools
import importlib
import subprocess
import sys

#: kernels compiled in the helper process: the interior-point solver (the largest single
#: kernel, which the DLMPC step links in) and the net plant's kernels
HELPER_KERNELS = ("conic_ipm.solve", "net_kernel.advance_grid", "net_kernel.element_state")

#: compiled by this process in :func:`warm_up`, in the order a run calls them
MAIN_KERNELS = ("base.rollout_into", "dlmpc_kernels.fast_step", "disturbances.continuous_accel")

#: where each kernel lives, imported on first use (``tests/unit/test_layers.py`` reads these
#: names: this module sits in the layer above model/, plants/ and control/)
_MODULES = {"conic_ipm": "tsnr_cli.control.conic_ipm", "net_kernel": "tsnr_cli.plants.net_kernel",
            "dlmpc_kernels": "tsnr_cli.control.dlmpc_kernels", "base": "tsnr_cli.control.base",
            "disturbances": "tsnr_cli.model.disturbances"}


@functools.cache
def signatures() -> dict:
    """Kernel name (``module.function``) -> the argument types of its one specialisation.

    The kernels a run calls from Python, and the solver, which the DLMPC step calls.
    """
    from numba.core import types

    f8, i8, b1, u4 = types.float64, types.int64, types.boolean, types.uint32

    def arr(dtype, ndim=1):
        return types.Array(dtype, ndim, "C")

    v, m, t3 = arr(f8), arr(f8, 2), arr(f8, 3)
    return {
        "conic_ipm.solve": (m, v, v, v, arr(b1), arr(b1), m, v, m, v, arr(i8), v, f8, i8, v, v),
        "net_kernel.advance_grid": (f8, f8, i8, m, m, v, i8, i8, v, v, v, v, v, v, arr(u4), arr(u4), v, v, v,
                                    arr(u4), arr(u4), f8, v, m, b1, m, m, m, m, b1, m, m),
        "net_kernel.element_state": (m, m, arr(i8), arr(i8), v, v, v, v, v),
        "dlmpc_kernels.fast_step": (v, arr(i8), v, v, v, v, m, m, t3, m, m, m, v, arr(b1), arr(b1), arr(i8)),
        "base.rollout_into": (m, m, m, f8, v, v, v, m, m, b1, v, m, m),
        "disturbances.continuous_accel": (f8, m, m, m, m),
    }


def dispatcher(name: str):
    """The numba dispatcher of kernel ``module.function``."""
    module, func = name.split(".")
    return getattr(importlib.import_module(_MODULES[module]), func)


def is_cached(name: str) -> bool:
    """Whether numba's cache holds kernel ``name`` for its signature and this CPU, current
    for the kernel sources (:mod:`tsnr_cli.kernel_cache` drops stale entries on import)."""
    disp = dispatcher(name)
    cache = getattr(disp, "_cache", None)
    index = getattr(cache, "_cache_file", None)
    if index is None:
        return False  # caching unavailable (or numba's JIT disabled)
    sig = signatures()[name]
    if sig in disp.overloads:
        return True
    key = cache._index_key(sig, disp.targetctx.codegen())
    return key in index._load_index()


def compile_kernel(name: str) -> None:
    """Compile kernel ``name`` for its declared signature (or load it from the cache)."""
    dispatcher(name).compile(signatures()[name])


class BackgroundCompile:
    """Compile ``names`` (those not cached yet) in a helper process; until :meth:`close`,
    this process waits for the helper before compiling any of them itself."""

    def __init__(self, names):
        self.pending = [n for n in names if not is_cached(n)]
        self.done: set[str] = set()
        self.proc = None
        self._hooked = []
        if not self.pending:
            return
        self.proc = subprocess.Popen([sys.executable, "-m", __name__, *self.pending], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
        for name in self.pending:
            disp = dispatcher(name)
            compile_here = disp.compile

            def compile_after_helper(sig, name=name, compile_here=compile_here):
                self.wait_for(name)
                return compile_here(sig)

            # numba calls ``self.compile`` both for calls from Python and while typing a
            # caller; an instance attribute takes precedence over the class's method
            disp.compile = compile_after_helper
            self._hooked.append(disp)

    def wait_for(self, name: str) -> None:
        """Block until the helper has compiled ``name``, or has ended (then compile here)."""
        while self.proc is not None and name in self.pending and name not in self.done:
            line = self.proc.stdout.readline()
            if not line:
                self.proc.wait()
                self.pending = []
                break
            self.done.add(line.strip())

    def close(self) -> None:
        """Stop waiting for the helper; end it if it is still compiling."""
        for disp in self._hooked:
            del disp.compile
        self._hooked = []
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
            self.proc.wait()
            self.proc.stdout.close()
            self.proc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def warm_up(report=None) -> None:
    """Compile (or load) every kernel of :func:`signatures`, the helper's share in parallel;
    ``report(name)`` is called as each one is ready."""
    with BackgroundCompile(HELPER_KERNELS):
        for name in MAIN_KERNELS + HELPER_KERNELS:
            compile_kernel(name)  # a helper kernel: loaded once the helper has cached it
            if report is not None:
                report(name)


#: wall time of the first compile of a net run's kernels where the install did not bring
#: them (editable installs, another numba or CPU): 28-37 s on a quiet host, 62-80 s on a busy
#: one (benchmarks/bench_first_run.py, README "Speed")
FIRST_COMPILE_S = (30, 80)


def first_compile_hint() -> str:
    """What a run says while it compiles the kernels."""
    lo, hi = FIRST_COMPILE_S
    return (f"compiling numba kernels (once for this install: usually {lo}-{hi} s; "
            "`tsnr warmup` does it ahead)")


def cache_status() -> tuple[list[str], int, str | None]:
    """(the declared kernels not cached, how many are declared, where their caches are: each
    kernel module's ``__pycache__``, as ``.../tsnr_cli/{control,model,plants}/__pycache__``
    when they share a package; it named the first one's alone)."""
    import os

    names = list(signatures())
    paths = sorted({p for p in (getattr(getattr(dispatcher(n), "_cache", None), "_cache_path", None) for n in names) if p})
    where = None
    if len(paths) == 1:
        where = paths[0]
    elif paths:
        parents = {os.path.dirname(os.path.dirname(p)) for p in paths}
        tails = sorted({os.path.basename(os.path.dirname(p)) for p in paths})
        leaf = {os.path.basename(p) for p in paths}
        where = (f"{parents.pop()}/{{{','.join(tails)}}}/{leaf.pop()}" if len(parents) == 1 and len(leaf) == 1
                 else ", ".join(paths))
    return [n for n in names if not is_cached(n)], len(names), where


def main(names) -> None:
    """The helper: compile each kernel in turn and report its name on stdout."""
    for name in names:
        compile_kernel(name)
        print(name, flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
