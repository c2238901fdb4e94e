"""What ``tsnr --version`` prints: the version, the source commit, the kernel cache."""

from __future__ import annotations

import subprocess
from pathlib import Path

from tsnr_cli import __version__

PACKAGE = Path(__file__).resolve().parent
#: written into the built package by ``build_hook.py`` (a wheel has no git history)
BUILD_COMMIT_FILE = "BUILD_COMMIT"


def git_commit() -> tuple[str, bool, str] | None:
    """(commit, local changes, where from) of the code tsnr runs: the checkout's HEAD for a
    source (editable) install, else the commit recorded when the package was built; None
    when neither is known. (A wheel installed inside some other repository's tree reports
    its recorded commit, not that repository's.)"""
    root = PACKAGE.parent
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=5)
        if top.returncode == 0 and Path(top.stdout.strip()).resolve() == root:
            head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                  timeout=5).stdout.strip()
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return head, bool(dirty), f"checkout {root}"
    except (OSError, subprocess.SubprocessError):
        pass  # no git: fall back to the recorded commit
    recorded = PACKAGE / BUILD_COMMIT_FILE
    if recorded.is_file():
        return recorded.read_text().strip(), False, "recorded at build time"
    return None


def source_commit() -> str | None:
    """:func:`git_commit` as ``tsnr --version`` prints it."""
    found = git_commit()
    if found is None:
        return None
    head, dirty, where = found
    return f"{head} ({where}{', with local changes' if dirty else ''})"


def version_text() -> str:
    """The lines of ``tsnr --version``."""
    from tsnr_cli.kernel_compile import FIRST_COMPILE_S, cache_status

    commit = source_commit()
    missing, total, where = cache_status()
    if not missing:
        kernels = f"compiled kernels: cached for this install ({total} of {total}, {where})"
    else:
        kernels = (f"compiled kernels: {total - len(missing)} of {total} cached ({where}); not cached: "
                   f"{', '.join(missing)}; the first run that needs them compiles them once (a net run usually "
                   f"{FIRST_COMPILE_S[0]}-{FIRST_COMPILE_S[1]} s), or `tsnr warmup` now")
    return "\n".join([f"tsnr {__version__}", f"git commit: {commit or 'unknown (not built from a git checkout)'}",
                      kernels])
