"""report.pdfmerge joins matplotlib PDF parts page by page, in the order asked for."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from tsnr_cli.report.pdfmerge import PdfMergeError, _Part, merge_pdfs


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
    joined = _Part(out)
    assert len(joined.pages) == 3
    assert b"part a" in joined.objects[joined.info]
    for page in joined.pages:
        assert re.search(rb"/Parent %d 0 R" % joined.pages_obj, joined.objects[page])
    if shutil.which("pdftotext"):
        texts = [subprocess.run(["pdftotext", "-f", str(n), "-l", str(n), str(out), "-"], check=True,
                                capture_output=True, text=True).stdout for n in (1, 2, 3)]
        assert "alpha one" in texts[0] and "beta one" in texts[1] and "alpha two" in texts[2]
        assert all("[s]" in t for t in texts)  # the axis label: still text


def test_a_missing_page_is_an_error(tmp_path):
    a = _part(tmp_path / "a.pdf", ["only"])
    with pytest.raises(PdfMergeError, match="no page 2"):
        merge_pdfs([(a, 1)], tmp_path / "x.pdf")
