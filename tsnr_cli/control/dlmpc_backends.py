"""The back-ends of the per-agent DLMPC problem, and :data:`BACKENDS`, the one place where a
solver's name (``MPCSettings.solver``, ``controller.solver`` in a config) is looked up.

``ipm`` (default)
    A compiled dense interior-point method for the second-order cone form
    (:mod:`~tsnr_cli.control.conic_ipm`), assembled by compiled code from matrices
    precomputed at construction; a whole step, the sequence of modes included, is one
    compiled call (:func:`~tsnr_cli.control.dlmpc_kernels.fast_step`). Infeasibility is
    only declared on a Farkas certificate found in the duals; when a step does not end
    optimal and some solve ended with neither a point nor a certificate (iteration limit,
    numerical failure), the step is run again through the controller's loop, each such
    solve repeated with Clarabel before its mode is given up (status ``mode:code>clarabel:...``).
``clarabel``
    The same cone program handed to Clarabel (a fresh solver per solve; kept as an
    independent conic cross-check of ``ipm``).
``ipopt``
    The reference (:mod:`~tsnr_cli.control.dlmpc_ipopt`): a CasADi ``nlpsol`` built once
    per agent with the plain SPEC formulas.
"""

from __future__ import annotations

import functools
import time
from abc import abstractmethod

import numpy as np

from tsnr_cli.control import conic_ipm, dlmpc_kernels as kern
from tsnr_cli.control.dlmpc_ipopt import IpoptBackend
from tsnr_cli.control.dlmpc_problem import VERIFY_TOLS, MODE_NAMES, AgentProblem, Attempt, Backend, StepProblem

#: iteration limit of the Clarabel fallback of ``ipm`` (it needs some 10..40)
CLARABEL_FALLBACK_ITER = 200

_PATHS = {kern.PATH_OPTIMAL: "optimal", kern.PATH_RELAXED: "relaxed", kern.PATH_AUXILIARY: "auxiliary"}


class ConicBackend(Backend):
    """The cone program of :mod:`~tsnr_cli.control.dlmpc_kernels` (``assemble``), solved by
    :meth:`solve_program`; the workspace is allocated once for the largest mode."""

    def __init__(self, problem: AgentProblem):
        super().__init__(problem)
        n_h, n_nb = problem.n_h, problem.n_nb
        # largest problem: v, t, sigma; every half-space and cone kept
        nfull = 3 * n_h + 2
        self._p = np.zeros((nfull, nfull))
        self._q = np.zeros(nfull)
        self._lb = np.zeros(nfull)
        self._ub = np.zeros(nfull)
        self._hlb = np.zeros(nfull, dtype=np.bool_)
        self._hub = np.zeros(nfull, dtype=np.bool_)
        self._x0 = np.zeros(nfull)
        ml = n_nb * n_h
        mc = 4 * n_nb * n_h + 9
        self._gl = np.zeros((max(ml, 1), nfull))
        self._hl = np.zeros(max(ml, 1))
        self._gc = np.zeros((mc, nfull))
        self._hc = np.zeros(mc)
        self._dims = np.zeros(n_nb * n_h + 2, dtype=np.int64)

    @abstractmethod
    def solve_program(self, args: tuple, x0: np.ndarray, max_iter: int):
        """Solve the assembled program ``args`` (the arguments of ``conic_ipm.solve`` up to
        ``x0``): ``(x, converged, status, iterations, solve time)``."""

    def solve(self, mode: int, prob: StepProblem, box_check: bool = True) -> Attempt:
        """Assemble the cone program of ``mode`` and solve it (unless the assembly certifies it
        infeasible over the box and ``box_check``: then the plan is the auxiliary one)."""
        pb = self.problem
        n, ml, mc, nc, box_infeasible = kern.assemble(
            mode, pb.n_h, pb.ptil, pb.gam, pb.ds, pb.u_max, pb.r_lo, pb.r_hi, pb.reach, pb.mt, pb.lt, pb.fhat,
            pb.penalty_hat, pb.contraction_on, prob.u_hat, prob.q_hat, prob.ghat, prob.xf, prob.nb, prob.nrm,
            prob.u_ws, self._p, self._q, self._lb, self._ub, self._hlb, self._hub, self._gl, self._hl, self._gc,
            self._hc, self._dims, self._x0)
        if box_infeasible and box_check:
            return Attempt(mode, pb.auxiliary(prob)[0], False,
                           f"{MODE_NAMES[mode]}:{conic_ipm.STATUS_NAMES[conic_ipm.BOX_INFEASIBLE]}", 0, 0.0)
        # contiguous copies of the matrices, as the compiled step passes them: a strided slice
        # made numba compile (about 11 s) and cache a second specialisation of the solver
        args = (np.ascontiguousarray(self._p[:n, :n]), self._q[:n], self._lb[:n], self._ub[:n], self._hlb[:n],
                self._hub[:n], np.ascontiguousarray(self._gl[:ml, :n]), self._hl[:ml],
                np.ascontiguousarray(self._gc[:mc, :n]), self._hc[:mc], self._dims[:nc])
        xs, ok, status, iters, t_solve = self.solve_program(args, self._x0[:n], pb.settings.max_iter)
        u_seq = np.empty((pb.n_h, 3))
        flat = u_seq.reshape(-1)
        if mode == kern.MODE_FIXED:
            flat[:3] = prob.u_hat
            flat[3:] = np.clip(xs[:3 * pb.n_h - 3], -1.0, 1.0) * pb.u_max
        else:
            flat[:] = np.clip(xs[:3 * pb.n_h], -1.0, 1.0) * pb.u_max
        return Attempt(mode, u_seq, bool(ok), f"{MODE_NAMES[mode]}:{status}", int(iters), t_solve)


class ClarabelBackend(ConicBackend):
    """``clarabel``: the cone program solved by Clarabel."""

    def __init__(self, problem: AgentProblem):
        import clarabel  # noqa: F401  (fail at construction, not at the first step)

        super().__init__(problem)

    def solve_program(self, args, x0, max_iter):
        return clarabel_solve(*args, self.problem.settings.tol, max_iter)


class IpmBackend(ConicBackend):
    """``ipm``: the compiled interior-point method, a whole step in one compiled call."""

    compiled_kernels = ("dlmpc_kernels.fast_step", "conic_ipm.solve")

    def __init__(self, problem: AgentProblem):
        super().__init__(problem)
        pb, s = problem, problem.settings
        self._xs = np.zeros(3 * pb.n_h + 2)
        self._info = np.zeros(3)
        blocks = {
            "a": pb.a, "b": pb.b, "apow": pb.apow, "gam": pb.gam, "fc": pb.fc, "gps": pb.gps, "gqs": pb.gqs,
            "ptil": pb.ptil, "qe": pb.qe, "mt": pb.mt, "lt": pb.lt, "mt_inv": pb.mt_inv,
            "a_nb": pb.a_nb, "d_nb": pb.d_nb, "r_lo": pb.r_lo, "r_hi": pb.r_hi,
            "reach": pb.reach, "p_w": pb.p_w, "q_w": pb.q_w, "r_w": pb.r_w, "k_gain": pb.k_gain,
            "fz": pb.fz, "term": pb.term, "gt": pb.gt, "bpinv": pb.bpinv,
        }
        scalars = {"a_i0": pb.a_i0, "u_max": pb.u_max, "hs": pb.hs, "c_s": pb.c_s, "fhat": pb.fhat, "ds": pb.ds,
                   "penalty_hat": pb.penalty_hat, "fbar_eff": pb.fbar_eff, "tol": s.tol,
                   "embedding": float(s.embedding), "embedding_horizon": float(s.embedding_horizon),
                   "input_deviation": float(s.input_deviation)}
        ints = {"n_h": pb.n_h, "n_nb": pb.n_nb, "contraction_on": int(pb.contraction_on),
                "relax": int(s.on_infeasible == "relax-contraction"), "max_iter": int(s.max_iter)}
        self.cpack, self.ipack = kern.pack_constants(blocks, scalars, ints)
        self._log = np.zeros(8, dtype=np.int64)

    def solve_program(self, args, x0, max_iter):
        xs = self._xs[:x0.shape[0]]
        tol = self.problem.settings.tol
        t1 = time.perf_counter()
        code, iters = conic_ipm.solve(*args, x0, tol, max_iter, xs, self._info)
        t_solve = time.perf_counter() - t1
        # an almost-converged stop is used: the check on the true constraints decides
        ok = code in (conic_ipm.CONVERGED, conic_ipm.ALMOST)
        status = conic_ipm.STATUS_NAMES[code]
        if code in conic_ipm.INCONCLUSIVE:
            # no point and no infeasibility certificate: ask Clarabel (homogeneous
            # embedding, so it either solves or certifies) before giving up on the mode
            xs, ok, c_status, c_iters, c_time = clarabel_solve(*args, tol, max(max_iter, CLARABEL_FALLBACK_ITER))
            status = f"{status}>clarabel:{c_status}"
            iters += c_iters
            t_solve += c_time
        return xs, ok, status, iters, t_solve

    def step(self, raw):
        """The sequence in :func:`~tsnr_cli.control.dlmpc_kernels.fast_step`; None, when the
        step did not end optimal and some solve ended inconclusive (iteration limit or
        numerical failure), so that the controller's loop re-runs it with the Clarabel
        fallback of :meth:`solve_program` and a step is never counted infeasible on the
        strength of a failed solve (SPEC 7)."""
        pb = self.problem
        u_seq = np.empty((pb.n_h, 3))
        att = Attempt(-1, u_seq, True, "", 0, 0.0, x_pred=np.empty((pb.n_h, 6)), metrics=np.empty(6),
                      active_min=np.zeros(pb.n_nb, dtype=bool), active_max=np.zeros(pb.n_nb, dtype=bool))
        log = self._log
        t1 = time.perf_counter()
        path, iters, _ = kern.fast_step(self.cpack, self.ipack, VERIFY_TOLS, *raw, u_seq, att.x_pred, att.metrics,
                                        att.active_min, att.active_max, log)
        t_solve = time.perf_counter() - t1
        status, inconclusive = _log_status(tuple(log.tolist()))
        if path != kern.PATH_OPTIMAL and inconclusive:
            return None
        return att, _PATHS[path], status, int(iters), t_solve


#: the back-ends by the name ``MPCSettings.solver`` gives (the config schema's
#: ``controller.solver`` lists the same names, plus ``auto``; a unit test checks they agree)
BACKENDS: dict[str, type[Backend]] = {"ipm": IpmBackend, "clarabel": ClarabelBackend, "ipopt": IpoptBackend}
#: the back-end ``controller.solver: auto`` selects: the fastest that matches the IPOPT
#: reference on every benchmark instance (benchmarks/bench_solver.py)
DEFAULT_SOLVER = "ipm"


def backend_class(solver: str) -> type[Backend]:
    """The back-end a solver name (``MPCSettings.solver``, ``controller.solver``) stands for;
    ``auto`` is :data:`DEFAULT_SOLVER`."""
    return BACKENDS[DEFAULT_SOLVER if solver == "auto" else solver]


@functools.lru_cache(maxsize=None)
def _log_status(log: tuple) -> tuple[str, bool]:
    """Status text of a :func:`~dlmpc_kernels.fast_step` log and whether an attempt ended
    inconclusive (a handful of distinct logs occur, so each is formatted once)."""
    codes = [c for c in log if c >= 0]
    status = "; ".join(f"{MODE_NAMES[c // 10]}:{conic_ipm.STATUS_NAMES[c % 10]}" for c in codes)
    return status, any(c % 10 in conic_ipm.INCONCLUSIVE for c in codes)


def clarabel_solve(p, q, lb, ub, has_lb, has_ub, gl, hl, gc, hc, dims, tol, max_iter):
    """The cone program of :mod:`conic_ipm` solved by Clarabel (a fresh solver each call)."""
    import clarabel
    import scipy.sparse as sp

    n = q.shape[0]
    eye = np.eye(n)
    rows = [-eye[has_lb], eye[has_ub], gl, gc]
    g = np.vstack(rows)
    h = np.concatenate([-lb[has_lb], ub[has_ub], hl, hc])
    cones = [clarabel.NonnegativeConeT(int(has_lb.sum() + has_ub.sum() + hl.shape[0]))]
    cones += [clarabel.SecondOrderConeT(int(d)) for d in dims]
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.max_iter = int(max_iter)
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = max(tol, 1e-12)
    t1 = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(p)), q, sp.csc_matrix(g), h, cones, st)
    sol = solver.solve()
    t_solve = time.perf_counter() - t1
    status = str(sol.status)
    ok = status in ("Solved", "AlmostSolved")
    x = np.array(sol.x) if ok else np.zeros(n)
    return x, ok, status.lower(), int(sol.iterations), t_solve
