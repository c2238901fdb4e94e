"""Join pages of PDF files written by matplotlib's PdfPages into one document.

A report drawn by several processes writes one PDF per process; this puts their pages
in the document's order. It reads only what matplotlib writes: a classic cross-reference
table, no object streams, no incremental updates. Every object of every part is copied
with its number shifted, except each part's catalogue, page tree and info dictionary;
one new page tree holds the chosen pages. Fonts stay embedded per part.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

_REF = re.compile(rb"(\d+) 0 R\b")


class PdfMergeError(ValueError):
    """A part is not a PDF of the simple kind matplotlib writes."""


class _Part:
    def __init__(self, path: Path):
        self.path = Path(path)
        data = self.path.read_bytes()
        m = re.search(rb"startxref\s+(\d+)\s+%%EOF\s*$", data)
        if m is None:
            raise PdfMergeError(f"{path}: no startxref")
        xref = int(m.group(1))
        if data[xref:xref + 4] != b"xref":
            raise PdfMergeError(f"{path}: cross-reference stream, not a table")
        head = re.match(rb"xref\s+(\d+)\s+(\d+)\s+", data[xref:])
        start, count = int(head.group(1)), int(head.group(2))
        pos = xref + head.end()
        offsets: dict[int, int] = {}
        for n in range(count):
            entry = data[pos + 20 * n:pos + 20 * n + 20]
            if entry[17:18] == b"n":
                offsets[start + n] = int(entry[:10])
        trailer = data[data.index(b"trailer", pos):]
        self.root = int(re.search(rb"/Root (\d+) 0 R", trailer).group(1))
        info = re.search(rb"/Info (\d+) 0 R", trailer)
        self.info = int(info.group(1)) if info else None
        ends = sorted(offsets.values()) + [xref]
        following = {o: ends[i + 1] for i, o in enumerate(ends[:-1])}
        self.objects: dict[int, bytes] = {}
        for num, off in offsets.items():
            chunk = data[off:following[off]]
            body = chunk[chunk.index(b"obj") + 3:chunk.rindex(b"endobj")]
            self.objects[num] = body.strip(b"\r\n ") if b"stream" not in body else body.lstrip(b"\r\n ")
        catalog = self.objects[self.root]
        self.pages_obj = int(re.search(rb"/Pages (\d+) 0 R", catalog).group(1))
        kids = re.search(rb"/Kids \[([^\]]*)\]", self.objects[self.pages_obj]).group(1)
        self.pages = [int(k) for k in _REF.findall(kids)]
        self.size = max(self.objects) + 1


def _shift(body: bytes, base: int) -> bytes:
    """Shift the object references of an object's dictionary part (never its stream data)."""
    cut = body.find(b"stream")
    head, rest = (body, b"") if cut < 0 else (body[:cut], body[cut:])
    return _REF.sub(lambda m: b"%d 0 R" % (int(m.group(1)) + base), head) + rest


def merge_pdfs(pages: Sequence[tuple[Path, int]], out: Path) -> int:
    """Write ``out`` with the given pages, ``(part file, 0-based page index)``, in that order.

    The document info (title, creator) is that of the first part. Returns the page count.
    """
    parts: dict[Path, _Part] = {}
    for path, _ in pages:
        if Path(path) not in parts:
            parts[Path(path)] = _Part(path)
    order = list(parts)
    bases, base = {}, 1
    for p in order:
        bases[p] = base
        base += parts[p].size
    catalog_num, pages_num, info_num = base, base + 1, base + 2
    objects: list[tuple[int, bytes]] = []
    kids = []
    for path, index in pages:
        part = parts[Path(path)]
        try:
            kids.append(part.pages[index] + bases[Path(path)])
        except IndexError:
            raise PdfMergeError(f"{path}: has no page {index + 1}") from None
    for p in order:
        part, b = parts[p], bases[p]
        skip = {part.root, part.pages_obj} | ({part.info} if part.info is not None else set())
        for num, body in part.objects.items():
            if num in skip:
                continue
            new = _shift(body, b)
            if num in part.pages:
                new = re.sub(rb"/Parent \d+ 0 R", b"/Parent %d 0 R" % pages_num, new, count=1)
            objects.append((num + b, new))
    first = parts[order[0]]
    info = first.objects[first.info] if first.info is not None else b"<< >>"
    objects.append((catalog_num, b"<< /Type /Catalog /Pages %d 0 R >>" % pages_num))
    objects.append((pages_num, b"<< /Type /Pages /Kids [ " + b" ".join(b"%d 0 R" % k for k in kids)
                    + b" ] /Count %d >>" % len(kids)))
    objects.append((info_num, info))
    out_bytes = bytearray(b"%PDF-1.4\n%\xac\xdc \xab\xba\n")
    offsets = {}
    for num, body in sorted(objects):
        offsets[num] = len(out_bytes)
        out_bytes += b"%d 0 obj\n" % num + body + (b"\n" if not body.endswith(b"\n") else b"") + b"endobj\n"
    size = info_num + 1
    xref = len(out_bytes)
    out_bytes += b"xref\n0 %d\n0000000000 65535 f \n" % size
    for num in range(1, size):
        out_bytes += (b"%010d 00000 n \n" % offsets[num]) if num in offsets else b"0000000000 65535 f \n"
    out_bytes += b"trailer\n<< /Size %d /Root %d 0 R /Info %d 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (
        size, catalog_num, info_num, xref)
    Path(out).write_bytes(bytes(out_bytes))
    return len(kids)
