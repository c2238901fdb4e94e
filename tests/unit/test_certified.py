"""The dlmpc-certified design (README): bandwidth gain fields, Lyapunov weights designed for
Theorem 1, the saturation level set, the DARE terminal cost and the embedding held over
the horizon (offset-free tracking)."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from tsnr_cli.model.theory import saturation_level_set, theorem1_results
from tsnr_cli.config.schema import DESIGN_FIELDS, ControllerConfig, ExperimentConfig
from tsnr_cli.control.dlmpc import DLMPCController, MPCSettings
from tsnr_cli.model.dynamics import discretise
from tsnr_cli.model.observer import Observer
from tsnr_cli.model.theory import (auxiliary_error_matrices, designed_lyapunov_weights, observer_error_matrices,
                             observer_estimate_map, theorem1, unsaturated_level_set)
from tsnr_cli.model.design import auxiliary_gain, input_weight_matrix

A, B = discretise(7.2388e-5, 0.1)
OBS = (0.5 * np.eye(6), 0.1 * np.eye(6), -0.75 * np.eye(6), -A)  # SPEC 5 paper values
K_CERT = np.hstack([0.01 * np.eye(3), 0.2 * np.eye(3)])  # w = 0.1 rad/s, zeta = 1


def test_bandwidth_fields_give_the_papers_gain_with_the_default_damping():
    k = auxiliary_gain(ControllerConfig(aux_bandwidth_radps=math.sqrt(9.4)))
    np.testing.assert_allclose(k, np.hstack([9.4 * np.eye(3), 10.4 * np.eye(3)]), rtol=1e-14, atol=0)
    # the rounded 3.066 rad/s is the paper's gain to 4 digits
    np.testing.assert_allclose(auxiliary_gain(ControllerConfig(aux_bandwidth_radps=3.066))[:, :3], 9.4 * np.eye(3), rtol=1e-4)
    k = auxiliary_gain(ControllerConfig(aux_bandwidth_radps=0.2, aux_damping=0.7))
    assert k[0, 0] == pytest.approx(0.04) and k[0, 3] == pytest.approx(0.28) and k[1, 0] == 0.0


def test_certified_preset_fields_and_their_overrides():
    c = ControllerConfig(variant="dlmpc-certified")
    assert c.resolved_flags() == (True, "worst_case", "observer")
    assert c.embedding_mode() == "horizon"
    assert [c.design(k) for k in DESIGN_FIELDS] == ["dare", "deviation", "theorem1", "estimate", "bandwidth"]
    np.testing.assert_allclose(auxiliary_gain(c), K_CERT, rtol=1e-14)
    # a full dump (stored config, api.run) reads back as the same design
    again = ControllerConfig.model_validate(c.model_dump(mode="json"))
    assert again == c and np.array_equal(auxiliary_gain(again), auxiliary_gain(c))
    # R = (lambda_max Q + lambda_max P) / w^4 = 10 / 0.1^4
    np.testing.assert_allclose(input_weight_matrix(c), 1e5 * np.eye(3), rtol=1e-12)
    np.testing.assert_allclose(input_weight_matrix(ControllerConfig(variant="dlmpc-certified", input_weight="given")),
                               np.eye(3))
    # each ingredient switches off alone; the paper's variants keep the paper's problem
    c = ControllerConfig(variant="dlmpc-certified", embedding="first", terminal_cost="none", gain_position=2.0)
    assert c.embedding_mode() == "first" and c.design("terminal_cost") == "none" and auxiliary_gain(c)[0, 0] == 2.0
    p = ControllerConfig()
    assert p.embedding_mode() == "first" and [p.design(k) for k in DESIGN_FIELDS] == [
        "none", "absolute", "given", "none", "given"]
    assert ControllerConfig(embedding=True).embedding_mode() == "first"
    assert ControllerConfig(embedding=False).embedding_mode() == "off"


def test_designed_lyapunov_weights_solve_their_equations_and_satisfy_theorem1():
    q_e, q_chi, ratio = designed_lyapunov_weights(A, B, K_CERT, *OBS)
    a_e, b_e = auxiliary_error_matrices(A, B, K_CERT)
    a_chi, b_chi = observer_error_matrices(A, B, *OBS)
    np.testing.assert_allclose(q_e - a_e.T @ q_e @ a_e, np.eye(6), atol=1e-7 * np.abs(q_e).max())
    np.testing.assert_allclose(q_chi - a_chi.T @ q_chi @ a_chi, ratio * np.eye(12), atol=1e-9 * np.abs(q_chi).max())
    fbar = 0.01 * math.sqrt(3)
    res = theorem1(A, B, K_CERT, *OBS, q_e, q_chi, fbar)
    assert res.feasible
    # SPEC 11 by hand: delta1 = 1 by construction; delta2, lambda1 and the margin recomputed
    b_e0 = np.hstack([b_e, np.zeros((6, 6))])
    d2 = np.linalg.eigvalsh(q_chi - a_chi.T @ q_chi @ a_chi - b_e0.T @ q_e @ b_e0)[0]
    l1 = np.linalg.norm(a_e.T @ q_e @ b_e, 2)
    assert res.delta1 == pytest.approx(1.0, rel=1e-6)
    assert res.delta2 == pytest.approx(d2, rel=1e-9)
    assert res.feasibility_margin == pytest.approx(res.delta1 * d2 - l1**2, rel=1e-9) and res.feasibility_margin > 0
    # the paper's formula at the reported alphas gives rho, and rho is within 1 % of the best ratio's
    rho_far = theorem1(A, B, K_CERT, *OBS, q_e, 1e4 * q_chi, fbar).rho
    assert res.rho <= 1.01 * rho_far * (1 + 1e-9)
    # the paper's weights fail at the paper's gain (theory tests), the designed ones hold there too
    k_paper = np.hstack([9.4 * np.eye(3), 10.4 * np.eye(3)])
    assert not theorem1(A, B, k_paper, *OBS, np.eye(6), np.eye(12), fbar).feasible
    assert theorem1(A, B, k_paper, *OBS, *designed_lyapunov_weights(A, B, k_paper, *OBS)[:2], fbar).feasible


def test_compensated_law_error_coupling_matches_a_simulated_step():
    """e(k+1) = A_e e + G chi - B f for uhat = K (e + x_e) + u_n + F zeta (theorem1's coupling)."""
    from tsnr_cli.model.theory import compensation_gain, observer_estimate_map

    rng = np.random.default_rng(5)
    e, chi, f = rng.normal(size=6), rng.normal(size=12), rng.normal(size=3)
    x_e, psi = chi[:6], chi[6:]
    zeta = OBS[2] @ psi + OBS[3] @ x_e
    du = K_CERT @ (e + x_e) + compensation_gain(A, B, *OBS) @ zeta  # uhat - u_n
    e_next = A @ e - B @ du - B @ f  # tau(k+1) = A tau + B u_n
    a_e, b_e = auxiliary_error_matrices(A, B, K_CERT)
    g = np.hstack([b_e, np.zeros((6, 6))]) - observer_estimate_map(A, B, *OBS) @ np.hstack([OBS[3], OBS[2]])
    np.testing.assert_allclose(e_next, a_e @ e + g @ chi - B @ f, atol=1e-12)
    q_e, q_chi, _ = designed_lyapunov_weights(A, B, K_CERT, *OBS, True)
    res = theorem1(A, B, K_CERT, *OBS, q_e, q_chi, 0.01 * math.sqrt(3), compensated=True)
    b_e0 = np.hstack([b_e, np.zeros((6, 6))])
    assert res.feasible and res.lambda1 == pytest.approx(np.linalg.norm(a_e.T @ q_e @ g, 2), rel=1e-12)
    assert res.lambda1 != pytest.approx(np.linalg.norm(a_e.T @ q_e @ b_e0, 2), rel=1e-3)


def test_check_of_the_certified_variant_holds_with_nonempty_bands():
    cfg = ExperimentConfig(controller={"variant": "dlmpc-certified"}, safety={"tightening": "theorem1"})
    res = theorem1_results(cfg)
    assert all(r.feasible for r in res)
    assert 0 < res[0].rho < 0.01  # metres: a few millimetres of observer error
    assert not theorem1_results(ExperimentConfig())[0].feasible


def test_unsaturated_level_set_is_the_largest_one():
    q_e, q_chi, _ = designed_lyapunov_weights(A, B, K_CERT, *OBS)
    u_n_max = np.array([0.008, 0.0065, 0.0088])
    sat = unsaturated_level_set(K_CERT, q_e, q_chi, 0.02, u_n_max, np.zeros((1, 6)), 0.0)
    qz = np.block([[q_e, np.zeros((6, 12))], [np.zeros((12, 6)), q_chi]])
    g = np.hstack([K_CERT, K_CERT, np.zeros((3, 6))])
    rng = np.random.default_rng(3)
    worst = np.zeros(3)
    for _ in range(2000):  # points on the boundary V = level
        z = rng.normal(size=18)
        z *= math.sqrt(2 * sat.level / (z @ qz @ z))
        worst = np.maximum(worst, np.abs(g @ z))
    headroom = 0.02 - u_n_max
    assert np.all(worst <= headroom * (1 + 1e-12))
    # the maximiser of the binding axis reaches its headroom exactly
    a = int(np.argmin(headroom**2 / np.einsum("ai,ij,aj->a", g, np.linalg.inv(qz), g)))
    z = np.linalg.solve(qz, g[a])
    z *= math.sqrt(2 * sat.level / (z @ qz @ z))
    assert abs(g[a] @ z) == pytest.approx(headroom[a], rel=1e-9)


def test_an_input_bound_below_the_reference_input_says_there_is_no_unsaturated_set():
    from tsnr_cli.model.theory import format_saturation

    q_e, q_chi, _ = designed_lyapunov_weights(A, B, K_CERT, *OBS)
    u_n_max = np.array([0.008, 0.0065, 0.0088])
    sat = unsaturated_level_set(K_CERT, q_e, q_chi, 0.007, u_n_max, np.zeros((1, 6)), 0.0)
    assert sat.level == 0.0
    first = format_saturation(sat, ["S1"]).splitlines()[0]
    # it said "unsaturated on V <= 0", a set that does not exist
    assert first.startswith("Auxiliary law: no level set of V on which it is unsaturated: the reference input "
                            "alone reaches u_max on axis x, z")
    assert "unsaturated on V <=" in format_saturation(unsaturated_level_set(
        K_CERT, q_e, q_chi, 0.02, u_n_max, np.zeros((1, 6)), 0.0), ["S1"])


def test_saturation_report_of_the_paper_scenario_says_the_start_is_saturated():
    sat = saturation_level_set(ExperimentConfig(controller={"variant": "dlmpc-certified"}), 0.003)
    assert sat.level > 0 and not any(sat.initial_inside)  # 4 m initial errors at 0.02 m/s^2


def single_agent(**kw):
    base = dict(horizon=6, Q=5 * np.eye(6), R=np.eye(3), P=5 * np.eye(6), Q_e=np.eye(6), u_max=0.02,
                r_min=10.0, r_max=15.0, embedding=True, contraction="off", fbar=0.0)
    base.update(kw)
    return DLMPCController(A, B, K_CERT, MPCSettings(**base), 1.0, np.zeros(0), np.zeros(0), np.zeros((0, 6)),
                           observer_estimate_map(A, B, *OBS))


def test_riccati_terminal_cost_makes_the_first_input_the_lqr_input():
    # constraints inactive: a huge box, no neighbours, no contraction (Mayne et al. 2000)
    ctl = single_agent(u_max=1e3, terminal_cost=True, embedding=False)
    q, r = 5 * np.eye(6), np.eye(3)
    p_f = solve_discrete_are(A, B, q, r)
    resid = A.T @ p_f @ A - p_f - A.T @ p_f @ B @ np.linalg.solve(r + B.T @ p_f @ B, B.T @ p_f @ A) + q
    assert np.abs(resid).max() <= 1e-9 * np.abs(p_f).max()
    np.testing.assert_allclose(ctl.problem.p_f, p_f, rtol=1e-12)
    k_lqr = np.linalg.solve(r + B.T @ p_f @ B, B.T @ p_f @ A)
    x = np.array([0.3, -0.2, 0.1, 0.01, 0.02, -0.01])
    zero = np.zeros((7, 6))
    sol = ctl.compute(0, x, np.zeros(3), np.zeros(6), zero, np.zeros((6, 3)), np.zeros((0, 6, 6)))
    assert sol.path == "optimal"
    np.testing.assert_allclose(sol.u, -k_lqr @ x, rtol=1e-6, atol=1e-9 * np.abs(k_lqr @ x).max())
    # without the terminal cost the 6-step plan is a different, weaker law
    sol = single_agent(u_max=1e3, embedding=False).compute(0, x, np.zeros(3), np.zeros(6), zero, np.zeros((6, 3)),
                                                          np.zeros((0, 6, 6)))
    assert np.abs(sol.u + k_lqr @ x).max() > 1e-3 * np.abs(k_lqr @ x).max()


def steady_state_error(**kw):
    """Hold a fixed point against a constant disturbance for 150 s; the last position error."""
    ctl = single_agent(**kw)
    f = np.array([0.004, -0.003, 0.002])
    tau = np.zeros((7, 6))
    tau[:, :3] = [1.0, 2.0, -1.0]
    u_n = np.zeros((6, 3))  # tau = A tau up to the orbit's 1e-9 m/s^2 drift
    x = tau[0] + np.array([0.5, -0.3, 0.2, 0, 0, 0])
    obs = Observer(A, B, *OBS, x[None])
    for _ in range(1500):
        x_e, zeta = obs.correction(x[None])
        sol = ctl.compute(0, x, np.zeros(3), zeta[0], tau, u_n, np.zeros((0, 6, 6)))
        assert sol.path == "optimal"
        obs.update(sol.u[None], x_e, zeta)
        x = A @ x + B @ (sol.u + f)
    return float(np.linalg.norm(x[:3] - tau[0, :3]))


def test_observer_estimate_map_is_exact_in_steady_state():
    f = np.array([0.004, -0.003, 0.002])
    obs = Observer(A, B, *OBS, np.zeros((1, 6)))
    x = np.zeros(6)
    for _ in range(400):
        x_e, zeta = obs.correction(x[None])
        obs.update(np.zeros((1, 3)), x_e, zeta)
        x = A @ x + B @ f
    np.testing.assert_allclose(-observer_estimate_map(A, B, *OBS) @ zeta[0], B @ f, rtol=1e-10, atol=1e-16)
    assert np.abs(-zeta[0] - B @ f).max() > 1e-3 * np.abs(B @ f).max()  # SPEC 5's -zeta alone is not


def test_embedding_over_the_horizon_tracks_a_constant_disturbance_without_offset():
    assert steady_state_error(embedding_horizon=True, input_deviation=True, terminal_cost=True) < 1e-5
    # the paper's first-step embedding leaves an offset of the order of f / (Q/R)
    assert steady_state_error() > 1e-3


def test_the_certified_variant_takes_a_damping_alone_with_its_preset_bandwidth(configs_dir):
    import warnings

    from tsnr_cli import load_config
    from tsnr_cli.model.design import auxiliary_gain

    # refused: "needs aux_bandwidth_radps as well", though the preset gives the bandwidth
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = load_config(configs_dir / "f3.yaml", {"controller.variant": "dlmpc-certified",
                                                  "controller.aux_damping": 0.5}).controller
    w = 0.1   # CERTIFIED_BANDWIDTH_RADPS
    assert np.allclose(auxiliary_gain(c), np.hstack([w**2 * np.eye(3), 2 * 0.5 * w * np.eye(3)]))
