"""The distributed controllers in full closed loop (SPEC 7, 8, 10, 11)."""

import json

import numpy as np
import pytest
import yaml
from scipy.linalg import solve_discrete_lyapunov

from tsnr_cli.model.communication import Mailbox
from tsnr_cli.config.loading import load_study
from tsnr_cli.model.dynamics import discretise
from tsnr_cli.experiments.run import execute
from tsnr_cli.io.results import load_result

A, B = discretise(7.2388e-5, 0.1)


def run(path, tmp_path, name, *sets):
    spec = load_study(path, list(sets))[0]
    return load_result(execute(spec, tmp_path / f"{name}.h5"))


@pytest.fixture(scope="module")
def f2_run(tmp_path_factory, configs_dir=None):
    from tests.conftest import CONFIGS

    tmp = tmp_path_factory.mktemp("f2")
    return run(CONFIGS / "f2.yaml", tmp, "f2", "simulation.plant=discrete", "simulation.duration_s=20")


def contraction_value(res, k, i, u0):
    """f_l of SPEC 7 recomputed from the stored run (Q_e = I, worst case)."""
    tau, x = res["reference"][k, i], res["state"][k, i]
    e = tau - x
    u_n = np.linalg.pinv(B) @ (res["reference"][k + 1, i] - A @ tau)
    u_hat = res["input_aux"][k, i]
    e_u = A @ e - B @ (u0 - u_n)
    e_h = A @ e - B @ (u_hat - u_n)
    fbar = float(res["fbar"])
    return 0.5 * e_u @ e_u - 0.5 * e_h @ e_h + fbar * np.linalg.norm(B.T @ (e_u - e_h))


def test_inputs_inside_the_box_and_contraction_holds_at_every_optimal_step(f2_run):
    res = f2_run
    assert res.complete
    assert np.all(np.abs(res["input"]) <= 0.02 * (1 + 1e-9))
    path = res["solver/path"]
    assert (path == "optimal").mean() > 0.9  # f2 stays feasible (SPEC 7)
    scale = 1.0 / np.linalg.norm(B, 2) ** 2
    for k, i in zip(*np.nonzero(path == "optimal")):
        f_l = contraction_value(res, k, i, res["input"][k, i])
        assert scale * f_l <= 1e-6 * 0.02**2, (k, i, f_l)
        assert res["solver/f_l"][k, i] == pytest.approx(f_l, abs=1e-12)


def test_predicted_neighbour_distances_stay_in_the_band(f2_run):
    """Rebuild every agent's assumed neighbour trajectory from the stored broadcasts."""
    res = f2_run
    pred = res["prediction"]
    k_steps, m, n_h, _ = pred.shape
    adj = np.asarray(res["adjacency"])
    box = Mailbox(A, res["state"][0], n_h, 0, 0.0, 0)
    checked = 0
    for k in range(k_steps):
        for i in range(m):
            if res["solver/path"][k, i] != "optimal":
                continue
            for j in range(m):
                if not adj[i + 1, j + 1]:
                    continue
                assumed = box.assumed(k, i, j)
                d = np.linalg.norm(pred[k, i, :, :3] - assumed[:, :3], axis=1)
                assert np.all(d >= 10.0 - 1e-6) and np.all(d <= 15.0 + 1e-6), (k, i, j, d)
                checked += 1
        for i in range(m):
            box.broadcast(k, i, pred[k, i])
    assert checked > 0.9 * k_steps * 6


def test_an_infeasible_start_falls_back_and_the_run_completes(tmp_path, configs_dir):
    # agents 1 and 2 start at R_min closing at 0.5 m/s: no input in the box can brake in time
    res = run(configs_dir / "base.yaml", tmp_path, "infeasible", "simulation.duration_s=3",
              "formation.initial_positions_m=[[0,-6,5],[0,-6,-5],[0,6,-5],[0.5,5,5]]",
              "formation.initial_velocities_mps=[[0,0,-0.25],[0,0,0.25],[0,0,0],[0,0,0]]")
    assert res.complete and res.n_steps == 30
    first = res["solver/path"][0]
    assert first[0] != "optimal" and first[1] != "optimal"
    assert res["solver/fallback"][0, 0] and res["solver/fallback"][0, 1]
    assert np.all(np.abs(res["input"]) <= 0.02 + 1e-12)


def test_six_agent_ring_runs_end_to_end(tmp_path, configs_dir):
    m, side = 6, 12.0
    ang = np.arange(m) * 2 * np.pi / m
    offsets = [[0.0, float(side * np.cos(a)), float(side * np.sin(a))] for a in ang]  # hexagon: side = radius
    initial = [[0.0, o[1] * 0.97, o[2] * 0.97 + 0.2] for o in offsets]
    adj = np.zeros((m + 1, m + 1), dtype=int)
    for i in range(1, m + 1):
        adj[i, (i % m) + 1] = adj[(i % m) + 1, i] = 1
    adj[1, 0] = 1
    cfg = {"extends": str(configs_dir / "base.yaml"), "simulation": {"duration_s": 5.0},
           "topology": {"adjacency": adj.tolist()},
           "formation": {"offsets_m": offsets, "initial_positions_m": initial},
           "disturbance": {"kind": "f2"}}
    path = tmp_path / "ring.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = run(path, tmp_path, "ring")
    assert res.complete and res["state"].shape == (51, 6, 6)
    assert res.pairs == [(1, 2), (1, 6), (2, 3), (3, 4), (4, 5), (5, 6)]
    assert res["prediction"].shape == (50, 6, 6, 6)
    assert (res["solver/path"] == "optimal").mean() > 0.9
    assert np.all(np.abs(res["input"]) <= 0.02 * (1 + 1e-9))


def test_variants_are_presets_of_the_flags(configs_dir):
    specs = load_study(configs_dir / "compare.yaml")
    flags = {s.config.controller.variant: s.config.controller.resolved_flags() for s in specs}
    assert flags == {
        "dlmpc": (True, "worst_case", "observer"),
        "dlmpc-nominal": (False, "nominal", "measured"),
        "dmpc": (False, "off", "observer"),
        "auxiliary": (True, "off", "observer"),
    }
    one = load_study(configs_dir / "f3.yaml", ["controller.contraction=off"])[0].config.controller
    assert one.resolved_flags() == (True, "off", "observer")


def test_nominal_variant_uses_the_measured_state_in_uhat(tmp_path, configs_dir):
    res = run(configs_dir / "base.yaml", tmp_path, "nominal", "simulation.duration_s=2", "controller.variant=dlmpc-nominal")
    k_gain = res["model/K"]
    tau, x, u_n = res["reference"][:-1], res["state"][:-1], None
    u_n = (res["reference"][1:] - res["reference"][:-1] @ A.T) @ np.linalg.pinv(B).T
    expect = np.clip((tau - x) @ k_gain.T + u_n, -0.02, 0.02)
    assert np.allclose(res["input_aux"], expect, atol=1e-12)


def theorem1_config(tmp_path, configs_dir):
    """Weights chosen so that Theorem 1 holds: Q_e solves A_e'Q_e A_e - Q_e = -I (delta1 = 1)."""
    k_gain = np.hstack([9.4 * np.eye(3), 10.4 * np.eye(3)])
    a_e, b_e = A - B @ k_gain, -B @ k_gain
    q_e = solve_discrete_lyapunov(a_e.T, np.eye(6))
    a_chi = np.block([[A - A, -0.75 * np.eye(6)], [0.1 * np.eye(6), 0.5 * np.eye(6)]])
    bb = np.hstack([b_e, np.zeros((6, 6))])
    c = 2.0
    q_chi = solve_discrete_lyapunov(a_chi.T, c * np.eye(12) + bb.T @ q_e @ bb)  # delta2 = c
    q_e, q_chi = 0.5 * (q_e + q_e.T), 0.5 * (q_chi + q_chi.T)
    path = tmp_path / "thm1.yaml"
    path.write_text(yaml.safe_dump({"extends": str(configs_dir / "base.yaml"),
                                    "controller": {"Q_e": q_e.tolist(), "Q_chi": q_chi.tolist()}}))
    lam1 = np.linalg.norm(a_e.T @ q_e @ b_e, 2)
    return path, {"delta1": 1.0, "delta2": c, "lambda1": lam1, "margin": 1.0 * c - lam1**2}


def test_check_reports_hand_computed_theorem1_quantities(tmp_path, configs_dir, cli):
    path, expect = theorem1_config(tmp_path, configs_dir)
    code, out, _ = cli("check", path, "--json")
    assert code == 0
    data = json.loads(out)
    agent = data["agents"][0]
    assert agent["delta1"] == pytest.approx(expect["delta1"], rel=1e-9)
    assert agent["delta2"] == pytest.approx(expect["delta2"], rel=1e-9)
    assert agent["lambda1"] == pytest.approx(expect["lambda1"], rel=1e-9)
    assert agent["feasibility_margin"] == pytest.approx(expect["margin"], rel=1e-9)
    assert data["theorem1_holds"] and agent["feasible"] and agent["rho"] > 0
    assert all(p["nonempty"] for p in data["pairs"])
    code, out, _ = cli("check", configs_dir / "f3.yaml")
    assert code == 0 and "DO NOT HOLD" in out


def test_check_of_a_study_file_says_which_run_it_checks(configs_dir, cli):
    code, out, err = cli("check", configs_dir / "compare.yaml")
    assert code == 0 and "variant dlmpc" in out
    assert err.strip() == (f"{configs_dir / 'compare.yaml'} declares 4 runs; these are the checks of the first, "
                           "compare-variant-dlmpc")
    assert cli("check", configs_dir / "f3.yaml")[2] == ""


def test_check_json_of_a_config_where_theorem1_fails(configs_dir, cli):
    # the paper's own parameters: rho_i is undefined, and the saturation entry's per-axis
    # tuple of nan stopped json.dumps with a traceback
    code, out, err = cli("check", configs_dir / "f3.yaml", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert not data["theorem1_holds"] and data["agents"][0]["rho"] is None
    assert data["saturation"]["rho_input"] == [None, None, None] and data["saturation"]["level"] > 0


def test_check_of_a_config_whose_theorem1_tightening_is_refused_shows_why(configs_dir, cli):
    """`tsnr check` is where a user looks when `tightening: theorem1` is refused: it printed
    only the refusal, not the quantities that fail."""
    code, out, err = cli("check", configs_dir / "f3.yaml", "--set", "safety.tightening=theorem1")
    assert code == 2
    assert "delta1" in out and "DO NOT HOLD" in out
    assert err.startswith("tsnr: error: --set safety.tightening=theorem1: safety.tightening: theorem1 needs")
    # ... and the margin it offers instead is one the start meets (it offered 0.2: pair 3-4
    # starts 10.062 m apart, below R_min + 0.2)
    assert "e.g. 0.06, at most 0.0623 m here for the start" in err
    code, out, err = cli("check", configs_dir / "f3.yaml", "--set", "safety.tightening=theorem1",
                         "--set", "controller.horizn=3")
    assert code == 2 and out == "" and "controller.horizn: unknown key" in err


def test_a_tightening_the_start_does_not_meet_is_a_warning(configs_dir, cli):
    code, _, err = cli("validate", configs_dir / "f3.yaml", "--set", "safety.tightening=0.2")
    assert code == 0
    assert err.strip() == ("tsnr: warning: --set safety.tightening=0.2: safety.tightening: neighbours 3 and 4 start "
                           "10.062 m apart, outside the tightened band [10.2, 14.8] m: their first plans cannot meet "
                           "the distance constraints and fall back to the auxiliary law (the run goes on); a margin "
                           "the start meets: tightening: 0.06")
    assert cli("validate", configs_dir / "f3.yaml", "--set", "safety.tightening=0.06")[2] == ""


def test_theorem1_tightening_is_applied_to_the_constraints(tmp_path, configs_dir):
    path, _ = theorem1_config(tmp_path, configs_dir)
    from tsnr_cli.model.theory import theorem1_results
    from tsnr_cli.sim.loop import tightening

    cfg = load_study(path, ["safety.tightening=theorem1"])[0].config
    rho = theorem1_results(cfg)[0].rho
    assert np.allclose(tightening(cfg, A, B), 2 * rho)
    cfg = load_study(path, ["safety.tightening=0.3"])[0].config
    assert np.allclose(tightening(cfg, A, B), 0.3)
