"""The controller design a validated config resolves to: the auxiliary law's gain K (SPEC 6)
and the MPC's input weight R. The config holds the values (gains, or a bandwidth and a
damping ratio, and the variant's presets); the formulas that turn them into matrices live
here, with the rest of the domain."""

from __future__ import annotations

import numpy as np

from tsnr_cli.config.schema import (
    CERTIFIED_BANDWIDTH_RADPS, CERTIFIED_DAMPING, PAPER_DAMPING, PAPER_GAIN, ControllerConfig, as_matrix,
)


def second_order_gain(bandwidth_radps: float, damping: float) -> np.ndarray:
    """K = [w^2 I3, 2 zeta w I3]: per axis the second-order error law of bandwidth w and
    damping ratio zeta (SPEC 6: the paper's K is w = sqrt(9.4), zeta = 10.4 / (2 sqrt(9.4)))."""
    w = bandwidth_radps
    return np.hstack([w * w * np.eye(3), 2.0 * damping * w * np.eye(3)])


def auxiliary_gain(c: ControllerConfig) -> np.ndarray:
    """The auxiliary law's K (3, 6): the matrix given, else the bandwidth design (the
    certified variant's own when it gives no gain), else the position and velocity gains
    (the paper's by default)."""
    if c.gain_matrix is not None:
        return np.asarray(c.gain_matrix, dtype=float)
    w, zeta = c.aux_bandwidth_radps, c.aux_damping
    if w is None and c.variant == "dlmpc-certified" and not c.explicit_gain_fields():
        w, zeta = CERTIFIED_BANDWIDTH_RADPS, CERTIFIED_DAMPING if zeta is None else zeta
    if w is not None:
        return second_order_gain(w, PAPER_DAMPING if zeta is None else zeta)
    kp = PAPER_GAIN[0] if c.gain_position is None else c.gain_position
    kv = PAPER_GAIN[1] if c.gain_velocity is None else c.gain_velocity
    return np.hstack([kp * np.eye(3), kv * np.eye(3)])


def input_weight_matrix(c: ControllerConfig) -> np.ndarray:
    """R as given, or from the auxiliary bandwidth (``input_weight: bandwidth``):
    (lambda_max(Q) + lambda_max(P)) / w^4 I3, with w^2 = K_p."""
    if c.design("input_weight") == "given":
        return as_matrix(c.R, 3)
    w2 = float(np.mean(np.diag(auxiliary_gain(c)[:, :3])))  # K_p = w^2
    lam = float(np.linalg.eigvalsh(as_matrix(c.Q, 6))[-1] + np.linalg.eigvalsh(as_matrix(c.P, 6))[-1])
    return lam / w2**2 * np.eye(3)
