"""The settling metric of claims 3 and 6 on synthetic estimation errors with known answers,
and its fragility flag: a verdict that another choice of the metric's factor or window
reverses is marked."""

from pathlib import Path

import numpy as np

from tsnr_cli import claims
from tsnr_cli.store import Result

T = np.round(np.arange(1001) * 0.1, 10)    # 100 s at 0.1 s


def run_with_error(err: np.ndarray) -> Result:
    """A stored-run stand-in whose largest position estimation error over time is ``err``."""
    m, k1 = 2, T.size
    x_e = np.zeros((k1, m, 6))
    x_e[:, 0, 0] = err
    x_e[:, 1, 0] = 0.5 * err
    zeros6 = np.zeros((k1, m, 6))
    data = {"time": T, "state": zeros6, "reference": zeros6, "input": np.zeros((k1 - 1, m, 3)),
            "distance": np.zeros((k1, 1)), "observer/x_e": x_e}
    return Result(Path("synthetic.h5"), {}, data)


def test_settling_time_is_the_end_of_the_last_excursion():
    err = np.full(T.size, 0.01)
    err[T < 3.0] = 1.0                        # converges at 3 s, then stays at its steady level
    res = run_with_error(err)
    assert claims.convergence_time(res) == 3.0
    v = claims.claim3({"fig03-07": res})
    assert v.reproduced and not v.fragile    # every factor and window agree: 3 s <= 5 s


def test_a_verdict_that_hangs_on_the_window_is_fragile():
    err = np.full(T.size, 0.01)
    err[T < 3.0] = 1.0
    err[T == 10.0] = 0.03                     # small spike early
    err[T == 75.0] = 0.05                     # snap inside the 30 % window, outside the 20 % one
    res = run_with_error(err)
    # window 0.3: level 2 x 0.05 -> only the start exceeds it: settles at 3 s, reproduced
    assert claims.convergence_time(res, 0.3, 2.0) == 3.0
    # window 0.2: level 2 x 0.01 -> the snap at 75 s exceeds it: settles at 75.1 s
    assert claims.convergence_time(res, 0.2, 2.0) == 75.1
    v = claims.claim3({"fig03-07": res})
    assert v.reproduced and v.fragile
