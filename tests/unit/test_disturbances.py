"""f1 / f2 / f3 of SPEC 4 against hand-written formulas; the design bound fbar."""

import math

import numpy as np
import pytest

from tsnr_cli.config.schema import DisturbanceConfig
from tsnr_cli.model.disturbances import build_disturbance

P3 = math.pi / 3


def spec_f2(t, i):
    return np.array([
        0.006 * math.sin(0.5 * t + i * P3) + 0.002 * math.cos(1.2 * t),
        0.005 * math.sin(0.8 * t + i * P3) + 0.003 * math.sin(2 * t),
        0.007 * math.cos(0.4 * t + i * P3) + 0.001 * math.sin(1.5 * t),
    ])


def spec_f3(t, i, v):
    xd, yd, zd = v
    f = np.array([
        xd * yd + 0.005 * math.sin(t + i * P3),
        xd * yd * zd + 0.004 * math.cos(0.5 * t + i * P3) + 0.005,
        (xd + yd * zd) + 0.006 * math.sin(0.8 * t + i * P3),
    ])
    return np.clip(f, -0.01, 0.01)


@pytest.mark.parametrize("t", [0.0, 0.37, 12.0, 99.9])
def test_f2_is_the_paper_profile(t, rng):
    d = build_disturbance(DisturbanceConfig(kind="f2"), 4, 0)
    vel = rng.normal(size=(4, 3))
    got = d.continuous(t, vel)
    assert np.allclose(got, [spec_f2(t, i) for i in range(1, 5)], atol=1e-15)
    assert not d.held(0).any()


@pytest.mark.parametrize("scale_v", [1e-3, 0.05, 0.3])
def test_f3_is_the_clipped_state_dependent_profile(scale_v, rng):
    d = build_disturbance(DisturbanceConfig(kind="f3"), 4, 0)
    for t in (0.0, 3.3, 50.0):
        vel = rng.normal(scale=scale_v, size=(4, 3))
        got = d.continuous(t, vel)
        assert np.allclose(got, [spec_f3(t, i, vel[i - 1]) for i in range(1, 5)], atol=1e-15)
        assert np.all(np.abs(got) <= 0.01 + 1e-15)


def test_f1_draws_follow_the_spec_order():
    d = build_disturbance(DisturbanceConfig(kind="f1"), 3, seed=7)
    ref = np.random.default_rng(7)
    for k in range(5):
        expect = np.array([ref.uniform(-0.005, 0.005, 3) for _ in range(3)])
        assert np.array_equal(d.held(k), expect)
    assert not d.continuous(1.0, np.ones((3, 3))).any()


def test_sum_adds_components_and_bounds():
    cfg = DisturbanceConfig(kind="sum", components=["f2", "constant"], constant={"value_mps2": [0.001, 0, 0]})
    d = build_disturbance(cfg, 2, 0)
    total = d.held(0) + d.continuous(2.0, np.zeros((2, 3)))
    assert np.allclose(total, [spec_f2(2.0, i) + [0.001, 0, 0] for i in (1, 2)])
    assert d.fbar == pytest.approx(0.008 * math.sqrt(3) + 0.001)


@pytest.mark.parametrize("kind,expect", [
    ("f1", 0.005 * math.sqrt(3)), ("f2", 0.008 * math.sqrt(3)), ("f3", 0.01 * math.sqrt(3)), ("none", 0.0),
])
def test_auto_fbar_is_the_scenario_bound(kind, expect):
    from tsnr_cli.model.disturbances import design_bound

    assert design_bound(DisturbanceConfig(kind=kind), 4) == pytest.approx(expect)
    assert design_bound(DisturbanceConfig(kind=kind, fbar_mps2=0.003), 4) == 0.003


def test_f2_bound_holds_over_a_long_horizon():
    d = build_disturbance(DisturbanceConfig(kind="f2"), 4, 0)
    peak = max(np.abs(d.continuous(t, np.zeros((4, 3)))).max() for t in np.linspace(0, 500, 5001))
    assert peak <= 0.008 + 1e-12
    assert peak > 0.0079  # the bound is tight, not loose


def test_explicit_fbar_and_scale():
    cfg = DisturbanceConfig(kind="f3", fbar_mps2=0.02, f3={"scale": 2.0})
    d = build_disturbance(cfg, 4, 0)
    assert d.fbar == 0.02
    assert np.all(np.abs(d.continuous(0.0, np.ones((4, 3)))) == pytest.approx(0.02))


@pytest.mark.parametrize("kind", ["f2", "f3"])
def test_rotated_phasors_stay_on_the_exact_profile_over_a_control_step(kind, rng):
    # the net plant's kernels advance the trig terms by angle addition over the 1258
    # sub-steps of a control step (twice that here, at a late time where the arguments are
    # large); the disturbance must stay the SPEC 4 profile to round-off
    from tsnr_cli.model.disturbances import accel_from_phasors, rotate_phasors, start_phasors

    d = build_disturbance(DisturbanceConfig(kind=kind), 4, 0)
    t0, h = 98.7, 0.1 / 1258
    plan = start_phasors(t0, h, d.terms, d.comps, 4)
    re, im = plan[0], plan[1]
    worst = 0.0
    for s in range(1, 2517):
        rotate_phasors(plan)
        vel = rng.normal(scale=0.05, size=(4, 3))
        got = np.zeros((4, 3))
        accel_from_phasors(vel, d.comps, plan, got)
        worst = max(worst, float(np.max(np.abs(got - d.continuous(t0 + s * h, vel)))))
    assert worst < 1e-14          # measured 4e-16 (f3) and 1.2e-15 (f2) m/s^2 on ~1e-2
    assert np.allclose(re**2 + im**2, 1.0, atol=1e-13)


def test_the_input_bound_warning_compares_each_axis():
    """f3 at 1.2x is 0.012 m/s^2 per axis, within u_max = 0.02 (its 2-norm bound, 0.0208, is
    not); at 2.5x it is 0.025 and no input in the box can reject it everywhere."""
    from tsnr_cli.config.checks import scenario_warnings
    from tsnr_cli.config.schema import ExperimentConfig
    from tsnr_cli.model.disturbances import axis_bound

    def warned(scale):
        return scenario_warnings(ExperimentConfig(disturbance={"kind": "f3", "f3": {"scale": scale}}))

    assert axis_bound(DisturbanceConfig(kind="sum", components=["f1", "f2"]), 4) == pytest.approx(0.013)
    assert warned(1.2) == [] and warned(1.0) == []
    (field, msg), = warned(2.5)
    assert field == "controller.u_max_mps2,disturbance" and "per axis |f| <= 0.025 m/s^2 exceeds" in msg
