"""report.pdfmerge joins matplotlib PDF parts page by page, in the order asked for."""

from __future__ import annotations

import shutil
import subprocess

import pytest
from pypdf import PdfReader

from tsnr_cli.report.pdfmerge import PdfMergeError, merge_pdfs


def _part(path, texts):
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    with PdfPages(path, metadata={"Title": f"part {path.stem}"}) as pages:
        for text in texts:
            fig = Figure(figsize=(3, 2), layout="constrained")
            ax = fig.add_subplot()
            ax.plot([0, 1], [0, 1], alpha=0.5)
            ax.set_xlabel("t [s]")
            fig.text(0.05, 0.9, text)
            pages.savefig(fig)
    return path


def test_pages_come_out_in_the_given_order(tmp_path):
    a = _part(tmp_path / "a.pdf", ["alpha one", "alpha two"])
    b = _part(tmp_path / "b.pdf", ["beta one"])
    out = tmp_path / "joined.pdf"
    assert merge_pdfs([(a, 0), (b, 0), (a, 1)], out) == 3
    joined = PdfReader(out)
    assert len(joined.pages) == 3
    assert joined.metadata.title == "part a"
    texts = [p.extract_text() for p in joined.pages]
    assert "alpha one" in texts[0] and "beta one" in texts[1] and "alpha two" in texts[2]
    if shutil.which("pdftotext"):
        # poppler reads it too, and the axis label is still text
        plain = subprocess.run(["pdftotext", "-f", "2", "-l", "2", str(out), "-"], check=True,
                               capture_output=True, text=True).stdout
        assert "beta one" in plain and "[s]" in plain


def test_a_missing_page_is_an_error(tmp_path):
    a = _part(tmp_path / "a.pdf", ["only"])
    with pytest.raises(PdfMergeError, match="no page 2"):
        merge_pdfs([(a, 1)], tmp_path / "x.pdf")
