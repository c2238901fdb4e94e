"""Where a command's output file goes: the one rule of every ``--out`` (and ``--html``)."""

from __future__ import annotations

from pathlib import Path

from tsnr_cli.errors import TsnrError


def output_file(out: str | Path | None, default: Path, option: str = "--out",
                suffixes: tuple[str, ...] = (".html", ".htm")) -> Path:
    """``default``, or ``out``: a directory (existing, or a path without a suffix) gets
    ``default``'s file name; a file must end in one of ``suffixes``. Refused before any work
    when it cannot be written as such (``report -o x.pdf`` wrote HTML into x.pdf, ``run -o
    x.txt`` made a directory, ``report -o DIR`` failed after drawing every figure), or is
    empty. ``option``: the command's option (``--out``) or the Python argument
    (``out_path``) the messages name."""
    if out is None:
        return default
    if not str(out).strip():  # Path("") is "."; an empty name is a slip, not the working directory
        raise TsnrError(f"{shown(option, out)}: empty; give a file or a directory (valid example: "
                        f"{shown(option, default)})")
    out = Path(out)
    if out.is_dir() or not out.suffix:
        out = out / default.name
    if out.suffix.lower() not in suffixes:
        raise TsnrError(f"{shown(option, out)}: not a {' or '.join(suffixes)} file (valid example: "
                        f"{shown(option, default)})")
    return _not_under_a_file(out, f"valid example: {shown(option, default)}", option)


def _not_under_a_file(out: Path, example: str, option: str) -> Path:
    """``out``, refused when a directory it would go in is a file."""
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise TsnrError(f"{shown(option, out)}: {parent} is a file, not a directory ({example})")
            break
    return out


def shown(option: str, value: str | Path) -> str:
    """An output as a message names it: ``--out x.h5`` for a command's option, ``out_path='x.h5'``
    for a Python argument (an option that does not start with ``-``)."""
    if option.startswith("-"):
        return f"{option} {value}" if str(value).strip() else f"{option} {str(value)!r}"
    return f"{option}={str(value)!r}"


#: suffixes of the files tsnr reads or writes: a directory of several outputs named like one
#: of these (``run compare.yaml -o study.txt``) is a mistake, not a choice
FILE_SUFFIXES = (".h5", ".hdf5", ".html", ".htm", ".pdf", ".txt", ".csv", ".json", ".yaml", ".yml", ".nc", ".gif", ".mp4")


def output_dir(out: str | Path, example: Path, what: str, option: str = "--out") -> Path:
    """``out`` as the directory of several outputs (``what``, e.g. "the 4 runs"), refused before
    any work when it is a file, lies under one, or is named like a file."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise TsnrError(f"{option} {out}: a file, not a directory; {what} go into a directory "
                        f"(valid example: {option} {example})")
    if not out.exists() and out.suffix.lower() in FILE_SUFFIXES:
        raise TsnrError(f"{option} {out}: named like a {out.suffix} file, but {what} go into a directory "
                        f"(valid example: {option} {example})")
    return _not_under_a_file(out, f"valid example: {option} {example}", option)
