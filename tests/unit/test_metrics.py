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


@pytest.mark.parametrize("path", sorted(GOLDEN.glob("*.h5")), ids=lambda p: p.stem)
def test_solver_shares_and_times_are_those_of_the_stored_solves(path):
    """fallback_share counts agent-steps off the optimal path (none for the auxiliary law,
    by design); the solve times are the order statistics of solver/wall_time_s in ms."""
    from tsnr_cli.analysis.metrics import at_input_bound, solve_time_stats

    res = load_result(path)
    s = summary(res)
    u_max = res.config.controller.u_max_mps2
    np.testing.assert_array_equal(at_input_bound(res), np.abs(res["input"]) >= u_max * (1 - 1e-9))
    if "solver/path" not in res:
        return
    path_ = np.asarray(res["solver/path"])
    off = 0 if res.is_auxiliary else np.count_nonzero(path_ != "optimal")
    assert s["fallback_share"] == off / path_.size and s["fallback_count"] == off
    wall = np.asarray(res["solver/wall_time_s"])
    st = solve_time_stats(wall)
    assert st["n"] == wall.size and st["max"] == s["solve_ms_max"] == wall.max() * 1e3
    assert s["solve_ms_median"] == np.median(wall) * 1e3 and s["solve_ms_p95"] == np.percentile(wall, 95) * 1e3
    assert np.isnan(solve_time_stats(np.zeros(0))["median"])
