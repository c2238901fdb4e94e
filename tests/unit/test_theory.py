"""Theorem 1 quantities, feasibility, ultimate bound and tightening (tsnr_cli.model.theory, SPEC 11)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tsnr_cli.model import theory
from tsnr_cli.model.dynamics import discretise

W0, DT = 7.2388e-5, 0.1
I3, I6 = np.eye(3), np.eye(6)
K_PAPER = np.hstack([9.4 * I3, 10.4 * I3])
FBAR_F3 = 0.01 * math.sqrt(3)


@pytest.fixture(scope="module")
def paper_ab():
    return discretise(W0, DT)


def scalar_case(fbar=0.3):
    """n = m = 1: A = 1, B = 0.1, K = 5, D_psi = -0.8, C_psi = -0.5, B_psi = 0.1, A_psi = 0.2."""
    one = lambda v: np.array([[v]])  # noqa: E731
    return dict(a=one(1.0), b=one(0.1), k_gain=one(5.0), a_psi=one(0.2), b_psi=one(0.1),
                c_psi=one(-0.5), d_psi=one(-0.8), q_e=one(1.0), q_chi=np.eye(2), fbar=fbar)


def paper_formula(r, alpha1, alpha2):
    """rho_i as printed (reconstructed): fbar (d3 + sqrt(d3^2 + b (d4 + l2/alpha2))) / b."""
    b = r.delta2 - r.lambda1 / alpha1
    return r.fbar * (r.delta3 + np.sqrt(r.delta3**2 + b * (r.delta4 + r.lambda2 / alpha2))) / b


def random_instance(rng, n=2, m=1):
    a = np.eye(n) + rng.uniform(-0.3, 0.3, (n, n))
    b = rng.uniform(-0.5, 0.5, (n, m))
    k = rng.uniform(-1.0, 1.5, (m, n))
    a_psi = rng.uniform(-0.4, 0.4, (n, n))
    b_psi = rng.uniform(-0.3, 0.3, (n, n))
    c_psi = rng.uniform(-0.5, 0.5, (n, n))
    d_psi = -a + rng.uniform(-0.2, 0.2, (n, n))
    l_e = rng.uniform(-0.5, 0.5, (n, n))
    l_chi = rng.uniform(-0.5, 0.5, (2 * n, 2 * n))
    q_e = np.eye(n) + l_e @ l_e.T
    q_chi = rng.uniform(1.0, 4.0) * np.eye(2 * n) + l_chi @ l_chi.T
    return dict(a=a, b=b, k_gain=k, a_psi=a_psi, b_psi=b_psi, c_psi=c_psi, d_psi=d_psi,
                q_e=q_e, q_chi=q_chi, fbar=rng.uniform(0.01, 1.0))


# ------------------------------------------------------------------ hand-computed case


def test_scalar_case_quantities_match_hand_computation():
    r = theory.theorem1(**scalar_case())
    # A_e = 1 - 0.1*5 = 0.5, B_e = -0.5, Q_e = 1.
    assert r.radius_e == pytest.approx(0.5)
    assert r.delta1 == pytest.approx(1 - 0.25)
    assert r.lambda1 == pytest.approx(0.5 * 0.5)
    assert r.lambda2 == pytest.approx(0.5 * 0.1)
    # A_chi = [[0.2, -0.5], [0.1, 0.2]]: lambda^2 - 0.4 lambda + 0.09 = 0, complex, |lambda| = 0.3.
    assert r.radius_chi == pytest.approx(0.3)
    # A_chi'A_chi = [[0.05, -0.08], [-0.08, 0.29]], so I - A_chi'A_chi - diag(0.25, 0) =
    # [[0.70, 0.08], [0.08, 0.71]] with lambda_min = (1.41 - sqrt(0.01^2 + 4*0.08^2)) / 2.
    d2 = (1.41 - math.sqrt(0.01**2 + 4 * 0.08**2)) / 2
    assert r.delta2 == pytest.approx(d2)
    # B_chi'A_chi - B [B_e, 0] = [0.02, -0.05] - [-0.05, 0] = [0.07, -0.05].
    d3 = math.sqrt(0.07**2 + 0.05**2)
    assert r.delta3 == pytest.approx(d3)
    assert r.delta4 == pytest.approx(0.01 + 0.01)
    d = 0.75 * d2 - 0.25**2
    assert r.feasibility_margin == pytest.approx(d)
    assert r.feasible and r.reason is None
    # Closed-form infimum: D r^2 - 2 fbar P r - fbar^2 S = 0.
    p, s, fbar = 0.75 * d3 + 0.25 * 0.05, 0.75 * 0.02 + 0.05**2, 0.3
    rho = fbar * (p + math.sqrt(p**2 + d * s)) / d
    assert r.rho == pytest.approx(rho, rel=1e-12)
    assert r.alpha1 == pytest.approx(rho * 0.75 / (rho * 0.25 + fbar * 0.05))
    assert r.alpha2 == pytest.approx(fbar * 0.75 / (rho * 0.25 + fbar * 0.05))
    assert 0.75 - 0.25 * r.alpha1 - 0.05 * r.alpha2 == pytest.approx(0.0, abs=1e-12)
    assert r.a == 0.0
    assert r.b == pytest.approx(d2 - 0.25 / r.alpha1)
    assert paper_formula(r, r.alpha1, r.alpha2) == pytest.approx(r.rho, rel=1e-12)


def test_rho_scales_linearly_with_fbar():
    r1 = theory.theorem1(**scalar_case(fbar=0.1))
    r2 = theory.theorem1(**scalar_case(fbar=0.4))
    assert r2.rho == pytest.approx(4 * r1.rho)
    assert r2.alpha1 == pytest.approx(r1.alpha1) and r2.alpha2 == pytest.approx(r1.alpha2)


def test_zero_disturbance_gives_zero_bound_with_strictly_feasible_alphas():
    r = theory.theorem1(**scalar_case(fbar=0.0))
    assert r.feasible and r.rho == 0.0
    assert r.a > 0 and r.b > 0
    assert r.a == pytest.approx(r.delta1 - r.lambda1 * r.alpha1 - r.lambda2 * r.alpha2)


def test_zero_gain_has_lambda1_zero_and_still_a_bound():
    case = scalar_case()
    case["a"] = np.array([[0.6]])
    case["d_psi"] = np.array([[-0.4]])
    case["k_gain"] = np.array([[0.0]])
    r = theory.theorem1(**case)
    assert r.lambda1 == 0.0 and r.delta1 == pytest.approx(1 - 0.36)
    assert r.feasible and r.b == pytest.approx(r.delta2)
    assert paper_formula(r, r.alpha1, r.alpha2) == pytest.approx(r.rho)


def test_lambda1_too_large_is_infeasible_with_its_shortfall():
    case = scalar_case()
    # Q_e = 3.5: delta1 = 3.5 * 0.75, lambda1 = 3.5 * 0.25, and [B_e,0]'Q_e[B_e,0] = 0.875
    # leaves delta2 = lambda_min([[0.075, 0.08], [0.08, 0.71]]) ~ 0.065 > 0.
    case["q_e"] = np.array([[3.5]])
    r = theory.theorem1(**case)
    assert r.delta1 == pytest.approx(2.625) and r.lambda1 == pytest.approx(0.875)
    assert r.delta2 == pytest.approx((0.785 - math.sqrt(0.635**2 + 4 * 0.08**2)) / 2)
    assert r.delta2 > 0
    assert r.lambda1**2 >= r.delta1 * r.delta2
    assert not r.feasible and math.isnan(r.rho) and math.isnan(r.alpha1)
    assert "lambda1^2" in r.reason and f"{r.lambda1**2 - r.delta1 * r.delta2:.4g}" in r.reason


def test_unstable_error_dynamics_fail_delta1_with_reason():
    case = scalar_case()
    case["k_gain"] = np.array([[25.0]])  # A_e = -1.5
    r = theory.theorem1(**case)
    assert r.radius_e == pytest.approx(1.5) and not r.e_schur
    assert r.delta1 == pytest.approx(1 - 2.25)
    assert not r.feasible and "delta1 = -1.25 <= 0" in r.reason


# -------------------------------------------------------------- observer and A_e (paper)


@pytest.mark.parametrize("gamma", [0.1, 0.5, 1.0])
def test_observer_error_matrix_schur_for_paper_signs(paper_ab, gamma):
    a, b = paper_ab
    a_chi, b_chi = theory.observer_error_matrices(a, b, gamma * I6, 0.1 * I6, -0.75 * I6, -a)
    # A + D_psi = 0, so each eigenvalue solves lambda^2 - gamma lambda + 0.075 = 0.
    expected = max(abs(np.roots([1.0, -gamma, 0.075])))
    radius = theory.spectral_radius(a_chi)
    assert radius == pytest.approx(expected, abs=1e-12)
    assert radius < 1
    assert np.array_equal(b_chi, np.vstack([b, np.zeros((6, 3))]))


def test_observer_with_printed_plus_sign_is_not_schur_at_gamma_one(paper_ab):
    a, b = paper_ab
    a_chi, _ = theory.observer_error_matrices(a, b, I6, 0.1 * I6, 0.75 * I6, -a)
    radius = theory.spectral_radius(a_chi)
    assert radius == pytest.approx((1 + math.sqrt(1.3)) / 2, abs=1e-12)
    assert round(radius, 2) == 1.07


def test_paper_gain_makes_a_e_schur_matching_double_integrator(paper_ab):
    a, b = paper_ab
    a_e, b_e = theory.auxiliary_error_matrices(a, b, K_PAPER)
    assert np.allclose(b_e, -b @ K_PAPER) and np.allclose(a_e, a + b_e)
    # At w0 -> 0 each axis is a double integrator: A_e = [[1 - k1 T^2/2, T - k2 T^2/2],
    # [-k1 T, 1 - k2 T]]; the orbital coupling (w0 T ~ 7e-6) moves its roots negligibly.
    k1, k2 = 9.4, 10.4
    tr = 2 - k1 * DT**2 / 2 - k2 * DT
    det = (1 - k1 * DT**2 / 2) * (1 - k2 * DT) + (DT - k2 * DT**2 / 2) * k1 * DT
    expected = max(abs(np.roots([1.0, -tr, det])))
    radius = theory.spectral_radius(a_e)
    assert radius == pytest.approx(expected, abs=1e-5)
    assert radius < 1


def test_paper_parameters_fail_theorem1_and_say_so(paper_ab):
    a, b = paper_ab
    r = theory.theorem1(a, b, K_PAPER, 0.5 * I6, 0.1 * I6, -0.75 * I6, -a, I6, np.eye(12), FBAR_F3)
    assert r.chi_schur and r.e_schur
    # ||A_e||_2 > 1 although A_e is Schur: Q_e = I is no Lyapunov matrix of A_e.
    assert r.delta1 == pytest.approx(1 - np.linalg.norm(a - b @ K_PAPER, 2) ** 2)
    assert r.delta1 < 0 and r.delta2 < 0
    assert not r.feasible
    assert math.isnan(r.rho) and math.isnan(r.alpha1) and math.isnan(r.alpha2)
    assert "delta1" in r.reason and "delta2" in r.reason


# ---------------------------------------------------------- feasibility vs brute force


def test_feasibility_decision_matches_grid_search_over_alphas():
    rng = np.random.default_rng(20260412)
    alpha1 = np.logspace(-5, 5, 801)[:, None]
    alpha2 = np.logspace(-9, 3, 49)[None, :]
    seen = {"feasible": 0, "delta1": 0, "coupling": 0}
    for _ in range(120):
        r = theory.theorem1(**random_instance(rng))
        a = r.delta1 - r.lambda1 * alpha1 - r.lambda2 * alpha2
        b = r.delta2 - r.lambda1 / alpha1
        grid_feasible = bool(np.any((a > 0) & (b > 0)))
        if r.delta1 > 0 and r.delta2 > 0 and 0.9 < r.delta1 * r.delta2 / r.lambda1**2 < 1.1:
            continue  # too close to the boundary for the grid's resolution to decide
        assert r.feasible == grid_feasible, r
        if r.feasible:
            seen["feasible"] += 1
        elif r.delta1 <= 0:
            seen["delta1"] += 1
        else:
            seen["coupling"] += 1
    assert min(seen.values()) >= 3, seen


def test_best_alphas_minimise_the_bound_over_a_grid():
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 5:
        r = theory.theorem1(**random_instance(rng))
        if not r.feasible:
            continue
        checked += 1
        alpha1 = np.logspace(-4, 4, 1201)[:, None]
        alpha2 = np.logspace(-4, 4, 1201)[None, :]
        ok = (r.delta1 - r.lambda1 * alpha1 - r.lambda2 * alpha2 > 0) & (
            r.delta2 - r.lambda1 / alpha1 > 0)
        with np.errstate(invalid="ignore"):
            rho_grid = np.where(ok, paper_formula(r, alpha1, alpha2), np.inf)
        assert np.min(rho_grid) >= r.rho * (1 - 1e-12)
        assert np.min(rho_grid) <= r.rho * 1.01
        assert paper_formula(r, r.alpha1, r.alpha2) == pytest.approx(r.rho, rel=1e-10)
        assert r.b > 0 and r.a == 0.0


# ------------------------------------------------ the inequality the bound comes from


def test_bound_dominates_true_lyapunov_difference_and_rho_is_its_threshold():
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 4:
        case = random_instance(rng)
        r = theory.theorem1(**case)
        if not r.feasible:
            continue
        checked += 1
        a_chi, b_chi = theory.observer_error_matrices(
            case["a"], case["b"], case["a_psi"], case["b_psi"], case["c_psi"], case["d_psi"])
        a_e, b_e = theory.auxiliary_error_matrices(case["a"], case["b"], case["k_gain"])
        q_e, q_chi, b, fbar = case["q_e"], case["q_chi"], case["b"], r.fbar
        n, m = b.shape

        def delta_v(e, chi, f):
            chi1 = chi @ a_chi.T + f @ b_chi.T
            e1 = e @ a_e.T + chi[:, :n] @ b_e.T - f @ b.T
            v = lambda e_, c_: 0.5 * (np.einsum("ki,ij,kj->k", c_, q_chi, c_)  # noqa: E731
                                      + np.einsum("ki,ij,kj->k", e_, q_e, e_))
            return v(e1, chi1) - v(e, chi)

        # A strictly feasible alpha pair besides the best one (a > 0).
        alphas = [(r.alpha1, r.alpha2), (r.alpha1 * 0.9, r.alpha2 * 0.5)]
        k = 4000
        scale = 10 * r.rho
        e = rng.normal(size=(k, n)) * rng.uniform(0, scale, (k, 1))
        chi = rng.normal(size=(k, 2 * n)) * rng.uniform(0, scale, (k, 1))
        f = rng.normal(size=(k, m))
        f *= fbar * np.where(rng.random((k, 1)) < 0.5, 1.0, rng.random((k, 1))) / np.linalg.norm(
            f, axis=1, keepdims=True)
        dv = delta_v(e, chi, f)
        ne, nc = np.linalg.norm(e, axis=1), np.linalg.norm(chi, axis=1)
        for a1, a2 in alphas:
            a = r.delta1 - r.lambda1 * a1 - r.lambda2 * a2
            b_ = r.delta2 - r.lambda1 / a1
            c = 0.5 * (r.delta4 + r.lambda2 / a2) * fbar**2
            assert a >= -1e-12 and b_ > 0
            bound = -0.5 * a * ne**2 - 0.5 * b_ * nc**2 + r.delta3 * fbar * nc + c
            assert np.all(dv <= bound + 1e-12 * (1 + np.abs(bound)))
        # rho is the root of the chi part at the best alphas: zero there, negative beyond.
        c = 0.5 * (r.delta4 + r.lambda2 / r.alpha2) * fbar**2
        g = lambda x: -0.5 * r.b * x**2 + r.delta3 * fbar * x + c  # noqa: E731
        assert g(r.rho) == pytest.approx(0.0, abs=1e-12 * (1 + c))
        assert g(0.99 * r.rho) > 0 > g(1.01 * r.rho)
        outside = nc > r.rho
        assert outside.sum() > k // 2
        assert np.all(dv[outside] < 0)


# ------------------------------------------------------------------------- tightening


def test_tightened_interval_cases():
    assert theory.tightened_interval(10.0, 15.0, 1.0) == (11.0, 14.0, True)
    assert theory.tightened_interval(10.0, 15.0, 2.5) == (12.5, 12.5, True)
    lo, hi, nonempty = theory.tightened_interval(10.0, 15.0, 3.0)
    assert (lo, hi, nonempty) == (13.0, 12.0, False)
    lo, hi, nonempty = theory.tightened_interval(10.0, 15.0, float("nan"))
    assert math.isnan(lo) and math.isnan(hi) and not nonempty
    with pytest.raises(ValueError, match="non-negative"):
        theory.tightened_interval(10.0, 15.0, -0.1)
    with pytest.raises(ValueError, match="r_min <= r_max"):
        theory.tightened_interval(15.0, 10.0, 0.1)


def test_pairwise_rho_sums_agent_bounds():
    rho = {1: 0.1, 2: 0.25, 3: float("nan")}
    out = theory.pairwise_rho(rho, [(1, 2), (2, 1), (2, 3)])
    assert list(out) == [(1, 2), (2, 1), (2, 3)]
    assert out[(1, 2)] == pytest.approx(0.35) and out[(2, 1)] == pytest.approx(0.35)
    assert math.isnan(out[(2, 3)])
    with pytest.raises(ValueError, match="agent"):
        theory.pairwise_rho(rho, [(1, 4)])
    pairs = theory.tighten_pairs(rho, [(1, 2), (2, 3)], 10.0, 15.0)
    assert pairs[0].lo == pytest.approx(10.35) and pairs[0].hi == pytest.approx(14.65)
    assert pairs[0].nonempty and not pairs[1].nonempty


# ------------------------------------------------------------------------- reporting


def test_report_table_and_json_for_mixed_agents(paper_ab):
    a, b = paper_ab
    bad = theory.theorem1(a, b, K_PAPER, 0.5 * I6, 0.1 * I6, -0.75 * I6, -a, I6, np.eye(12),
                          FBAR_F3)
    good = theory.theorem1(**scalar_case())
    pairs = theory.tighten_pairs({"a1": good.rho, "a2": bad.rho}, [("a1", "a2"), ("a1", "a1")],
                                 10.0, 15.0)
    text = theory.format_check_table([good, bad], ["a1", "a2"], pairs)
    assert "Theorem 1 conditions DO NOT HOLD for agent(s) a2 (1 of 2)" in text
    assert bad.reason in text
    assert "undefined" in text and "a1-a2" in text
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.strip()}
    assert rows["feasible"][1:3] == ["yes", "no"]
    assert float(rows["rho"][1]) == pytest.approx(good.rho, rel=1e-4) and rows["rho"][2] == "-"
    d = theory.check_to_dict([good, bad], ["a1", "a2"], pairs)
    round_trip = json.loads(json.dumps(d, allow_nan=False))
    assert round_trip["theorem1_holds"] is False
    assert round_trip["agents"][1]["rho"] is None and round_trip["agents"][1]["feasible"] is False
    assert round_trip["agents"][0]["rho"] == pytest.approx(good.rho)
    assert round_trip["pairs"][0]["rho_ij"] is None and round_trip["pairs"][1]["nonempty"] is True
    all_good = theory.format_check_table([good], ["1"])
    assert "Theorem 1 conditions HOLD for every agent." in all_good


def test_inputs_are_validated():
    case = scalar_case()
    with pytest.raises(ValueError, match="Q_chi must be symmetric"):
        theory.theorem1(**{**case, "q_chi": np.array([[1.0, 0.5], [0.0, 1.0]])})
    with pytest.raises(ValueError, match="K must have shape"):
        theory.theorem1(**{**case, "k_gain": np.ones((1, 2))})
    with pytest.raises(ValueError, match="fbar"):
        theory.theorem1(**{**case, "fbar": -1.0})
    with pytest.raises(ValueError, match="square"):
        theory.spectral_radius(np.ones((2, 3)))
    with pytest.raises(ValueError, match="labels"):
        theory.format_check_table([theory.theorem1(**case)], ["1", "2"])
