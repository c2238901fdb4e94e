"""The SPEC 9 net plant: geometry, masses, sub-step choice, conservation laws, the API."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from tsnr_cli.model.disturbances import Disturbance, component_tables
from tsnr_cli.errors import ConfigError, SimulationError
from tsnr_cli.plants.net import NetPlant, build_net, choose_substep
from tsnr_cli.plants.net_kernel import critical_hw

# SPEC 2 initial positions (a slightly irregular 12 m square in the y-z plane)
P0 = np.array([(0, -6, 5), (0, -5, -5.5), (0, 6, -5), (0.5, 5, 5)], dtype=float)
RHO_A_L0 = 1440.0 * math.pi * 0.005**2 * 1.0


def net_cfg(**kw):
    d = dict(side_m=8.0, mesh_m=1.0, cable_length_m=3.0, cable_segments=1, density_kgpm3=1440.0,
             youngs_modulus_pa=124e9, radius_m=0.005, damping_ratio=0.1, spacecraft_mass_kg=20.0,
             substep_s=None, substep_safety=0.9, record_every=1)
    d.update(kw)
    return SimpleNamespace(**d)


def x0_of(pos=P0):
    return np.hstack([pos, np.zeros((len(pos), 3))])


def energy(s):
    return s.kinetic_energy() + s.element_state()[1].sum()


def test_paper_net_geometry_and_masses():
    lay = build_net(net_cfg(), P0, 0.0)
    s, m = lay.system, 4
    assert lay.grid_shape == (9, 9) and s.n_bodies == 4 + 81 and s.ea.size == 144 + 4
    grid = s.mass[m:].reshape(9, 9)
    # SPEC 9: 2 rho A l0 inside, 3/2 on edges, 1 at corners, plus half of a 3 m cable there
    np.testing.assert_allclose(grid[1:-1, 1:-1], 2 * RHO_A_L0, rtol=1e-12)
    np.testing.assert_allclose(grid[0, 1:-1], 1.5 * RHO_A_L0, rtol=1e-12)
    np.testing.assert_allclose(grid[[0, 0, -1, -1], [0, -1, 0, -1]], (1 + 1.5) * RHO_A_L0, rtol=1e-12)
    np.testing.assert_allclose(s.mass[:m], 20.0 + 1.5 * RHO_A_L0, rtol=1e-12)
    net_pos = s.pos[m:]
    np.testing.assert_allclose(net_pos.mean(axis=0), P0.mean(axis=0), atol=1e-12)
    # flat in the best-fit plane of the spacecraft, unstretched, at rest
    assert np.ptp((net_pos - P0.mean(axis=0)) @ lay.normal) < 1e-12
    _, sv, vt = np.linalg.svd(P0 - P0.mean(axis=0))
    assert abs(abs(vt[2] @ lay.normal) - 1) < 1e-12
    lengths = np.linalg.norm(s.pos[s.eb] - s.pos[s.ea], axis=1)
    assert np.all(lengths <= s.l0 * (1 + 1e-12))
    np.testing.assert_allclose(lengths[:144], 1.0, rtol=1e-12)
    # every spacecraft is tied to its nearest corner, a different one each
    corners = lay.cable_nodes[:, 0]
    assert len(set(corners)) == 4
    for i in range(4):
        d = np.linalg.norm(net_pos[[0, 8, 80, 72]] - P0[i], axis=1)
        assert np.isclose(np.linalg.norm(net_pos[corners[i]] - P0[i]), d.min())
    # k = E A / l0, c = 2 xi sqrt(m_ij k) on an interior element (reduced mass m0)
    k = 124e9 * math.pi * 0.005**2
    inner = np.where((s.mass[s.ea] == s.mass[s.eb]) & np.isclose(s.mass[s.ea], 2 * RHO_A_L0))[0][0]
    assert s.k[inner] == pytest.approx(k) and s.c[inner] == pytest.approx(0.2 * math.sqrt(RHO_A_L0 * k))


def test_bigger_net_longer_segmented_cables_without_code_changes():
    far = P0 * 1.3
    lay = build_net(net_cfg(side_m=10.0, cable_length_m=5.0, cable_segments=4), far, 0.0)
    s = lay.system
    assert lay.grid_shape == (11, 11) and s.ea.size == 2 * 11 * 10 + 4 * 4
    assert s.n_bodies == 4 + 121 + 4 * 3 and lay.cable_nodes.shape == (4, 4)
    rho_a = RHO_A_L0
    total = s.mass[4:].sum() + (s.mass[:4] - 20.0).sum()
    assert total == pytest.approx(rho_a * (2 * 11 * 10 * 1.0 + 4 * 5.0), rel=1e-12)
    np.testing.assert_allclose(s.mass[:4], 20.0 + rho_a * 5.0 / 8, rtol=1e-12)


@pytest.mark.parametrize("change, field, words", [
    (dict(cable_length_m=2.0), "net.cable_length_m", "stretched"),
    (dict(substep_s=1e-3), "net.substep_s", "stability limit"),
])
def test_what_only_the_net_decides_is_refused_with_the_field_named(change, field, words):
    with pytest.raises(ConfigError, match=words) as info:
        NetPlant(net_cfg(**change), 0.0, 0.1, x0_of(), None)
    assert info.value.field == field


@pytest.mark.parametrize("change, words", [
    (dict(side_m=8.5), "must be a whole number"),
    (dict(radius_m=-1.0), "greater than 0"),
    (dict(cable_segments=0), "greater than or equal to 1"),
    (dict(damping_ratio=-0.1), "greater than or equal to 0"),
    (dict(substep_safety=1.5), "less than or equal to 1"),
])
def test_field_ranges_are_the_schemas(change, words):
    from pydantic import ValidationError

    from tsnr_cli.config.schema import NetConfig

    with pytest.raises(ValidationError, match=words):
        NetConfig(**{**vars(net_cfg()), **change})


def test_three_spacecraft_are_refused():
    with pytest.raises(ConfigError, match="4 spacecraft, got 3") as info:
        NetPlant(net_cfg(), 0.0, 0.1, x0_of(P0[:3]), None)
    assert info.value.field == "simulation.plant"


def test_substep_choice():
    plant = NetPlant(net_cfg(), 0.0, 0.1, x0_of(), None)
    # element bound of the paper net: interior element with end shares m0/2, xi_e = 2 xi
    k = 124e9 * math.pi * 0.005**2
    omega = 2 * math.sqrt(k / RHO_A_L0)
    assert plant.h_limit == pytest.approx(critical_hw(0.2) / omega, rel=1e-12)
    assert plant.substep_s <= 0.9 * plant.h_limit
    assert plant.nsub * plant.substep_s == pytest.approx(0.1, rel=1e-12)
    assert plant.nsub == math.ceil(0.1 / (0.9 * plant.h_limit))
    h, n = choose_substep(1e-4, 0.1, 3.3e-5, 0.9)     # a request is shortened to divide dt
    assert n == 3031 and h <= 3.3e-5
    h_damped = choose_substep(1e-4, 0.1, None, 0.9, 0.1)[0]
    h_undamped = choose_substep(1e-4, 0.1, None, 0.9, 0.0)[0]
    assert h_undamped == pytest.approx(0.5 * h_damped, rel=1e-3)


def taut_drum(xi):
    """The paper net with its boundary nodes pinned and 1e-4 pre-strain: taut, smooth."""
    lay = build_net(net_cfg(damping_ratio=xi), P0, 0.0)
    s = lay.system
    c0 = s.pos[4:].mean(axis=0)
    s.pos[4:] = c0 + (s.pos[4:] - c0) * (1 + 1e-4)
    grid = np.arange(81).reshape(9, 9)
    edge = 4 + np.concatenate([grid[0], grid[-1], grid[1:-1, 0], grid[1:-1, -1]])
    h = s.stability_limit()[0]          # of the free net; pinning only lowers frequencies
    s.mass[edge] = np.inf
    s.mass[:4] = np.inf
    s.__post_init__()
    s.vel[4:] = np.random.default_rng(3).normal(0.0, 1e-4, (81, 3))
    s.vel[edge] = 0.0
    return s, h


def test_undamped_taut_net_keeps_its_energy_over_long_runs():
    s, h = taut_drum(0.0)
    e0 = energy(s)
    dev = []
    for _ in range(40):                      # 40 x 2500 sub-steps ~ 6.6 s of net time
        s.advance(0.0, 0.9 * h, 2500)
        dev.append(energy(s) / e0 - 1)
        assert np.all(s.element_state()[0][:144] > 0)   # the grid stays taut (cables are idle)
    # velocity Verlet: bounded O((h w)^2) oscillation of the energy, no drift
    assert max(abs(d) for d in dev) < 2e-3
    assert abs(np.mean(dev[-10:]) - np.mean(dev[:10])) < 2e-4


def test_damped_net_energy_never_increases_and_momentum_is_conserved():
    # free paper net spun about its normal (centrifugal tension, snap loads when parts go
    # slack), w0 = 0, no input: momentum to round-off, energy only ever decreasing
    lay = build_net(net_cfg(), P0, 0.0)
    s = lay.system
    c0 = s.pos.mean(axis=0)
    s.vel[:] = 0.3 * np.cross(lay.normal, s.pos - c0) + np.array([0.01, -0.02, 0.03])
    h = 0.9 * s.stability_limit()[0]
    p0 = s.momentum()
    scale = np.sum(s.mass[:, None] * np.abs(s.vel))
    e_prev = energy(s)
    e_first = e_prev
    for _ in range(60):
        s.advance(0.0, h, 500)
        e = energy(s)
        assert e <= e_prev * (1 + 1e-12)
        e_prev = e
        np.testing.assert_allclose(s.momentum(), p0, rtol=0, atol=1e-13 * scale)
    assert e_prev < 0.95 * e_first          # it did dissipate: the test saw something happen


def test_full_net_is_stable_at_the_bound_and_the_bound_is_not_far_off():
    # the element bound is conservative for the whole net (true largest frequency is
    # ~1.25 x lower), but not wildly: 1.5 x the bound diverges for the undamped drum
    s, h = taut_drum(0.0)
    e0 = energy(s)
    s.advance(0.0, 1.0 * h, 5000)
    assert energy(s) <= e0 * (1 + 2e-3)
    s, h = taut_drum(0.0)
    with np.errstate(all="ignore"):
        s.advance(0.0, 1.5 * h, 5000)
        assert not energy(s) < 1e3 * e0


def test_towing_tensions_sum_to_net_mass_times_acceleration():
    # very heavy spacecraft on a square whose cables start just taut (no slack to snap)
    # accelerate the net along its normal at u; averaged over the run, the pull on the
    # spacecraft is (net + the cable halves they carry) times u. Residual: the weakly damped
    # sloshing of the towed bag (measured 0.4 % over this window)
    half = (4 * math.sqrt(2) + 3.0) / math.sqrt(2) * (1 - 1e-12)
    square = np.array([(0, -half, half), (0, -half, -half), (0, half, -half), (0, half, half)])
    u = 0.2
    plant = NetPlant(net_cfg(spacecraft_mass_kg=1e7), 0.0, 0.1, x0_of(square), None)
    m_net = RHO_A_L0 * (144 + 4 * 3.0 / 2)     # grid elements plus the cables' corner halves
    assert plant.system.mass[4:].sum() == pytest.approx(m_net, rel=1e-12)
    x = x0_of(square)
    uu = np.tile([u, 0.0, 0.0], (4, 1))
    forces = []
    for k in range(300):
        x, _ = plant.step(k, 0.1 * k, x, uu, np.zeros((4, 3)))
        forces.append(plant.records()["net/force_on_spacecraft"].sum(axis=0))
    late = np.mean(forces[50:], axis=0)        # the first 5 s bring the net up to speed
    carried = RHO_A_L0 * 4 * 3.0 / 2
    assert -late[0] == pytest.approx((m_net + carried) * u, rel=0.02)
    assert np.all(np.abs(late[1:]) < 0.01 * m_net * u)


def test_step_records_and_applied_disturbance():
    terms, comps = component_tables("f2")
    dist = Disturbance(4, terms, comps, 0.0, np.zeros(3), 0, 0.014)
    plant = NetPlant(net_cfg(record_every=3), 0.0, 0.1, x0_of(), dist)
    static = plant.static()
    assert static["net/elements"].shape == (144, 2) and static["net/node_position0"].shape == (81, 3)
    assert static["net/cable_nodes"].shape == (4, 1) and static["net/substep_s"] == plant.substep_s
    x = x0_of()
    u = np.full((4, 3), 0.01)
    f_held = np.full((4, 3), 0.002)
    for k in range(4):
        t = 0.1 * k
        x1, f_app = plant.step(k, t, x, u, f_held)
        # w0 = 0: the velocity change is exactly (u + f_applied) dt
        np.testing.assert_allclose((x1[:, 3:] - x[:, 3:]) / 0.1, u + f_app, rtol=0, atol=1e-12)
        rec = plant.records()
        assert rec["net/cable_tension"].shape == (4,) and rec["net/force_on_spacecraft"].shape == (4, 3)
        assert ("net/node_position" in rec) == (k == 2)
        if k == 2:
            assert rec["net/node_time"] == pytest.approx(0.3) and rec["net/node_velocity"].shape == (81, 3)
        if k == 0:
            # cables start slack, so the only net effect is the cable share riding on each
            # spacecraft (share / body mass of every acceleration), and f2 must be the exact
            # step average (evaluated at every sub-step, not sampled at the step start)
            assert np.all(rec["net/cable_tension"] == 0.0)
            ratio = (plant.system.mass[:4] - 20.0)[:, None] / plant.system.mass[:4, None]
            cont = (f_app - f_held + ratio * (u + f_held)) / (1 - ratio)
            i = np.arange(1, 5)[:, None]
            avg = np.zeros((4, 3))
            for axis, amp, om, ph, trig in [(r[1], r[2], r[3], r[4], r[5]) for r in terms]:
                a, b = om * t + i[:, 0] * ph, om * (t + 0.1) + i[:, 0] * ph
                integral = (np.cos(a) - np.cos(b)) if trig == 0 else (np.sin(b) - np.sin(a))
                avg[:, int(axis)] += amp * integral / (om * 0.1)
            np.testing.assert_allclose(cont, avg, rtol=1e-8, atol=1e-13)
            np.testing.assert_allclose(rec["net/force_on_spacecraft"], -20.0 * ratio * (u + f_held + avg),
                                       rtol=1e-8, atol=1e-15)
        x = x1


def test_non_finite_input_and_divergence_raise_simulation_error():
    plant = NetPlant(net_cfg(), 0.0, 0.1, x0_of(), None)
    x = x0_of()
    with pytest.raises(SimulationError, match="non-finite"):
        plant.step(0, 0.0, x, np.full((4, 3), np.nan), np.zeros((4, 3)))
    # a sub-step far beyond the limit (as a faulty chooser would pick) must not go unseen
    plant.substep_s, plant.nsub = 20 * plant.h_limit, max(1, int(0.1 / (20 * plant.h_limit)))
    pos_before = plant.system.pos.copy()
    x_fast = x.copy()
    x_fast[:, 3] = [5.0, -5.0, 5.0, -5.0]     # snap the cables taut at once
    with pytest.raises(SimulationError, match="diverged"):
        for k in range(50):
            with np.errstate(all="ignore"):
                x_fast, _ = plant.step(k, 0.1 * k, x_fast, np.zeros((4, 3)), np.zeros((4, 3)))
    assert np.all(np.isfinite(plant.system.pos)) and pos_before.shape == plant.system.pos.shape


def _tow_just_taut(segments, generic):
    """Paper net on a square whose cables start just taut, f2, Hill terms, uneven inputs."""
    half = (4 * math.sqrt(2) + 3.0) / math.sqrt(2) * (1 - 1e-12)
    square = np.array([(0, -half, half), (0, -half, -half), (0, half, -half), (0, half, half)])
    terms, comps = component_tables("f2", scale=20.0)
    dist = Disturbance(4, terms, comps, 0.0, np.zeros(3), 0, 0.014)
    plant = NetPlant(net_cfg(cable_segments=segments), 1e-3, 0.1, x0_of(square), dist)
    plant.generic_kernel = generic
    u = np.tile([0.2, 0.0, 0.0], (4, 1)) + 0.05 * np.random.default_rng(1).normal(size=(4, 3))
    x1, f_app = plant.step(0, 0.0, x0_of(square), u, np.full((4, 3), 1e-3))
    rec = plant.records()
    return plant, [x1, f_app, rec["net/node_position"], rec["net/node_velocity"], rec["net/cable_tension"],
                   rec["net/force_on_spacecraft"]]


@pytest.mark.parametrize("segments", [1, 3])
def test_grid_fast_path_and_generic_kernel_agree_on_a_towed_net(segments):
    # the plant's structured fast path against the generic bodies+elements kernel over one
    # control step (1258 sub-steps) with cables going taut, f2 at every sub-step, Hill terms,
    # cable-mass shares and, with 3 segments, inner cable bodies off the grid. Only the
    # summation order of the element forces on a node differs: round-off in the positions
    # (measured 7e-15 of their scale). Cables snapping taut within the step amplify it in
    # what depends on the stretch (~1e-7 m on 1e-5 m): measured up to 1.4e-9 of the scale
    # in velocities and 6.7e-8 in cable tensions, depending on where in a sub-step a snap
    # falls (the same run with exact sin/cos instead of phasors gave 1e-16 by luck and
    # 6e-13 with another input); an indexing or law slip would show at 1e-3 or more
    plant, fast = _tow_just_taut(segments, generic=False)
    grid = plant.system._grid
    assert grid is not None and grid[8].size == 4 * segments   # all 144 net elements on the grid path
    _, generic = _tow_just_taut(segments, generic=True)
    assert fast[4].max() > 0.1                                  # a cable pulled during the step
    positions = (0, 2)
    for i, (a, b) in enumerate(zip(fast, generic)):
        rel = 1e-13 if i in positions else 1e-6
        np.testing.assert_allclose(a, b, rtol=0, atol=rel * np.max(np.abs(b)))


def test_grid_fast_path_and_generic_kernel_agree_on_a_spinning_net():
    # free spinning paper net (snap loads as parts go slack and taut), 2000 sub-steps
    finals = []
    for generic in (False, True):
        lay = build_net(net_cfg(), P0, 0.0)
        s = lay.system
        c0 = s.pos.mean(axis=0)
        s.vel[:] = 0.3 * np.cross(lay.normal, s.pos - c0) + np.array([0.01, -0.02, 0.03])
        s.advance(0.0, 0.9 * s.stability_limit()[0], 2000, generic=generic)
        finals.append((s.pos.copy(), s.vel.copy()))
    np.testing.assert_allclose(finals[0][0], finals[1][0], rtol=0, atol=1e-13)     # measured 6e-15 m
    np.testing.assert_allclose(finals[0][1], finals[1][1], rtol=0, atol=1e-10)     # measured 8e-12 m/s


@pytest.mark.parametrize("xi", [0.0, 0.1])
def test_grid_fast_path_and_generic_kernel_agree_on_a_pinned_drum(xi):
    # pinned boundary nodes (inverse mass 0 on the grid) and 5000 sub-steps of small taut
    # oscillations: velocity amplitude ~2e-2 m/s, displacement ~4e-7 m, so a position
    # round-off of ~1e-15 m (5 m coordinates) is already ~3e-9 of the motion; measured
    # difference 1e-8 (undamped) and 3e-10 (damped) of the velocity scale
    finals = []
    for generic in (False, True):
        s, h = taut_drum(xi)
        s.vel[:] *= 100.0
        s.advance(0.0, 0.9 * h, 5000, generic=generic)
        assert np.all(s.element_state()[0][:144] > 0)
        finals.append(s.vel.copy())
    np.testing.assert_allclose(finals[0], finals[1], rtol=0, atol=1e-7 * np.max(np.abs(finals[1])))
    assert np.all(finals[0][[0, 1, 2, 3, 4, 12]] == 0.0)   # spacecraft and a corner stay pinned


def test_grid_fast_path_refuses_actuated_grid_nodes():
    lay = build_net(net_cfg(), P0, 0.0)
    s = lay.system
    s.act_idx = np.array([0, 1, 2, 10])
    s.act_scale = np.ones(4)
    with pytest.raises(ValueError, match="off the grid"):
        s.__post_init__()


def _largest_frequency(s, pos):
    """Exact largest frequency [rad/s] of the tangent stiffness (axial plus geometric) at ``pos``."""
    n = s.n_bodies
    stiff = np.zeros((3 * n, 3 * n))
    for e in range(s.ea.size):
        a, b = s.ea[e], s.eb[e]
        d = pos[b] - pos[a]
        length = np.linalg.norm(d)
        if length <= s.l0[e]:
            continue
        r = np.outer(d, d) / length**2
        ke = s.k[e] * r + s.k[e] * (length - s.l0[e]) / length * (np.eye(3) - r)
        for i, j, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            stiff[3 * i:3 * i + 3, 3 * j:3 * j + 3] += sign * ke
    scale = np.repeat(1.0 / np.sqrt(s.mass), 3)
    return math.sqrt(np.linalg.eigvalsh(scale[:, None] * stiff * scale[None, :]).max())


def test_element_bound_is_reached_by_a_folded_net_so_the_substep_cannot_grow():
    # the flat taut net leaves 25 % of headroom below the element bound, but folding the
    # taut net onto one line (all 144 elements and the cables parallel) brings its largest
    # frequency to within 0.5 % of the bound: no fixed sub-step above it is safe
    lay = build_net(net_cfg(), P0, 0.0)
    s = lay.system
    _, omega_bound, _ = s.stability_limit()
    c0 = s.pos.mean(axis=0)
    flat = c0 + (s.pos - c0) * (1 + 1e-4)
    assert _largest_frequency(s, flat) / omega_bound == pytest.approx(0.80, abs=0.01)
    folded = s.pos.copy()
    rows, cols = np.divmod(np.arange(81), 9)
    folded[4:] = np.stack([(rows + cols) * (1 + 1e-4), np.zeros(81), np.zeros(81)], axis=1)
    folded[:4] = folded[4 + lay.cable_nodes[:, 0]] + [3.0 * (1 + 1e-4), 0.0, 0.0]
    ratio = _largest_frequency(s, folded) / omega_bound
    assert 0.995 < ratio <= 1.0
