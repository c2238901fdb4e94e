"""Join pages of PDF files into one document (pypdf).

A report drawn by several processes writes one PDF per process; this puts their pages
in the document's order.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence


class PdfMergeError(ValueError):
    """A page asked for is not in its part."""


def merge_pdfs(pages: Sequence[tuple[Path, int]], out: Path) -> int:
    """Write ``out`` with the given pages, ``(part file, 0-based page index)``, in that order.

    The document info (title, creator) is that of the first part. Returns the page count.
    """
    from pypdf import PdfReader, PdfWriter

    readers: dict[Path, PdfReader] = {}
    writer = PdfWriter()
    for path, index in pages:
        reader = readers.get(Path(path))
        if reader is None:
            reader = readers[Path(path)] = PdfReader(path)
        if not 0 <= index < len(reader.pages):
            raise PdfMergeError(f"{path}: has no page {index + 1}")
        writer.add_page(reader.pages[index])
    first = readers[Path(pages[0][0])] if pages else None
    if first is not None and first.metadata:
        writer.add_metadata({k: str(v) for k, v in first.metadata.items()})
    with open(out, "wb") as fh:
        writer.write(fh)
    return len(pages)
