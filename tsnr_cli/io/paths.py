"""Where a command's output file goes: the one rule of every ``--out`` (and ``--html``)."""

from __future__ import annotations

from pathlib import Path

from tsnr_cli.errors import TsnrError


def output_file(out: str | Path | None, default: Path, option: str = "--out",
                suffixes: tuple[str, ...] = (".html", ".htm")) -> Path:
    """``default``, or ``out``: a directory (existing, or a path without a suffix) gets
    ``default``'s file name; a file must end in one of ``suffixes``. Refused before any work
    when it cannot be written as such (``report -o x.pdf`` wrote HTML into x.pdf, ``run -o
    x.txt`` made a directory, ``report -o DIR`` failed after drawing every figure)."""
    if out is None:
        return default
    out = Path(out)
    if out.is_dir() or not out.suffix:
        out = out / default.name
    if out.suffix.lower() not in suffixes:
        raise TsnrError(f"{option} {out}: not a {' or '.join(suffixes)} file (valid example: {option} {default})")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise TsnrError(f"{option} {out}: {parent} is a file, not a directory (valid example: {option} {default})")
            break
    return out
