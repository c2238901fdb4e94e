"""The `discrete` and `continuous` plants (SPEC 9): the Hill model without the net."""

from __future__ import annotations

import numpy as np

from tsnr_cli.model.dynamics import discretise, hill_matrices


class DiscretePlant:
    """x(k+1) = A x(k) + B u(k) + B f(k) with f(k) = f(t_k, x(k)) (SPEC 1, 4)."""

    def __init__(self, w0, dt, disturbance):
        self.a, self.b = discretise(w0, dt)
        self.disturbance = disturbance

    def step(self, k, t, x, u, f_held):
        f = f_held + self.disturbance.continuous(t, x[:, 3:])
        return x @ self.a.T + (u + f) @ self.b.T, f

    def records(self):
        return {}

    def static(self):
        return {}


class ContinuousPlant:
    """The Hill ODE integrated over each control step by classical RK4 with ZOH input.

    f2 / f3 are evaluated at every RK4 stage; f1 and constants are held over the step.
    The returned disturbance is the RK4-weighted mean of what the stages applied.
    """

    def __init__(self, w0, dt, disturbance, substeps):
        self.ahat, self.bhat = hill_matrices(w0)
        self.dt, self.n = dt, substeps
        self.disturbance = disturbance

    def _rhs(self, t, x, u, f_held):
        f = f_held + self.disturbance.continuous(t, x[:, 3:])
        return x @ self.ahat.T + (u + f) @ self.bhat.T, f

    def step(self, k, t, x, u, f_held):
        h = self.dt / self.n
        f_mean = np.zeros_like(u)
        for s in range(self.n):
            ts = t + s * h
            k1, f1 = self._rhs(ts, x, u, f_held)
            k2, f2 = self._rhs(ts + h / 2, x + h / 2 * k1, u, f_held)
            k3, f3 = self._rhs(ts + h / 2, x + h / 2 * k2, u, f_held)
            k4, f4 = self._rhs(ts + h, x + h * k3, u, f_held)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            f_mean += (f1 + 2 * f2 + 2 * f3 + f4) / (6 * self.n)
        return x, f_mean

    def records(self):
        return {}

    def static(self):
        return {"plant/rk4_substeps": self.n}
