"""The diagnosis of a run whose claim does not reproduce (the reproduce summary's "where the
claims fail"): every number read back against the stored datasets it summarises."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from tsnr_cli import load_config, open_result, run
from tsnr_cli.analysis.diagnosis import diagnose


def _run(configs_dir, tmp_path, name, overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the tight input bound warns, as it should
        return open_result(run(load_config(configs_dir / "f3.yaml", overrides), tmp_path / f"{name}.h5"))


@pytest.fixture(scope="module")
def f3_net(tmp_path_factory):
    # under f3 on the net the paper's parameters leave the optimal path after some 30 s
    configs = Path(__file__).resolve().parents[2] / "configs"
    return _run(configs, tmp_path_factory.mktemp("diag"), "f3", {"simulation.duration_s": 40.0})


def test_the_first_fallback_and_the_shares_are_those_of_the_stored_run(f3_net):
    d = diagnose(f3_net)
    path = np.asarray(f3_net["solver/path"])
    k, i = np.argwhere(path != "optimal")[0]
    assert (d.first_fallback_step, d.agent) == (k, i + 1) and d.first_fallback_time_s == pytest.approx(k * 0.1)
    assert d.path_counts == {p: int((path == p).sum()) for p in ("optimal", "relaxed", "auxiliary")}
    assert d.fallback_fraction == pytest.approx(np.mean(path != "optimal"))
    u_max = f3_net.config.controller.u_max_mps2
    pinned = np.isclose(np.abs(f3_net["input"]), u_max, rtol=1e-9, atol=0).any(axis=-1)
    assert d.box_saturated_fraction == pytest.approx(pinned.mean()) and d.u_max_mps2 == u_max
    # the controller found no plan in the box there; IPOPT, with the exact distances and no
    # contraction, agrees (a local solver: two starts)
    assert d.status.startswith("fixed-u0:infeasible") and d.safety_only_feasible is False
    line = d.headline()
    assert f"S{i + 1} first left the optimal path at step {k} (t = {k * 0.1:.1f} s" in line
    assert f"on {d.box_saturated_fraction:.1%} of agent-steps" in line and "u_max = 0.02 m/s^2" in line


def test_a_run_that_never_leaves_the_optimal_path_says_so(configs_dir, tmp_path):
    res = _run(configs_dir, tmp_path, "short", {"simulation.duration_s": 3.0, "simulation.plant": "discrete"})
    d = diagnose(res)
    assert d.first_fallback_step is None and d.safety_only_feasible is None
    line = d.headline()
    assert line.startswith("Every step of every spacecraft was solved to optimality (no fallback)")
    assert "no distance left [R_min, R_max]" in line and "first left" not in line
