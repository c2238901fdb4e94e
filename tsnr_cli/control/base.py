"""What every per-agent controller returns, and the auxiliary law of SPEC 6."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from tsnr_cli.kernel_cache import drop_if_stale
from tsnr_cli.kernel_helpers import copy_into

PATHS = ("optimal", "relaxed", "auxiliary")


@dataclass
class StepSolution:
    """One agent's decision at one control step, as the loop records it.

    ``x_pred`` is the broadcast prediction x~(1..N|k) (N, 6); ``path`` one of
    :data:`PATHS`; ``f_l`` the contraction value of the applied first input (nan when
    the contraction is off); ``active_min`` / ``active_max`` flag the safety constraints
    (one per neighbour, any prediction step) that are active within 1e-6 m, or violated;
    ``violation`` the largest constraint violation of the returned plan (0 when none).
    """

    u: np.ndarray
    x_pred: np.ndarray
    path: str
    status: str
    iterations: int = 0
    solve_time_s: float = 0.0
    wall_time_s: float = 0.0
    objective: float = float("nan")
    f_l: float = float("nan")
    active_min: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    active_max: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    violation: float = 0.0


def saturate(u: np.ndarray, u_max: float) -> np.ndarray:
    """Clip each axis to ``[-u_max, u_max]``."""
    return np.minimum(np.maximum(u, -u_max), u_max)


def auxiliary_input(k_gain, tau, x_used, u_n, u_max):
    """``uhat = sat(K (tau - x_used) + u_n)`` (SPEC 6); ``x_used`` is x_o, or x for dlmpc-nominal.

    Works on one agent (vectors) or all at once (rows).
    """
    return saturate((tau - x_used) @ k_gain.T + u_n, u_max)


@njit(cache=True, error_model="numpy", inline="always")
def model_step(a, b, x, u, out):
    """``out = A x + B u`` (6,), summed in a fixed order, so that every kernel predicting with
    it (this rollout, the DLMPC plan check) agrees bit for bit."""
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += a[r, c] * x[c]
        for c in range(3):
            acc += b[r, c] * u[c]
        out[r] = acc


@njit(cache=True, error_model="numpy")
def rollout_into(a, b, k_gain, u_max, x, u_hat, zeta, tau_seq, u_n_seq, embedding, drift, u_seq, x_pred):
    """:func:`auxiliary_rollout` writing into ``u_seq`` (N, 3) and ``x_pred`` (N, 6); compiled,
    so that the DLMPC kernel builds its fallback plan without returning to Python. ``drift``
    (6,) is added to every predicted step after the first (``-zeta`` with the embedding held
    over the horizon, else zeros)."""
    n_h = u_n_seq.shape[0]
    xn = np.empty(6)
    model_step(a, b, x, u_hat, xn)
    if embedding:
        for r in range(6):
            xn[r] -= zeta[r]
    copy_into(u_seq[0], u_hat)
    copy_into(x_pred[0], xn)
    for n in range(1, n_h):
        for c in range(3):
            acc = u_n_seq[n, c]
            for r in range(6):
                acc += k_gain[c, r] * (tau_seq[n, r] - xn[r])
            u_seq[n, c] = min(max(acc, -u_max), u_max)
        model_step(a, b, x_pred[n - 1], u_seq[n], xn)
        for r in range(6):
            xn[r] += drift[r]
        copy_into(x_pred[n], xn)


def auxiliary_rollout(a, b, k_gain, u_max, x, u_hat, zeta, tau_seq, u_n_seq, embedding, horizon=False):
    """The auxiliary candidate plan: uhat(k) first, then the auxiliary law along the prediction.

    Parameters
    ----------
    x : (6,) measured state x(k); the prediction starts there (SPEC 7).
    u_hat : (3,) uhat(k), already computed from x_o (or x).
    zeta : (6,) observer correction; subtracted at the first step when ``embedding``, and at
        every step when ``horizon`` too (the embedding held over the horizon).
    tau_seq : (N+1, 6) tau(k..k+N); u_n_seq : (N, 3) u_n(k..k+N-1).

    Returns
    -------
    u_seq : (N, 3), x_pred : (N, 6) = x~(1..N|k).
    """
    n_h = u_n_seq.shape[0]
    u_seq = np.empty((n_h, 3))
    x_pred = np.empty((n_h, 6))
    f = np.ascontiguousarray
    rollout_into(f(a, dtype=float), f(b, dtype=float), f(k_gain, dtype=float), float(u_max), f(x, dtype=float),
                 f(u_hat, dtype=float), f(zeta, dtype=float), f(tau_seq, dtype=float), f(u_n_seq, dtype=float),
                 bool(embedding), -f(zeta, dtype=float) if horizon else np.zeros(6), u_seq, x_pred)
    return u_seq, x_pred


class AuxiliaryController:
    """The baseline that applies uhat directly (variant ``auxiliary``)."""

    def __init__(self, a, b, k_gain, u_max, embedding=True):
        self.a, self.b, self.k_gain, self.u_max, self.embedding = a, b, k_gain, u_max, embedding

    def compute(self, k, x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj):
        """Plan for agent at step k; ``neighbour_traj`` is unused by this law."""
        t0 = time.perf_counter()
        u_seq, x_pred = auxiliary_rollout(
            self.a, self.b, self.k_gain, self.u_max, x, u_hat, zeta, tau_seq, u_n_seq, self.embedding
        )
        return StepSolution(
            u=u_seq[0], x_pred=x_pred, path="auxiliary", status="auxiliary-law",
            wall_time_s=time.perf_counter() - t0,
        )


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
