"""Keep numba's on-disk cache of tsnr's kernels consistent across modules.

Numba keys each cached kernel on its own source file only: "changes in symbols defined in
another file are not detected" (numba's notes on caching). tsnr's kernels call and inline
each other across modules (the net kernels inline the disturbance of ``disturbances.py``,
the DLMPC step inlines ``conic_ipm`` and ``controllers.base``), so after an edit, or a
``git pull`` of an editable install, a kernel could silently keep running another file's
old code. Each kernel module therefore calls :func:`drop_if_stale` right after defining
its kernels, before any is called: when the fingerprint of all kernel sources differs from
the one recorded next to that module's cache, the module's cache entries are dropped and
numba compiles them again (once).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

#: every module with numba kernels, relative to the package (a kernel may use any of them)
KERNEL_MODULES = ("kernel_helpers.py", "model/disturbances.py", "plants/net_kernel.py", "control/base.py",
                  "control/conic_ipm.py", "control/dlmpc_kernels.py")


@functools.cache
def fingerprint() -> str:
    """SHA-256 of the sources of :data:`KERNEL_MODULES`."""
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for rel in KERNEL_MODULES:
        digest.update((root / rel).read_bytes())
    return digest.hexdigest()


def drop_if_stale(namespace: dict) -> None:
    """Drop the cache entries of the cached numba dispatchers in ``namespace`` (a module's
    ``globals()``) unless their cache directory records the current :func:`fingerprint`
    for this module; then record it."""
    from numba.core.dispatcher import Dispatcher

    module = namespace.get("__name__", "")
    own = [obj for obj in namespace.values()
           if isinstance(obj, Dispatcher) and obj.py_func.__module__ == module and obj._cache is not None]
    paths = {getattr(d._cache, "_cache_path", None) for d in own} - {None}
    for path in paths:
        stamp = Path(path) / f"{module}.kernel-sources"
        try:
            if stamp.read_text() == fingerprint():
                continue
        except OSError:
            pass
        for d in own:
            if getattr(d._cache, "_cache_path", None) == path:
                d._cache.flush()
                _remove_data_files(d._cache)
        try:
            stamp.write_text(fingerprint())
        except OSError:
            pass  # numba cannot cache there either


def _remove_data_files(cache) -> None:
    """Delete the compiled-code files of a flushed cache. numba writes a new index entry
    before the code file it names, and file names are reused from 1: while an old file is
    still there, a process reading the cache in between (a pool worker starting at the same
    time) would load the old code without any check."""
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    if index is None:
        return
    index = Path(index)
    for data in index.parent.glob(f"{index.stem}.*.nbc"):
        try:
            data.unlink()
        except OSError:
            pass
