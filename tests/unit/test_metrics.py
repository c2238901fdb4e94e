"""Headline metrics of stored runs (tsnr_cli.analysis.metrics)."""

from pathlib import Path

import numpy as np
import pytest

from tsnr_cli.analysis.metrics import SUMMARY_KEYS, summary
from tsnr_cli.io.results import load_result

GOLDEN = Path(__file__).resolve().parents[1] / "regression" / "golden"


@pytest.mark.parametrize("path", sorted(GOLDEN.glob("*.h5")), ids=lambda p: p.stem)
def test_summary_needs_only_summary_keys(path):
    """The headline of `tsnr run` and `tsnr show` reads only SUMMARY_KEYS: same metrics."""
    full = summary(load_result(path))
    part = summary(load_result(path, SUMMARY_KEYS))
    assert part.keys() == full.keys()
    for key, value in full.items():
        np.testing.assert_equal(part[key], value, err_msg=key)
