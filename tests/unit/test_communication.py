"""Assumed neighbour trajectories of SPEC 7 (Jacobi scheme, delays, drops)."""

import numpy as np
import pytest

from tsnr_cli.model.communication import Mailbox
from tsnr_cli.errors import ConfigError

N = 3
# a diagonal A makes propagation by hand easy: A^p x = 2^p x
A2 = 2.0 * np.eye(6)
X0 = np.array([np.full(6, 1.0), np.full(6, 10.0)])


def pred(k, j):
    """Distinct broadcast of agent j at step k: entry n (0-based) is 100 k + 10 j + n + 1."""
    return np.array([np.full(6, 100.0 * k + 10.0 * j + n + 1) for n in range(N)])


def run(mb, steps):
    for k in range(steps):
        for j in range(2):
            mb.broadcast(k, j, pred(k, j))


def col(traj):
    return traj[:, 0]


def test_delay_zero_uses_previous_step_shifted_then_propagated():
    mb = Mailbox(A2, X0, N, delay_steps=0)
    # k = 0: nothing sent yet -> A^(n+1) x_1(0) = 10 * 2^(n+1)
    np.testing.assert_allclose(col(mb.assumed(0, 0, 1)), [20.0, 40.0, 80.0])
    run(mb, 3)
    # k = 3 uses step 2: x~(2|2), x~(3|2), then A x~(3|2)
    np.testing.assert_allclose(col(mb.assumed(3, 0, 1)), [212.0, 213.0, 426.0])
    np.testing.assert_allclose(col(mb.assumed(3, 1, 0)), [202.0, 203.0, 406.0])


def test_delay_one():
    mb = Mailbox(A2, X0, N, delay_steps=1)
    mb.broadcast(0, 0, pred(0, 0))
    mb.broadcast(0, 1, pred(0, 1))
    # k = 1 <= D: initial state propagated to k+n+1 = 2, 3, 4
    np.testing.assert_allclose(col(mb.assumed(1, 0, 1)), [40.0, 80.0, 160.0])
    run(mb, 4)
    # k = 4 uses step 2: x~(3|2), then A x~(3|2), A^2 x~(3|2)
    np.testing.assert_allclose(col(mb.assumed(4, 0, 1)), [213.0, 426.0, 852.0])


def test_delay_two():
    mb = Mailbox(A2, X0, N, delay_steps=2)
    run(mb, 6)
    # k = 2 <= D: A^(k+n+1) x_0(0) = 2^3, 2^4, 2^5
    np.testing.assert_allclose(col(mb.assumed(2, 1, 0)), [8.0, 16.0, 32.0])
    # k = 5 uses step 2: n+2+D = 4 > N already -> A^(1,2,3) x~(3|2)
    np.testing.assert_allclose(col(mb.assumed(5, 1, 0)), [406.0, 812.0, 1624.0])


def test_drop_keeps_last_received_and_is_reproducible():
    def trajectories(seed):
        mb = Mailbox(A2, X0, N, delay_steps=0, drop_probability=0.5, seed=seed)
        out = []
        for k in range(20):
            out.append([mb.assumed(k, i, 1 - i).copy() for i in range(2)])
            for j in range(2):
                mb.broadcast(k, j, pred(k, j))
        return np.array(out), mb

    t1, mb1 = trajectories(7)
    t2, _ = trajectories(7)
    t3, _ = trajectories(8)
    np.testing.assert_array_equal(t1, t2)
    assert not np.array_equal(t1, t3)
    # draw order of the docstring: one draw per receiver, per broadcast call, in call order
    rng = np.random.default_rng(7)
    delivered = {0: [], 1: []}  # receiver -> steps received from the other agent
    for k in range(20):
        for j in range(2):
            i = 1 - j
            if rng.random() >= 0.5:
                delivered[i].append(k)
    for k in range(1, 20):
        for i in range(2):
            got = [s for s in delivered[i] if s <= k - 1]
            expect = mb1.assumed(k, i, 1 - i)
            if got:
                s = got[-1]
                # x_j^a(k+n+1) = x~(k+n+1-s | s), propagated past N
                want = []
                for n in range(N):
                    idx = k + n + 1 - s
                    base = pred(s, 1 - i)
                    want.append(base[idx - 1, 0] if idx <= N else 2.0 ** (idx - N) * base[N - 1, 0])
            else:
                want = [X0[1 - i, 0] * 2.0 ** (k + n + 1) for n in range(N)]
            np.testing.assert_allclose(col(expect), want)
    assert any(len(delivered[i]) < 20 for i in range(2))


def test_no_drop_draws_nothing():
    mb = Mailbox(A2, X0, N, drop_probability=0.0, seed=3)
    state = mb._rng.bit_generator.state
    run(mb, 3)
    assert mb._rng.bit_generator.state == state


@pytest.mark.parametrize("key, value", [("delay_steps", -1), ("drop_probability", 1.0), ("drop_probability", -0.1)])
def test_invalid_settings_refused(key, value):
    """By the config schema, the one place of the rule (the mailbox repeated it)."""
    from pathlib import Path

    from tsnr_cli import load_config

    with pytest.raises(ConfigError, match=f"communication.{key}"):
        load_config(Path(__file__).parents[2] / "configs" / "f1.yaml", {f"communication.{key}": value})


@pytest.mark.parametrize("delay, drop", [(0, 0.0), (1, 0.4)])
def test_the_loop_shares_a_senders_trajectory_only_between_receivers_holding_the_same_broadcast(delay, drop):
    """The loop computes each sender's assumed trajectory once per broadcast its receivers
    hold; with drops the receivers of one sender hold different ones, and each must still
    get exactly its own ``assumed``."""
    from tsnr_cli.config.schema import ExperimentConfig
    from tsnr_cli.sim.loop import _neighbour_trajs, build_scenario

    cfg = ExperimentConfig.model_validate({"simulation": {"plant": "discrete", "duration_s": 2.0},
                                           "communication": {"delay_steps": delay, "drop_probability": drop}})
    sc = build_scenario(cfg)
    rng = np.random.default_rng(3)
    differ = 0
    for k in range(12):
        trajs = _neighbour_trajs(sc, k)
        for i, nb in enumerate(sc.neighbours):
            expected = [sc.mailbox.assumed(k, i, j) for j in nb]
            assert np.array_equal(trajs[i], np.array(expected).reshape(len(nb), sc.horizon, 6))
        sources = {}
        for i, nb in enumerate(sc.neighbours):
            for j in nb:
                sources.setdefault(j, set()).add(sc.mailbox.source(k, i, j))
        differ += sum(len(s) > 1 for s in sources.values())
        for j in range(cfg.n_agents):
            sc.mailbox.broadcast(k, j, rng.normal(size=(sc.horizon, 6)))
    assert (differ > 0) == (drop > 0)  # with drops the sharing really had to tell receivers apart
