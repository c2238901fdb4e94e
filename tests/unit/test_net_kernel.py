"""Physics of the lumped-mass kernel on small systems built from the same code as the net.

Analytic references: a mass pair on a spring oscillates at sqrt(k / mu) with damping ratio
c / (2 sqrt(k mu)); a lumped chain carries long waves at sqrt(E / rho) (its dispersion
relation omega = 2 sqrt(k/m) sin(kappa l / 2)); a chain towed at constant acceleration
carries, in steady state, the mass behind each element times that acceleration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tsnr_cli.model.disturbances import Disturbance, component_tables
from tsnr_cli.plants.net import LumpedSystem, kelvin_voigt
from tsnr_cli.plants.net_kernel import critical_hw

RHO, E_MOD, RADIUS = 1440.0, 124e9, 0.005
AREA = math.pi * RADIUS**2


def pair(m1=2.0, m2=3.0, k=1.0e4, c=0.0, gap=1.0, l0=1.0, vel=None):
    """Two bodies on the x axis joined by one element, both actuated (act_scale 1)."""
    pos = np.array([[0.0, 0.0, 0.0], [gap, 0.0, 0.0]])
    return LumpedSystem(pos=pos, vel=np.zeros((2, 3)) if vel is None else vel, mass=np.array([m1, m2]),
                        ea=[0], eb=[1], l0=[l0], k=[k], c=[c], act_idx=np.arange(2), act_scale=np.ones(2))


def chain(n_nodes, seg, xi, strain=0.0, pinned=(), w0=0.0):
    """A straight line of lumped cable nodes along x with the SPEC 9 mass and element laws."""
    n_el = n_nodes - 1
    l0 = np.full(n_el, seg)
    ea, eb = np.arange(n_el), np.arange(1, n_nodes)
    mass = np.zeros(n_nodes)
    np.add.at(mass, ea, 0.5 * RHO * AREA * l0)
    np.add.at(mass, eb, 0.5 * RHO * AREA * l0)
    mass_free = mass.copy()
    for p in pinned:
        mass[p] = np.inf
    k, c = kelvin_voigt(mass_free, ea, eb, l0, E_MOD, AREA, xi)
    pos = np.zeros((n_nodes, 3))
    pos[:, 0] = np.arange(n_nodes) * seg * (1.0 + strain)
    return LumpedSystem(pos=pos, vel=np.zeros((n_nodes, 3)), mass=mass, ea=ea, eb=eb, l0=l0, k=k, c=c, w0=w0,
                        element_mass=RHO * AREA * l0), mass_free


def test_slack_element_exerts_exactly_zero_force():
    # shorter than l0 and closing fast: no force at all, so both bodies coast exactly
    vel = np.array([[0.3, 0.1, 0.0], [-0.4, 0.0, 0.2]])
    s = pair(gap=0.5, vel=vel, c=50.0)
    p0 = s.pos.copy()
    s.advance(0.0, 1e-4, 200)
    np.testing.assert_array_equal(s.vel, vel)
    np.testing.assert_allclose(s.pos, p0 + 200 * 1e-4 * vel, rtol=0, atol=1e-13)  # summation round-off
    tension, energy = s.element_state()
    assert tension[0] == 0.0 and energy[0] == 0.0
    # exactly at rest length and separating: still zero
    s = pair(gap=1.0, vel=np.array([[-1e-3, 0, 0], [1e-3, 0, 0]]))
    assert s.element_state()[0][0] == 0.0


def test_taut_element_whose_damper_would_push_goes_limp():
    # stretched by 1 um but closing at 1 m/s: k dl + c ldot < 0, a cable cannot push
    s = pair(gap=1.0 + 1e-6, vel=np.array([[0.5, 0, 0], [-0.5, 0, 0]]), c=100.0)
    assert s.element_state()[0][0] == 0.0
    f, _ = s.advance(0.0, 1e-7, 1)
    assert np.all(f[:, 0] == 0.0)


def test_taut_pair_oscillates_at_sqrt_k_over_reduced_mass():
    m1, m2, k, xi = 2.0, 3.0, 1.0e4, 0.05
    mu = m1 * m2 / (m1 + m2)
    c = 2.0 * xi * math.sqrt(mu * k)
    force = 50.0                          # pulls the two apart: static stretch 5 mm
    static = force / k
    s = pair(m1, m2, k, c, gap=1.0 + 0.5 * static)
    ext = np.array([[-force / m1, 0, 0], [force / m2, 0, 0]])
    omega = math.sqrt(k / mu)
    h = 0.002 / omega                     # h omega = 0.002: discretisation error ~1e-7
    n_rec, per = 4000, 10
    stretch = np.empty(n_rec)
    for i in range(n_rec):
        s.advance(i * per * h, h, per, ext)
        stretch[i] = s.pos[1, 0] - s.pos[0, 0] - 1.0
    assert np.all(stretch > 0.0)          # stays taut throughout: a linear oscillator
    dev = stretch - static
    t = (np.arange(n_rec) + 1) * per * h
    # upward zero crossings give the damped period; successive maxima the decay rate
    up = np.where((dev[:-1] < 0) & (dev[1:] >= 0))[0]
    t_up = t[up] - dev[up] * (t[up + 1] - t[up]) / (dev[up + 1] - dev[up])
    omega_d = 2 * math.pi / np.mean(np.diff(t_up))
    assert omega_d == pytest.approx(omega * math.sqrt(1 - xi**2), rel=2e-5)
    peaks = [dev[a:b].max() for a, b in zip(up[:-1], up[1:])]
    decay = np.log(peaks[0] / peaks[-1]) / (t_up[len(peaks) - 1] - t_up[0])
    assert decay == pytest.approx(xi * omega, rel=1e-3)


@pytest.mark.parametrize("xi", [0.0, 0.2])
def test_stability_limit_is_exact_for_a_single_mode(xi):
    # a 1 kg mass on a spring to a pinned anchor, pre-stretched by a constant pull so that it
    # never goes slack: exactly the damped test equation behind critical_hw
    k, m, pull, v0 = 1.0e6, 1.0, 1.0e3, 1e-6
    c = 2 * xi * math.sqrt(k * m)
    s = LumpedSystem(pos=[[0, 0, 0], [1.0, 0, 0]], vel=np.zeros((2, 3)), mass=[np.inf, m], ea=[0], eb=[1],
                     l0=[1.0], k=[k], c=[c], act_idx=[1], act_scale=[1.0])
    h_lim, omega, xi_lim = s.stability_limit()
    assert omega == pytest.approx(1e3) and xi_lim == pytest.approx(xi)
    assert h_lim == pytest.approx(critical_hw(xi) / 1e3, rel=1e-12)
    ext = np.array([[pull / m, 0, 0]])

    def growth(h, n):
        # start on the static stretch with a tiny velocity (amplitude 1e-9 m against a
        # 1e-3 m pre-stretch: taut for a growth of 1e6); v^2 + w^2 (1 - (h w)^2 / 4) x^2
        # is exactly conserved by velocity Verlet on an undamped oscillator
        s.pos[1] = [1.0 + pull / k, 0, 0]
        s.vel[1] = [v0, 0, 0]
        s.advance(0.0, h, n, ext)
        x = s.pos[1, 0] - 1.0 - pull / k
        return (s.vel[1, 0] ** 2 + omega**2 * (1 - (h * omega) ** 2 / 4) * x**2) / v0**2

    assert growth(0.99 * h_lim, 4000) <= 1.0 + 1e-6
    assert growth(1.02 * h_lim, 150) > 1e6


def test_critical_hw_matches_eigenvalues_of_the_scheme():
    # one sub-step of the kernel's scheme on q'' = -q - 2 xi q', state (q, v, a, a_prev)
    for xi in (0.0, 0.1, 0.2, 0.7, 1.5):
        def radius(hw):
            mat = np.zeros((4, 4))
            for j in range(4):
                q, v, a, a_prev = np.eye(4)[j]
                vh = v + hw / 2 * a
                q1 = q + hw * vh
                a1 = -q1 - 2 * xi * (vh + hw / 4 * (a + a_prev))
                mat[:, j] = [q1, vh + hw / 2 * a1, a1, a]
            return max(abs(np.linalg.eigvals(mat)))

        hc = critical_hw(xi)
        # stable everywhere below the limit, not only just below it
        assert max(radius(f * hc) for f in np.linspace(0.01, 0.999, 200)) <= 1.0 + 1e-9
        assert radius(1.001 * hc) > 1.0 + 1e-6


@pytest.mark.parametrize("generic", [False, True])
def test_calls_in_sequence_integrate_exactly_like_one_long_call(generic):
    # the carried history (last acceleration, predicted velocity) makes a control step's
    # split into calls invisible, so the stability limit of the scheme holds for any number
    # of sub-steps per call (recomputing the start's forces with the velocity itself would
    # lower it: measured spectral radius 1.39 at 0.95 of the limit with a few sub-steps per call)
    ext = np.array([[-30.0, 0, 0], [30.0, 0, 0]])
    one, _, h = _taut_line(0.95, 0.5)
    one.advance(0.0, h, 12, ext, generic=generic)
    split, _, _ = _taut_line(0.95, 0.5)
    for i in range(4):
        split.advance(3 * i * h, h, 3, ext, generic=generic)
    np.testing.assert_array_equal(split.pos, one.pos)
    np.testing.assert_array_equal(split.vel, one.vel)


@pytest.mark.parametrize("generic", [False, True])
def test_predictor_history_is_carried_only_while_the_state_is_untouched(generic):
    # the predictor uses the acceleration of the sub-step before, carried from one advance
    # to the next; a state set from outside (or another sub-step) must start a new history,
    # exactly as a fresh system would
    def line():
        s, _, h = _taut_line(0.5, 0.5)
        return s, h

    s, h = line()
    s.advance(0.0, h, 40, generic=generic)
    mid_pos, mid_vel = s.pos.copy(), s.vel.copy()
    s.advance(40 * h, h, 40, generic=generic)            # continues the history
    fresh, _ = line()
    fresh.pos[:], fresh.vel[:] = mid_pos, mid_vel
    fresh.advance(40 * h, h, 40, generic=generic)        # starts one
    assert not np.array_equal(s.pos, fresh.pos)           # the history did change the result
    np.testing.assert_allclose(s.pos, fresh.pos, rtol=0, atol=1e-5)   # a first-sub-step O(h^2): 2e-7 m

    s.pos[:], s.vel[:] = mid_pos, mid_vel                 # set from outside: restart
    s.advance(40 * h, h, 40, generic=generic)
    np.testing.assert_array_equal(s.pos, fresh.pos)
    np.testing.assert_array_equal(s.vel, fresh.vel)


def _taut_line(h_frac, w0):
    """A five-body line pulled apart at both ends, with transverse motion, damping and f2."""
    n = 5
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * 1.001
    vel = np.zeros((n, 3))
    vel[:, 1] = [0.0, 0.3, -0.2, 0.25, 0.0]
    vel[:, 2] = [0.1, -0.1, 0.0, 0.05, -0.05]
    mass = np.array([2.0, 0.5, 0.7, 0.5, 2.0])
    ea, eb = np.arange(n - 1), np.arange(1, n)
    k, c = kelvin_voigt(mass, ea, eb, np.ones(n - 1), 1.0e4, 1.0, 0.1)
    s = LumpedSystem(pos=pos, vel=vel, mass=mass, ea=ea, eb=eb, l0=np.ones(n - 1), k=k, c=c, w0=w0,
                     act_idx=[0, 4], act_scale=[1.0, 1.0])
    terms, comps = component_tables("f2", scale=20.0)
    dist = Disturbance(2, terms, comps, 0.0, np.zeros(3), 0, 0.1)
    h = h_frac * s.stability_limit()[0]
    return s, dist, h


def test_halving_the_substep_reduces_the_error_fourfold():
    # second order with damping, Coriolis and a disturbance evaluated at every sub-step:
    # successive differences of solutions at h, h/2, h/4 shrink by 2^2
    w0 = 0.5
    ext = np.array([[-30.0, 0, 0], [30.0, 0, 0]])
    finals = []
    for refine in (1, 2, 4):
        s, dist, h0 = _taut_line(0.2, w0)
        h = h0 / refine
        nsub = int(round(0.5 / h0)) * refine
        s.advance(0.0, h, nsub, ext, dist)
        assert np.all(s.element_state()[0] > 0)   # taut throughout: a smooth problem
        finals.append(np.concatenate([s.pos.ravel(), s.vel.ravel()]))
    e1 = np.linalg.norm(finals[0] - finals[1])
    e2 = np.linalg.norm(finals[1] - finals[2])
    assert e1 > 1e-9
    assert 3.6 < e1 / e2 < 4.4, f"observed ratio {e1 / e2:.3f}, second order gives 4"


def test_longitudinal_pulse_travels_at_bar_speed():
    # 200 nodes of 5 cm, pre-stretched between pinned ends; a smooth velocity bump at node
    # 40 splits into two pulses travelling at sqrt(E / rho) (9280 m/s)
    seg, n = 0.05, 200
    s, _ = chain(n, seg, xi=0.0, strain=1e-4, pinned=(0, n - 1))
    x = np.arange(n)
    s.vel[:, 0] = 0.01 * np.exp(-0.5 * ((x - 40) / 6.0) ** 2)
    s.vel[[0, n - 1], 0] = 0.0
    h = 0.9 * s.stability_limit()[0]
    c_bar = math.sqrt(E_MOD / RHO)

    def peak_position():
        right = s.vel[50:, 0]   # only the pulse moving towards larger x
        i = int(np.argmax(right))
        # parabolic refinement of the peak between nodes
        y0, y1, y2 = right[i - 1], right[i], right[i + 1]
        return (50 + i + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) * seg * (1 + 1e-4)

    nsub = int(round(4e-4 / h))
    s.advance(0.0, h, nsub)
    x1 = peak_position()
    s.advance(nsub * h, h, nsub)
    x2 = peak_position()
    speed = (x2 - x1) / (nsub * h)
    assert speed == pytest.approx(c_bar, rel=0.01)
    assert np.min(s.element_state()[0]) > 0.0   # the line stayed taut


def test_towed_line_carries_mass_behind_times_acceleration():
    # a heavy tug tows a 3 m cable of 10 segments at 0.02 m/s^2; axial damping settles the
    # line and every element then carries the mass behind it times the acceleration
    n, seg, acc = 11, 0.3, 0.02
    s, mass = chain(n, seg, xi=0.1)
    tug = 1.0e4
    s.mass[0] = tug
    s.__post_init__()
    s.act_idx = np.array([0])
    s.act_scale = np.array([1.0])
    s.pos[:, 0] = -s.pos[:, 0]           # the line trails the tug along -x
    ea, eb = s.eb.copy(), s.ea.copy()    # keep end a ahead of end b (orientation is free)
    s.ea, s.eb = ea, eb
    s.__post_init__()
    h = 0.9 * s.stability_limit()[0]
    # stiffness-proportional damping is light in the lowest axial mode (xi ~ 0.016 at
    # 4900 rad/s, decay time ~13 ms): 0.3 s settles it to round-off
    s.advance(0.0, h, int(0.3 / h), np.array([[acc, 0, 0]]))
    tension, _ = s.element_state()
    behind = np.array([mass[i + 1:].sum() for i in range(n - 1)])
    # the tug's share of the first element is inside the tug's body mass, not behind it;
    # atol: the stretches are ~2e-10 m, and a position round-off of ~1e-15 m times
    # k = 3.2e7 N/m is ~3e-8 N
    expected = behind * acc * tug / (tug + mass[1:].sum())
    np.testing.assert_allclose(tension, expected, rtol=1e-6, atol=3e-8)
    assert tension.sum() > 10 * 3e-8 * len(tension)


def test_kinetic_energy_counts_free_bodies_only():
    # 1/2 sum m |v|^2 over the free bodies; a pinned body (infinite mass) moving adds nothing
    vel = np.array([[3.0, 0.0, 4.0], [1.0, 2.0, 2.0], [0.5, 0.0, 0.0]])
    s = LumpedSystem(pos=np.zeros((3, 3)), vel=vel, mass=[2.0, np.inf, 4.0], ea=[0], eb=[2], l0=[1.0], k=[1.0],
                     c=[0.0], act_idx=[0], act_scale=[1.0])
    assert s.kinetic_energy() == pytest.approx(0.5 * (2.0 * 25.0 + 4.0 * 0.25), rel=1e-15)
    assert s.kinetic_energy(slice(1, None)) == pytest.approx(0.5 * 4.0 * 0.25, rel=1e-15)
