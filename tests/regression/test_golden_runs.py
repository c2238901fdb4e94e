"""Golden runs: short closed loops whose stored datasets must not drift.

Regenerate deliberately (and say why in the commit) with
``TSNR_UPDATE_GOLDEN=1 python -m pytest tests/regression/test_golden_runs.py``.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from tsnr_cli.config.loading import load_study
from tsnr_cli.experiments.run import execute
from tsnr_cli.io.results import load_result

GOLDEN = Path(__file__).parent / "golden"
CONFIGS = Path(__file__).resolve().parents[2] / "configs"

# Tolerances hold on any CPU, not only the one that wrote the files. Another CPU's BLAS
# kernels and fused multiply-adds round differently (states 1e-14 apart after a few steps).
# The interior point stops at a residual of 1e-10, and where the contraction cone's tip is
# nearly active its answer is only as accurate as the square root of that, so such a step
# moves the input by up to 7e-7 m/s^2 (measured between the machine that wrote the files
# and an AMD EPYC one, same package versions; the paths stay the same). 1e-5 m/s^2 is
# 0.05 % of u_max and still fails on a change of fbar by 0.3 % (inputs 1e-4 apart); x_e's
# 1e-8 fails on one of a_psi by 0.02 %.
SOLVER = {"state": 1e-6, "input": 1e-5, "distance": 1e-6}
# (name, config, overrides, {dataset: absolute tolerance})
CASES = [
    ("dlmpc_f2_discrete", "f2.yaml", ["simulation.plant=discrete", "simulation.duration_s=10", "output.record_prediction=false"],
     {**SOLVER, "observer/x_e": 1e-8}),
    ("dlmpc_f3_discrete_delay2", "f3.yaml", ["simulation.plant=discrete", "simulation.duration_s=10",
                                             "communication.delay_steps=2", "output.record_prediction=false"],
     SOLVER),
    ("certified_f3_discrete_theorem1", "f3.yaml", ["controller.variant=dlmpc-certified", "simulation.plant=discrete",
                                                   "simulation.duration_s=10", "safety.tightening=theorem1",
                                                   "output.record_prediction=false"],
     {**SOLVER, "observer/x_e": 1e-8}),
    ("auxiliary_f2_net", "f2.yaml", ["controller.variant=auxiliary", "simulation.duration_s=2", "net.record_every=5",
                                     "output.record_prediction=false"],
     {"state": 1e-7, "input": 1e-7, "net/cable_tension": 1e-3, "net/force_on_spacecraft": 1e-3}),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_golden_run(case, tmp_path):
    name, config, sets, tolerances = case
    spec = load_study(CONFIGS / config, sets)[0]
    path = execute(spec, tmp_path / f"{name}.h5")
    golden = GOLDEN / f"{name}.h5"
    if os.environ.get("TSNR_UPDATE_GOLDEN") == "1":
        golden.write_bytes(path.read_bytes())
        pytest.skip(f"golden file {golden.name} rewritten")
    new, old = load_result(path), load_result(golden)
    for key, tol in tolerances.items():
        a, b = np.asarray(new[key], dtype=float), np.asarray(old[key], dtype=float)
        assert a.shape == b.shape, f"{key}: shape {a.shape} != golden {b.shape}"
        diff = np.abs(a - b)
        worst = np.unravel_index(int(np.argmax(diff)), diff.shape)
        assert diff.max() <= tol, (f"{name}: {key} differs from the golden run by {diff.max():.3g} "
                                   f"(tolerance {tol:g}) at index {worst}: {a[worst]!r} vs golden {b[worst]!r}")
    assert list(new["solver/path"].ravel()) == list(old["solver/path"].ravel()) if "solver/path" in old else True
