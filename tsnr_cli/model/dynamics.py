"""Hill / Clohessy-Wiltshire relative dynamics, ZOH discretisation and references (SPEC 1, 3).

Pure functions of numbers and arrays: no configuration objects, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


def hill_matrices(w0: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous Hill matrices ``(Ahat, Bhat)`` of ``xdot = Ahat x + Bhat (u + f)``.

    State ``[x, y, z, xd, yd, zd]`` with x radial, y along-track, z cross-track.
    """
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3, 0] = 3.0 * w0**2
    a[3, 4] = 2.0 * w0
    a[4, 3] = -2.0 * w0
    a[5, 2] = -(w0**2)
    b = np.zeros((6, 3))
    b[3:6, :] = np.eye(3)
    return a, b


def discretise(w0: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold ``(A, B)`` for sampling period ``dt`` [s].

    Both come from one matrix exponential of the augmented matrix
    ``[[Ahat, Bhat], [0, 0]] dt`` (Van Loan), so ``B = int_0^dt expm(Ahat s) ds Bhat``.
    """
    ahat, bhat = hill_matrices(w0)
    aug = np.zeros((9, 9))
    aug[:6, :6] = ahat
    aug[:6, 6:] = bhat
    phi = expm(aug * dt)
    return phi[:6, :6].copy(), phi[:6, 6:].copy()


def cw_transition(w0: float, t: float) -> np.ndarray:
    """Closed-form Clohessy-Wiltshire state transition matrix (Vallado, eq. 6-66).

    Independent of :func:`discretise`; the tests compare the two.
    """
    n = w0
    s, c = np.sin(n * t), np.cos(n * t)
    phi = np.zeros((6, 6))
    # radial / along-track
    phi[0, 0] = 4 - 3 * c
    phi[0, 3] = s / n
    phi[0, 4] = 2 * (1 - c) / n
    phi[1, 0] = 6 * (s - n * t)
    phi[1, 1] = 1
    phi[1, 3] = -2 * (1 - c) / n
    phi[1, 4] = (4 * s - 3 * n * t) / n
    phi[3, 0] = 3 * n * s
    phi[3, 3] = c
    phi[3, 4] = 2 * s
    phi[4, 0] = -6 * n * (1 - c)
    phi[4, 3] = -2 * s
    phi[4, 4] = 4 * c - 3
    # cross-track
    phi[2, 2] = c
    phi[2, 5] = s / n
    phi[5, 2] = -n * s
    phi[5, 5] = c
    return phi


# --------------------------------------------------------------------------- references


@dataclass(frozen=True)
class Term:
    """One additive term of a reference axis.

    ``kind`` is ``"poly"`` (``coeffs[p] * t**p``), ``"sin"`` or ``"cos"``
    (``amplitude * sin(omega t + phase)``).
    """

    kind: str
    coeffs: tuple[float, ...] = ()
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def value(self, t: np.ndarray, order: int) -> np.ndarray:
        """The term's ``order``-th time derivative (0, 1 or 2) at times ``t``."""
        t = np.asarray(t, dtype=float)
        if self.kind == "poly":
            c = np.polynomial.polynomial.Polynomial(self.coeffs or (0.0,))
            return np.asarray(c.deriv(order)(t) if order else c(t), dtype=float) + 0.0 * t
        arg = self.omega * t + self.phase
        a, w = self.amplitude, self.omega
        if self.kind == "sin":
            return (a * np.sin(arg), a * w * np.cos(arg), -a * w**2 * np.sin(arg))[order]
        if self.kind == "cos":
            return (a * np.cos(arg), -a * w * np.sin(arg), -a * w**2 * np.cos(arg))[order]
        raise ValueError(f"unknown reference term kind {self.kind!r}")


@dataclass(frozen=True)
class Reference:
    """Centre reference r(t) as per-axis sums of :class:`Term` with analytic derivatives."""

    axes: tuple[tuple[Term, ...], tuple[Term, ...], tuple[Term, ...]]

    def derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        """``order``-th derivative of r at times ``t``: shape ``t.shape + (3,)``."""
        t = np.asarray(t, dtype=float)
        cols = [sum((term.value(t, order) for term in axis), np.zeros_like(t)) for axis in self.axes]
        return np.stack(cols, axis=-1)

    def position(self, t):
        return self.derivative(t, 0)

    def velocity(self, t):
        return self.derivative(t, 1)

    def acceleration(self, t):
        return self.derivative(t, 2)


#: The paper's trajectory 1 (figs 3-13): r = (0.004 t^2, 4 cos 0.04t, 3.5 sin 0.05t).
TRAJECTORY_1 = Reference(
    (
        (Term("poly", coeffs=(0.0, 0.0, 0.004)),),
        (Term("cos", amplitude=4.0, omega=0.04),),
        (Term("sin", amplitude=3.5, omega=0.05),),
    )
)

#: The paper's trajectory 2 (fig 14): r = (20 sin(pi t/150), 20 - 20 cos(pi t/150), 0.0005 t^2).
TRAJECTORY_2 = Reference(
    (
        (Term("sin", amplitude=20.0, omega=np.pi / 150),),
        (Term("poly", coeffs=(20.0,)), Term("cos", amplitude=-20.0, omega=np.pi / 150)),
        (Term("poly", coeffs=(0.0, 0.0, 0.0005)),),
    )
)

NAMED_REFERENCES = {"trajectory1": TRAJECTORY_1, "trajectory2": TRAJECTORY_2}


def reference_states(ref: Reference, offsets: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Per-agent references ``tau_i(t) = [r(t) + d_i; rdot(t)]``: shape ``(len(times), M, 6)``."""
    pos = ref.position(times)[:, None, :] + np.asarray(offsets)[None, :, :]
    vel = np.broadcast_to(ref.velocity(times)[:, None, :], pos.shape)
    return np.concatenate([pos, vel], axis=-1)


def reference_inputs(a: np.ndarray, b: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Least-squares reference inputs ``u_n(k) = pinv(B) (tau(k+1) - A tau(k))``.

    ``tau`` has shape ``(K+1, M, 6)``; the result ``(K, M, 3)``.
    """
    resid = tau[1:] - tau[:-1] @ a.T
    return resid @ np.linalg.pinv(b).T


# --------------------------------------------------------------------------- of a config


def build_reference(cfg) -> Reference:
    """The reference of an ExperimentConfig: a named trajectory or its custom terms."""
    r = cfg.reference
    if r.name != "custom":
        return NAMED_REFERENCES[r.name]

    def terms(axis):
        return tuple(Term(t.kind, tuple(t.coeffs), t.amplitude_m, t.omega_radps, t.phase_rad) for t in axis)

    return Reference((terms(r.x), terms(r.y), terms(r.z)))


def initial_state(cfg) -> np.ndarray:
    """Initial spacecraft states (M, 6) of an ExperimentConfig (zero velocity unless given)."""
    f = cfg.formation
    p = np.asarray(f.initial_positions_m, dtype=float)
    v = np.zeros_like(p) if f.initial_velocities_mps is None else np.asarray(f.initial_velocities_mps, dtype=float)
    return np.hstack([p, v])
