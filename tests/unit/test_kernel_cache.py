"""numba keys a cached kernel on its own file only; kernel_cache drops a module's entries when
any kernel source changed (a kernel inlined from another file would otherwise stay old)."""

import importlib.util
import sys

from tsnr_cli import kernel_cache

SOURCE = '''
from numba import njit

@njit(cache=True)
def plus_one(x):
    return x + 1
'''


def _load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_entries_are_dropped_once_when_the_kernel_sources_change(tmp_path, monkeypatch):
    (tmp_path / "kmod.py").write_text(SOURCE)
    mod = _load(tmp_path / "kmod.py", "kmod")
    assert mod.plus_one(1) == 2                     # compiled and written to the cache
    cache_file = mod.plus_one._cache._cache_file
    assert cache_file._load_index()                 # one overload recorded

    code_files = list((tmp_path / "__pycache__").glob("kmod.plus_one-*.nbc"))
    assert code_files
    kernel_cache.drop_if_stale(vars(mod))           # no stamp yet: dropped, stamp written
    stamp = tmp_path / "__pycache__" / "kmod.kernel-sources"
    assert not cache_file._load_index()
    assert not any(f.exists() for f in code_files)  # no old code left for a reader to load
    assert stamp.read_text() == kernel_cache.fingerprint()

    mod.plus_one._cache.save_overload(mod.plus_one.signatures[0], mod.plus_one.overloads[mod.plus_one.signatures[0]])
    kernel_cache.drop_if_stale(vars(mod))           # same sources: kept
    assert cache_file._load_index()

    monkeypatch.setattr(kernel_cache, "fingerprint", lambda: "another source")
    kernel_cache.drop_if_stale(vars(mod))           # another kernel file changed: dropped
    assert not cache_file._load_index()
    assert stamp.read_text() == "another source"


def test_the_fingerprint_covers_every_module_with_kernels():
    from pathlib import Path

    root = Path(kernel_cache.__file__).parent
    with_kernels = {str(p.relative_to(root)) for p in root.rglob("*.py") if "from numba import" in p.read_text()}
    assert with_kernels == set(kernel_cache.KERNEL_MODULES)
