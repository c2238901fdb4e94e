"""The version and the source commit of the code tsnr runs (``tsnr --version``, every
run's provenance).

A bottom-layer module that imports nothing of tsnr_cli: the package root
(``tsnr_cli/__init__.py``, the public API at the top of the layers) and every module that
records the version take it from here, so that none imports the package root.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

#: the one place the version is written (``tsnr_cli.__version__``, pyproject.toml's ``version``)
__version__ = "0.1.0"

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
