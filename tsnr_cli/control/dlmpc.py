"""Per-agent distributed Lyapunov-based MPC (SPEC 7, 8).

One :class:`DLMPCController` per agent is built once; :meth:`DLMPCController.compute`
solves the agent's problem at one step and returns a verified
:class:`~tsnr_cli.control.base.StepSolution`.

Problem (SPEC 7) in the inputs ``u~(0..N-1|k)``: the SPEC cost, the input box, the
distance band to every neighbour's assumed trajectory, and the contraction
``f_l(u~(0)) <= 0``. Two of its parts need a choice the SPEC leaves open:

* The minimum distance is non-convex. It is replaced by the half-space tangent to the
  ``R_min + rho`` ball about the neighbour's assumed position, whose normal points to the
  agent's own warm-start predicted position (the previous plan shifted by one step, its
  last input held; the auxiliary rollout at the first step). Every plan in the half-space
  satisfies the true constraint (Cauchy-Schwarz), so the answer is always safe; it may be
  slightly conservative, and it is exact when the warm start is on the line to the optimum.
* ``f_l`` is convex with ``f_l(uhat) = 0``; its norm term makes uhat a cone tip. When
  the contraction and the box leave uhat as the only admissible first input (an empty
  interior, detected exactly in :func:`~tsnr_cli.control.dlmpc_kernels.prepare`) the
  problem is solved with ``u~(0) = uhat`` fixed instead (SPEC 7 "treat that case
  explicitly").

The step sequence (:func:`~tsnr_cli.control.dlmpc_kernels.first_modes`,
:func:`~tsnr_cli.control.dlmpc_kernels.decide`) is the same for every back-end: relaxed
first when the contraction may be relaxed (its exact L1 penalty makes its solution the hard
problem's whenever the slack comes out zero, so a feasible step costs one solve), then the
hard problem, then ``u~(0) = uhat`` fixed; fixed first when that input is forced. The
back-ends (:data:`~tsnr_cli.control.dlmpc_backends.BACKENDS`: ``ipm``, ``clarabel``,
``ipopt``) only solve one mode at a time; ``ipm`` runs the sequence compiled.

Whatever the back-end, the returned plan is re-evaluated on the true (non-convex)
constraints and only called ``optimal`` when it meets all of them within
:data:`~tsnr_cli.control.dlmpc_problem.VERIFY_TOL`; a relaxed plan must meet the safety
and box constraints; otherwise the agent falls back to the auxiliary candidate. A step
never raises for infeasibility.
"""

from __future__ import annotations

import time

import numpy as np

from tsnr_cli.control import dlmpc_kernels as kern
from tsnr_cli.control.base import StepSolution, auxiliary_rollout
from tsnr_cli.control.dlmpc_backends import backend_class
from tsnr_cli.control.dlmpc_problem import AgentProblem, Attempt, MPCSettings, StepProblem

__all__ = ["DLMPCController", "MPCSettings"]


class DLMPCController:
    """Per-agent DLMPC controller: its :class:`AgentProblem`, built once, solved at every step
    by the back-end ``settings.solver`` names (SPEC 7).

    Parameters
    ----------
    a, b, k_gain, settings, a_i0, neighbour_weights, rho, d_ij
        Those of :class:`~tsnr_cli.control.dlmpc_problem.AgentProblem`.
    zeta_map : ndarray, optional
        (6, 6) applied to zeta before it enters the problem when the embedding is held over
        the horizon (:func:`~tsnr_cli.model.theory.observer_estimate_map`: exact in steady state);
        identity when not given.
    """

    def __init__(self, a, b, k_gain, settings: MPCSettings, a_i0: float,
                 neighbour_weights: np.ndarray, rho: np.ndarray, d_ij: np.ndarray, zeta_map=None):
        self.settings = settings
        self.zeta_map = (None if zeta_map is None or not settings.embedding_horizon
                         else np.asarray(zeta_map, dtype=float))
        self.problem = AgentProblem(a, b, k_gain, settings, a_i0, neighbour_weights, rho, d_ij)
        self.backend = backend_class(settings.solver)(self.problem)
        self._prev_u = None
        self._last_raw = None

    # ------------------------------------------------------------------ one step
    def compute(self, k, x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj) -> StepSolution:
        """Solve the agent's problem at step ``k``.

        Parameters
        ----------
        k : int
            Step index (unused by the problem; kept for the loop's interface).
        x : (6,) measured state x(k).
        u_hat : (3,) saturated auxiliary input uhat(k).
        zeta : (6,) observer correction zeta(k).
        tau_seq : (N+1, 6) tau_i(k..k+N).
        u_n_seq : (N, 3) u_n(k..k+N-1).
        neighbour_traj : (n_nb, N, 6) assumed x_j^a(k+1..k+N).

        Returns
        -------
        StepSolution
            ``path`` ``optimal`` (hard problem solved and verified), ``relaxed`` (contraction
            softened, safety and box verified) or ``auxiliary`` (the candidate of
            :func:`~tsnr_cli.control.base.auxiliary_rollout`).
        """
        t0 = time.perf_counter()
        if self.zeta_map is not None:
            zeta = self.zeta_map @ zeta
        raw = self._inputs(x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj)
        out = self.backend.step(raw)
        if out is None:
            out = self._sequence(self.problem.derive(*raw))
        best, path, status, iters, t_solve = out
        self._prev_u = best.u_seq.copy()
        m = best.metrics
        return StepSolution(
            u=best.u_seq[0].copy(), x_pred=best.x_pred, path=path, status=status,
            iterations=iters, solve_time_s=t_solve, wall_time_s=time.perf_counter() - t0,
            objective=best.objective, f_l=float(m[1]), active_min=best.active_min, active_max=best.active_max,
            # box [m/s^2], distances [m] and the scaled contraction excess c_s max(f_l, 0)
            violation=float(max(m[2], m[3], m[4], m[5])),
        )

    def _sequence(self, prob: StepProblem):
        """The step sequence driving the back-end's :meth:`~Backend.solve`, one mode at a time:
        ``(best, path, status, iterations, solve time)``, best the checked auxiliary candidate
        when no mode gave an answer."""
        pb = self.problem
        modes = np.empty(kern.MAX_MODES, np.int64)
        kern.first_modes(pb.contraction_on, prob.forced, pb.settings.on_infeasible == "relax-contraction", modes)
        tried, best, path, kept = [], None, "auxiliary", None
        for mode in modes[modes >= 0]:
            att = pb.check(self.backend.solve(int(mode), prob), prob)
            tried.append(att)
            verdict = kern.decide(mode, *att.verdict(pb.u_max))
            if verdict == kern.ACCEPT:
                best, path = att, "optimal"
                break
            if verdict == kern.STOP:
                break
            if verdict == kern.KEEP_RELAXED:
                kept = att
        if best is None and kept is not None:
            best, path = kept, "relaxed"
        if best is None:
            best = pb.check(Attempt(-1, pb.auxiliary(prob)[0], True, "", 0, 0.0), prob)
        return (best, path, "; ".join(t.status for t in tried), sum(t.iterations for t in tried),
                sum(t.solve_time_s for t in tried))

    def _inputs(self, x, u_hat, zeta, tau_seq, u_n_seq, nb) -> tuple:
        """The step's inputs as contiguous arrays, with the warm start (kept for :attr:`last_problem`)."""
        x = np.ascontiguousarray(x, dtype=float)
        u_hat = np.ascontiguousarray(u_hat, dtype=float)
        zeta = np.ascontiguousarray(zeta, dtype=float)
        tau_seq = np.ascontiguousarray(tau_seq, dtype=float)
        u_n_seq = np.ascontiguousarray(u_n_seq, dtype=float)
        nb = np.ascontiguousarray(np.asarray(nb, dtype=float).reshape(self.problem.n_nb, self.problem.n_h, 6))
        u_ws = self._warm_start(x, u_hat, zeta, tau_seq, u_n_seq)
        self._last_raw = (x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws)
        return self._last_raw

    def _warm_start(self, x, u_hat, zeta, tau_seq, u_n_seq):
        pb = self.problem
        if self._prev_u is None:
            return np.ascontiguousarray(auxiliary_rollout(
                pb.a, pb.b, pb.k_gain, pb.u_max, x, u_hat, zeta, tau_seq, u_n_seq,
                pb.settings.embedding, pb.settings.embedding_horizon)[0])
        # the previous plan shifted by one step, its last input held
        return np.concatenate((self._prev_u[1:], self._prev_u[-1:]))

    @property
    def last_problem(self) -> StepProblem | None:
        """The problem of the latest :meth:`compute` call with its derived data."""
        if self._last_raw is None:
            return None
        return self.problem.derive(*self._last_raw)

    def reset(self):
        """Forget the previous plan (the next warm start is the auxiliary rollout)."""
        self._prev_u = None
