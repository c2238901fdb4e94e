"""The per-agent disturbance observer of SPEC 5, vectorised over agents."""

from __future__ import annotations

import numpy as np

from tsnr_cli.config.schema import as_matrix


def observer_matrices(cfg, a: np.ndarray):
    """(A_psi, B_psi, C_psi, D_psi) of an ExperimentConfig; ``a`` resolves ``D_psi: '-A'``."""
    o = cfg.observer
    return (as_matrix(o.a_psi, 6), as_matrix(o.b_psi, 6), as_matrix(o.c_psi, 6), as_matrix(o.d_psi, 6, a=a))


class Observer:
    """x_e = x - x_o; zeta = C_psi psi + D_psi x_e; x_o+ = A x_o + B u - zeta; psi+ = A_psi psi + B_psi x_e.

    ``-zeta`` estimates ``B f`` (SPEC 5). State starts at x_o(0) = x(0), psi(0) = 0.
    """

    def __init__(self, a, b, a_psi, b_psi, c_psi, d_psi, x0):
        self.a, self.b = a, b
        self.a_psi, self.b_psi, self.c_psi, self.d_psi = a_psi, b_psi, c_psi, d_psi
        self.x_o = np.array(x0, dtype=float)
        self.psi = np.zeros_like(self.x_o)

    def correction(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_e, zeta) at the current sample for measured states x (M, 6)."""
        x_e = x - self.x_o
        zeta = self.psi @ self.c_psi.T + x_e @ self.d_psi.T
        return x_e, zeta

    def update(self, u: np.ndarray, x_e: np.ndarray, zeta: np.ndarray) -> None:
        """Advance to k+1 with the applied inputs u (M, 3)."""
        self.x_o = self.x_o @ self.a.T + u @ self.b.T - zeta
        self.psi = self.psi @ self.a_psi.T + x_e @ self.b_psi.T
