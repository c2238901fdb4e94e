"""Hill dynamics, ZOH discretisation and references against independent closed forms."""

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from tsnr_cli.model.dynamics import (
    TRAJECTORY_1, TRAJECTORY_2, Reference, Term, cw_transition, discretise, hill_matrices,
    reference_inputs, reference_states,
)

W0 = 7.2388e-5


@pytest.mark.parametrize("w0,dt", [(W0, 0.1), (W0, 10.0), (1e-3, 60.0), (1.1e-3, 600.0)])
def test_zoh_state_matrix_is_the_clohessy_wiltshire_transition(w0, dt):
    a, _ = discretise(w0, dt)
    phi = cw_transition(w0, dt)
    assert np.max(np.abs(a - phi)) < 1e-9 * max(1.0, np.abs(phi).max())


@pytest.mark.parametrize("w0,dt", [(W0, 0.1), (1e-3, 100.0)])
def test_zoh_input_matrix_is_the_integral_of_the_transition(w0, dt):
    _, bhat = hill_matrices(w0)
    _, b = discretise(w0, dt)
    integral, _ = quad_vec(lambda s: cw_transition(w0, s) @ bhat, 0.0, dt, epsabs=1e-13)
    assert np.max(np.abs(b - integral)) < 1e-9 * np.abs(integral).max()


def test_zero_rate_is_a_double_integrator():
    a, b = discretise(0.0, 0.5)
    assert np.allclose(a, np.block([[np.eye(3), 0.5 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]]))
    assert np.allclose(b, np.vstack([0.125 * np.eye(3), 0.5 * np.eye(3)]))


def test_continuous_matrices_encode_hill_equations():
    a, b = hill_matrices(2.0)
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    xdot = a @ x + b @ np.array([0.1, 0.2, 0.3])
    # xdd = 3 w^2 x + 2 w yd + ux ; ydd = -2 w xd + uy ; zdd = -w^2 z + uz
    assert np.allclose(xdot, [4, 5, 6, 3 * 4 * 1 + 2 * 2 * 5 + 0.1, -2 * 2 * 4 + 0.2, -4 * 3 + 0.3])


@pytest.mark.parametrize("ref", [TRAJECTORY_1, TRAJECTORY_2])
def test_reference_derivatives_match_finite_differences(ref):
    t = np.linspace(0.0, 150.0, 301)
    h = 1e-4
    fd_v = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
    fd_a = (ref.velocity(t + h) - ref.velocity(t - h)) / (2 * h)
    assert np.max(np.abs(fd_v - ref.velocity(t))) < 1e-7
    assert np.max(np.abs(fd_a - ref.acceleration(t))) < 1e-7


def test_trajectory1_is_the_paper_formula():
    t = np.array([0.0, 12.5, 99.0])
    expect = np.stack([0.004 * t**2, 4 * np.cos(0.04 * t), 3.5 * np.sin(0.05 * t)], axis=-1)
    assert np.allclose(TRAJECTORY_1.position(t), expect)
    t2 = np.array([0.0, 75.0, 150.0])
    expect2 = np.stack([20 * np.sin(np.pi * t2 / 150), 20 - 20 * np.cos(np.pi * t2 / 150), 0.0005 * t2**2], axis=-1)
    assert np.allclose(TRAJECTORY_2.position(t2), expect2)


def test_reference_inputs_make_the_reference_a_trajectory_of_the_model():
    a, b = discretise(W0, 0.1)
    offsets = np.array([[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6]], dtype=float)
    tau = reference_states(TRAJECTORY_1, offsets, np.arange(1001) * 0.1)
    u_n = reference_inputs(a, b, tau)
    resid = tau[1:] - tau[:-1] @ a.T - u_n @ b.T
    # least squares: the residual is orthogonal to range(B) ...
    assert np.max(np.abs(resid @ b)) < 1e-15
    # ... and small: the trajectory's jerk over one step (|r'''| dt^3 / 12 ~ 1e-7 m)
    assert np.max(np.abs(resid)) < 1e-5
    # u_n approximates the reference acceleration minus the Hill terms
    assert np.allclose(u_n[:, 0, 0], 0.008 - 3 * W0**2 * tau[:-1, 0, 0] - 2 * W0 * tau[:-1, 0, 4], atol=2e-4)


def test_reference_inputs_are_exact_for_a_free_cw_orbit_with_constant_thrust():
    w0, dt = 1e-3, 1.0
    a, b = discretise(w0, dt)
    u = np.array([1e-4, -2e-4, 3e-5])
    x = [np.array([10.0, 0, 5, 0, -0.02, 0])]
    for _ in range(50):
        x.append(a @ x[-1] + b @ u)
    tau = np.array(x)[:, None, :]
    u_n = reference_inputs(a, b, tau)
    assert np.allclose(u_n[:, 0], u, atol=1e-12)


def test_custom_reference_terms_and_derivatives():
    ref = Reference(((Term("poly", coeffs=(1.0, 2.0, 3.0)),), (Term("sin", amplitude=2.0, omega=0.5, phase=0.3),),
                     (Term("cos", amplitude=1.5, omega=0.2),)))
    t = np.array([0.0, 1.0, 4.0])
    assert np.allclose(ref.position(t)[:, 0], 1 + 2 * t + 3 * t**2)
    assert np.allclose(ref.velocity(t)[:, 1], 2 * 0.5 * np.cos(0.5 * t + 0.3))
    assert np.allclose(ref.acceleration(t)[:, 2], -1.5 * 0.04 * np.cos(0.2 * t))
    assert np.allclose(ref.acceleration(t)[:, 0], 6.0)


def test_van_loan_matches_the_series_definition():
    ahat, bhat = hill_matrices(1e-3)
    _, b = discretise(1e-3, 3.0)
    # B = A^-1 (e^{A T} - I) Bhat is singular-safe only via the augmented matrix; check with a fine sum
    s = np.linspace(0, 3.0, 1001)
    vals = np.array([expm(ahat * si) @ bhat for si in s])
    trap = np.trapezoid(vals, s, axis=0)
    assert np.max(np.abs(trap - b)) < 1e-6
