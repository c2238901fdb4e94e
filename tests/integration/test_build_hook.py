"""The wheel holds the compiled kernels: the build hook's compile step, on a copy of the
package without caches, leaves a cache that a process importing that copy finds complete."""

import os
import shutil
import subprocess
import sys

from tsnr_cli import build_hook
from tsnr_cli import about
from tsnr_cli.about import PACKAGE
from tsnr_cli.kernel_compile import signatures


def _package_copy(tmp_path):
    """A build_lib as setuptools leaves it: the package's files, no caches."""
    build_lib = tmp_path / "build_lib"
    shutil.copytree(PACKAGE, build_lib / "tsnr_cli", ignore=shutil.ignore_patterns("__pycache__", "BUILD_COMMIT"))
    return build_lib


def _python_in(build_lib, code):
    env = dict(os.environ, PYTHONPATH=str(build_lib))
    env.pop("NUMBA_CACHE_DIR", None)
    return subprocess.run([sys.executable, "-c", code], cwd=build_lib.parent, env=env, capture_output=True,
                          text=True, check=True).stdout


def test_the_build_compiles_every_kernel_into_the_package(tmp_path):
    build_lib = _package_copy(tmp_path)
    assert build_hook.compile_kernels(build_lib) is None
    written = {p.suffix for p in build_lib.rglob("__pycache__/*")}
    assert written == {".nbi", ".nbc", ".kernel-sources"}  # numba's cache and its stamps, no .pyc
    out = _python_in(build_lib, "import tsnr_cli\nfrom tsnr_cli.kernel_compile import cache_status\n"
                                "missing, total, where = cache_status()\n"
                                "print(tsnr_cli.__file__); print(missing, total); print(where)\n")
    imported, status, where = out.strip().splitlines()
    assert imported == str(build_lib / "tsnr_cli" / "__init__.py")
    assert status == f"[] {len(signatures())}"
    assert where.startswith(str(build_lib))


def test_a_failed_compile_is_reported_not_raised(tmp_path):
    build_lib = _package_copy(tmp_path)
    (build_lib / "tsnr_cli" / "kernel_compile.py").write_text("raise RuntimeError('no compiler today')\n")
    assert build_hook.compile_kernels(build_lib) == "RuntimeError: no compiler today"


def _build_py_run(tmp_path, monkeypatch, editable):
    """Run the hook as setuptools does on a package-less distribution; which build_libs it compiled."""
    from setuptools.dist import Distribution

    compiled = []
    monkeypatch.setattr(build_hook, "compile_kernels", lambda build_lib: compiled.append(build_lib))
    cmd = build_hook.BuildPy(Distribution({"name": "tsnr", "packages": []}))
    cmd.initialize_options()
    cmd.build_lib = str(tmp_path)
    cmd.finalize_options()
    cmd.editable_mode = editable  # what setuptools' editable_wheel sets on build_py
    cmd.run()
    return compiled


def test_a_wheel_build_compiles_but_an_editable_build_or_the_opt_out_does_not(tmp_path, monkeypatch):
    monkeypatch.delenv(build_hook.OPT_OUT, raising=False)
    assert _build_py_run(tmp_path, monkeypatch, editable=False) == [tmp_path]
    assert (tmp_path / "tsnr_cli" / "BUILD_COMMIT").read_text().strip() == about.git_commit()[0]
    assert _build_py_run(tmp_path, monkeypatch, editable=True) == []
    monkeypatch.setenv(build_hook.OPT_OUT, "0")
    assert _build_py_run(tmp_path, monkeypatch, editable=False) == []


def test_a_built_package_holds_no_cache_copied_from_the_checkout(tmp_path, monkeypatch):
    """setuptools copies the checkout's __pycache__ (numba's cache for this machine) into the
    build: the opt-out wheel "for other machines" held 72 cache files, 2.15 MB."""
    stale = tmp_path / "tsnr_cli" / "control" / "__pycache__" / "dlmpc.fast_step-1.py311.nbi"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"cache of another build")
    monkeypatch.setenv(build_hook.OPT_OUT, "0")
    assert _build_py_run(tmp_path, monkeypatch, editable=False) == []
    assert not list((tmp_path / "tsnr_cli").rglob("__pycache__"))
