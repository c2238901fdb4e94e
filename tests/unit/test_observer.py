"""The observer of SPEC 5: error dynamics, Schur radii of SPEC 12, steady state -zeta = B f."""

import numpy as np
import pytest

from tsnr_cli.model.dynamics import discretise
from tsnr_cli.model.observer import Observer
from tsnr_cli.model.theory import observer_error_matrices, spectral_radius

A, B = discretise(7.2388e-5, 0.1)
I6 = np.eye(6)


def paper_observer(x0, gamma=0.5, c=-0.75):
    return Observer(A, B, gamma * I6, 0.1 * I6, c * I6, -A, x0)


@pytest.mark.parametrize("gamma", [0.1, 0.5, 1.0])
def test_a_chi_is_schur_with_the_reconstructed_signs(gamma):
    a_chi, _ = observer_error_matrices(A, B, gamma * I6, 0.1 * I6, -0.75 * I6, -A)
    assert spectral_radius(a_chi) < 1.0


def test_printed_signs_make_gamma_one_unstable():
    # SPEC 12: with C_psi = +0.75 the radius at gamma = 1 is 1.07
    a_chi, _ = observer_error_matrices(A, B, I6, 0.1 * I6, 0.75 * I6, -A)
    assert spectral_radius(a_chi) == pytest.approx(1.07, abs=5e-3)


def test_error_obeys_the_chi_recursion(rng):
    """chi(k+1) = A_chi chi(k) + B_chi f(k) for an arbitrary input and disturbance sequence."""
    a_chi, b_chi = observer_error_matrices(A, B, 0.5 * I6, 0.1 * I6, -0.75 * I6, -A)
    x = rng.normal(size=(1, 6))
    obs = paper_observer(x)
    obs.x_o = x + rng.normal(scale=0.1, size=(1, 6))
    obs.psi = rng.normal(scale=0.1, size=(1, 6))
    for _ in range(20):
        u = rng.normal(scale=0.02, size=(1, 3))
        f = rng.normal(scale=0.01, size=(1, 3))
        x_e, zeta = obs.correction(x)
        chi = np.hstack([x_e[0], obs.psi[0]])
        obs.update(u, x_e, zeta)
        x = x @ A.T + (u + f) @ B.T
        x_e_next, _ = obs.correction(x)
        assert np.allclose(np.hstack([x_e_next[0], obs.psi[0]]), a_chi @ chi + b_chi @ f[0], atol=1e-14)


def test_constant_disturbance_estimate_converges_to_b_f(rng):
    f = np.array([[0.004, -0.003, 0.002]])
    x = np.zeros((1, 6))
    obs = paper_observer(x)
    for _ in range(200):
        u = rng.uniform(-0.02, 0.02, size=(1, 3))
        x_e, zeta = obs.correction(x)
        obs.update(u, x_e, zeta)
        x = x @ A.T + (u + f) @ B.T
    x_e, zeta = obs.correction(x)
    bf = B @ f[0]
    # analytic steady state of chi = A_chi chi + B_chi f: psi = 0.2 x_e, x_e = B f / 1.15
    assert np.allclose(x_e[0], bf / 1.15, rtol=1e-9, atol=1e-16)
    # the exact steady-state identity -zeta = B f + (A - I) x_e ...
    assert np.allclose(-zeta[0], bf + (A - I6) @ x_e[0], rtol=1e-9, atol=1e-16)
    # ... so -zeta = B f holds exactly on the velocities and up to dt * (B f)_v / 1.15 on the
    # positions (SPEC 5 states it without the O(dt |B f|) position term)
    assert np.allclose(-zeta[0, 3:], bf[3:], rtol=1e-6)
    assert np.allclose(-zeta[0, :3], bf[:3] + 0.1 * bf[3:] / 1.15, rtol=1e-6)
