"""`tsnr reproduce --quick` in CI: every claim's verdict equals the recorded baseline, and the
headline numbers stay within stated tolerances of the recorded golden values."""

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
    res = CliRunner().invoke(app, ["reproduce", "--quick", "--no-report", "--jobs", "2",
                                   "--out", str(out), "--configs", str(REPO / "configs" / "paper"), "--json"],
                             catch_exceptions=False)
    return res


def test_quick_reproduction_keeps_every_recorded_verdict(quick):
    assert quick.exit_code == 0, quick.stderr
    verdicts = json.loads(quick.stdout)
    assert sorted(verdicts, key=int) == [str(i) for i in range(1, 10)]
    recorded = json.loads(BASELINE.read_text())["quick"]
    for number, v in verdicts.items():
        assert v["reproduced"] == recorded[number]["reproduced"], (number, v["measured"])


def test_quick_reproduction_numbers_match_the_golden_values(quick):
    verdicts = json.loads(quick.stdout)
    recorded = json.loads(BASELINE.read_text())["quick"]
    for number, v in verdicts.items():
        want, got = recorded[number]["value"], v["value"]
        assert math.isclose(got, want, rel_tol=REL_TOL, abs_tol=1e-6), (
            f"claim {number}: headline value {got:.6g} vs golden {want:.6g} ({v['measured']})")
