"""`tsnr reproduce --quick` in CI: every claim's verdict that is not fragile equals the
recorded baseline, the headline numbers stay within stated tolerances of the recorded
golden values, and the documents are written (one per figure config, with the figures that
figure is judged on)."""

import json
import math
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BASELINE = REPO / "configs" / "paper" / "baseline.json"
#: relative tolerance on each claim's headline value (the solver and the stiff net plant
#: make the last digits platform dependent; verdicts are exact)
REL_TOL = 0.02


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from typer.testing import CliRunner

    from tsnr_cli.cli import app

    out = tmp_path_factory.mktemp("paper")
    res = CliRunner().invoke(app, ["reproduce", "--quick", "--jobs", "2",
                                   "--out", str(out), "--configs", str(REPO / "configs" / "paper"), "--json"],
                             catch_exceptions=False)
    res.out_dir = out
    return res


def test_quick_reproduction_keeps_every_recorded_verdict(quick):
    assert quick.exit_code == 0, quick.stderr
    verdicts = json.loads(quick.stdout)
    assert sorted(verdicts, key=int) == [str(i) for i in range(1, 10)]
    recorded = json.loads(BASELINE.read_text())["quick"]
    for number, v in verdicts.items():
        if v["fragile"] or recorded[number].get("fragile"):
            continue          # undecided by construction: a change is reported, not counted
        assert v["reproduced"] == recorded[number]["reproduced"], (number, v["measured"])


def test_quick_reproduction_numbers_match_the_golden_values(quick):
    verdicts = json.loads(quick.stdout)
    recorded = json.loads(BASELINE.read_text())["quick"]
    for number, v in verdicts.items():
        want, got = recorded[number]["value"], v["value"]
        assert math.isclose(got, want, rel_tol=REL_TOL, abs_tol=1e-6), (
            f"claim {number}: headline value {got:.6g} vs golden {want:.6g} ({v['measured']})")


def test_each_figure_document_draws_what_its_figure_is_judged_on(quick):
    import re

    from tsnr_cli.report.document import FIGURES
    from tsnr_cli.experiments.reproduce import DOCUMENT_FIGURES

    titles = {spec.key: spec.title for spec in FIGURES}
    summary = (quick.out_dir / "summary.html").read_text()
    for config, keys in DOCUMENT_FIGURES.items():
        doc = quick.out_dir / f"{Path(config).stem}.html"
        assert doc.exists(), doc
        assert f'href="{doc.name}' in summary, f"summary does not link {doc.name}"
        html = doc.read_text()
        drawn = {t.split(":")[0] for t in re.findall(r"Figure \d+\. ([^.<]*)", html)}
        wanted = {titles[k] for k in (keys or titles)}
        assert drawn and drawn <= wanted, (config, drawn - wanted)
        if keys is not None:
            assert len(drawn) >= len(wanted) - 1, (config, wanted - drawn)   # at most one without data
            assert "tsnr report" in html        # the pointer to the full report, under "Not shown"


def test_each_figure_document_heads_with_the_verdicts_of_its_claims_as_the_summary_gives_them(quick):
    import html as html_lib
    import re

    from tsnr_cli.analysis.claims import CLAIM_CONFIGS

    verdicts = json.loads(quick.stdout)
    for config in set(CLAIM_CONFIGS.values()):
        text = (quick.out_dir / f"{Path(config).stem}.html").read_text()
        rows = dict(re.findall(r'<tr data-claim="(\d+)">(.*?)</tr>', text, re.S))
        assert sorted(rows, key=int) == sorted((str(n) for n, c in CLAIM_CONFIGS.items() if c == config), key=int)
        for number, row in rows.items():
            v = verdicts[number]
            cells = html_lib.unescape(row)
            assert v["measured"] in cells and v["threshold"] in cells
            assert ("verdict-yes" if v["reproduced"] else "verdict-no") in row
            assert ("fragile, read as undecided" in cells) == bool(v["fragile"])

