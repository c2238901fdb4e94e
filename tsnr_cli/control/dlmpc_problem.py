"""The per-agent DLMPC problem (SPEC 7): settings, constants, one step's data, checking.

:class:`AgentProblem` holds what defines one agent's problem and does not change between
steps (model, weights, neighbours, the condensed prediction and the scalings); its
:meth:`~AgentProblem.derive` gives one step's :class:`StepProblem`, and
:meth:`~AgentProblem.check` evaluates a plan on the true (non-convex) constraints. A
:class:`Backend` solves one problem mode of a step; the modes tried and what their checked
answers decide are :func:`~tsnr_cli.control.dlmpc_kernels.first_modes` and
:func:`~tsnr_cli.control.dlmpc_kernels.decide`, the same for every back-end.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from tsnr_cli.control import dlmpc_kernels as kern
from tsnr_cli.control.base import auxiliary_rollout

#: Verification tolerances: input box (relative to u_max), distances [m], and the
#: contraction as ``c_s f_l / u_max^2`` (dimensionless, ``c_s = 1/||B||^2``; 1e-6 of it is
#: about 1e-7 of the values f_l takes on the paper's problem).
VERIFY_TOL = {"box": 1e-9, "distance": 1e-7, "contraction": 1e-6}
#: the same, in the order :func:`~tsnr_cli.control.dlmpc_kernels.check_tolerances` takes them
VERIFY_TOLS = np.array([VERIFY_TOL["box"], VERIFY_TOL["distance"], VERIFY_TOL["contraction"]])

MODE_NAMES = {kern.MODE_HARD: "hard", kern.MODE_RELAX: "relaxed", kern.MODE_FIXED: "fixed-u0"}


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the per-agent DLMPC problem (SPEC 7, 8).

    Built from a validated config (:func:`tsnr_cli.sim.loop.mpc_settings`): the schema and
    the whole-scenario checks (:mod:`tsnr_cli.config.checks`) own every rule on these
    fields, with the file, line and field they come from, so none is repeated here.

    Parameters
    ----------
    horizon : int
        Prediction horizon N (paper 6).
    Q, R, P, Q_e : ndarray
        Tracking (6, 6), input (3, 3), neighbour (6, 6) and Lyapunov (6, 6) weights.
    u_max : float
        Input bound per axis [m/s^2].
    r_min, r_max : float
        Neighbour distance band [m].
    embedding : bool
        Observer embedding ``x~(1|k) = A x + B u - zeta``.
    embedding_horizon : bool
        With ``embedding``: ``-zeta`` held over every predicted step (offset-free MPC).
    terminal_cost : bool
        Add ``||x~(N|k) - tau(N)||^2_{Pf - W}``, ``Pf`` the DARE solution of ``(A, B, W, R)``
        and ``W`` the stage weight of x~ (Mayne et al. 2000): for an agent that sees the
        leader alone the cost becomes the unconstrained LQR's infinite-horizon cost; every
        agent's tail is the cost of returning to its own reference, which the auxiliary law
        and the contraction track as well (without it an agent down the chain tracks the
        reference only through its neighbours' one-step-old plans).
    input_deviation : bool
        Input cost ``||u - u_s||_R`` with ``u_s = u_n`` (plus ``pinv(B) zeta`` with
        ``embedding_horizon``) instead of ``||u||_R``.
    contraction : str
        ``worst_case``, ``nominal`` (no fbar term) or ``off``.
    fbar : float
        Design bound on ``||f||_2`` [m/s^2].
    on_infeasible : str
        ``relax-contraction`` or ``auxiliary``.
    relax_penalty : float
        Exact L1 penalty on the slack of the scaled contraction ``c_s f_l``.
    solver : str
        Back-end, a key of :data:`~tsnr_cli.control.dlmpc_backends.BACKENDS`: ``ipm``
        (default), ``clarabel`` or ``ipopt``.
    tol : float
        Interior-point tolerance (``ipm``, ``clarabel``) on residuals and complementarity
        of the scaled problem; IPOPT uses it as ``tol``.
    max_iter : int
        Iteration limit per solve.
    """

    horizon: int
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    Q_e: np.ndarray
    u_max: float
    r_min: float
    r_max: float
    embedding: bool
    contraction: str
    fbar: float
    on_infeasible: str = "relax-contraction"
    relax_penalty: float = 1e5
    embedding_horizon: bool = False
    terminal_cost: bool = False
    input_deviation: bool = False
    solver: str = "auto"
    tol: float = 1e-10
    max_iter: int = 60


@dataclass
class StepProblem:
    """Everything that defines one agent's problem at one step (inputs and derived data).

    ``c`` the free first state (A x - zeta or A x), ``xf`` (N, 6) the free prediction,
    ``nrm`` (n_nb, N, 3) the unit normals of the tangent half-spaces, ``ghat`` the scaled
    contraction gradient, ``q_hat`` the scaled linear cost, ``forced`` whether
    ``u~(0) = uhat`` is the only admissible first input, ``u_ws`` (N, 3) the warm start.
    """

    x: np.ndarray
    u_hat: np.ndarray
    zeta: np.ndarray
    tau_seq: np.ndarray
    u_n_seq: np.ndarray
    nb: np.ndarray
    u_ws: np.ndarray
    c: np.ndarray = field(default_factory=lambda: np.zeros(6))
    xf: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    nrm: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    ghat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u_ref: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    drift: np.ndarray = field(default_factory=lambda: np.zeros(6))
    forced: bool = False


@dataclass
class Attempt:
    """One solve of one problem mode; :meth:`AgentProblem.check` fills the rest."""

    mode: int
    u_seq: np.ndarray
    converged: bool
    status: str
    iterations: int
    solve_time_s: float
    x_pred: np.ndarray = None
    metrics: np.ndarray = None
    active_min: np.ndarray = None
    active_max: np.ndarray = None

    @property
    def objective(self) -> float:
        return float(self.metrics[0])

    def verdict(self, u_max: float) -> tuple[bool, bool]:
        """(safe, feasible): converged, and box and distances met within :data:`VERIFY_TOL`;
        and the contraction as well."""
        safe, feasible = kern.check_tolerances(self.metrics, u_max, *VERIFY_TOLS)
        return self.converged and safe, self.converged and feasible


class AgentProblem:
    """One agent's DLMPC problem: everything that is fixed for the run (SPEC 7).

    Parameters
    ----------
    a, b : ndarray
        Discrete model (6, 6), (6, 3).
    k_gain : ndarray
        Auxiliary gain (3, 6), used for the auxiliary candidate.
    settings : MPCSettings
    a_i0 : float
        Leader weight a_i0 (0: no tracking term).
    neighbour_weights : ndarray
        (n_nb,) a_ij for j in N_i; n_nb may be 0.
    rho : ndarray
        (n_nb,) safety tightening rho_ij [m].
    d_ij : ndarray
        (n_nb, 6) ``d_i - d_j`` with zero velocity part [m].
    """

    def __init__(self, a, b, k_gain, settings: MPCSettings, a_i0: float, neighbour_weights: np.ndarray,
                 rho: np.ndarray, d_ij: np.ndarray):
        s = settings
        self.settings = s
        self.a = np.ascontiguousarray(a, dtype=float)
        self.b = np.ascontiguousarray(b, dtype=float)
        self.k_gain = np.ascontiguousarray(k_gain, dtype=float)
        self.a_i0 = float(a_i0)
        self.a_nb = np.ascontiguousarray(np.asarray(neighbour_weights, dtype=float).reshape(-1))
        n_nb = self.a_nb.shape[0]
        self.rho = np.ascontiguousarray(np.asarray(rho, dtype=float).reshape(n_nb))
        self.d_nb = np.ascontiguousarray(np.asarray(d_ij, dtype=float).reshape(n_nb, 6))
        self.n_nb = n_nb
        self.r_lo = np.ascontiguousarray(s.r_min + self.rho)
        self.r_hi = np.ascontiguousarray(s.r_max - self.rho)  # non-empty: config/checks.py's rule
        self.n_h = int(s.horizon)
        self.u_max = float(s.u_max)
        self.q_w = np.ascontiguousarray(s.Q, dtype=float)
        self.r_w = np.ascontiguousarray(s.R, dtype=float)
        self.p_w = np.ascontiguousarray(s.P, dtype=float)
        self.qe = np.ascontiguousarray(s.Q_e, dtype=float)
        self.contraction_on = s.contraction != "off"
        self.fbar_eff = float(s.fbar) if s.contraction == "worst_case" else 0.0
        self._build_constants()

    def _build_constants(self):
        """Condensed prediction, Hessian and scalings; nothing here depends on the step."""
        a, b, n_h = self.a, self.b, self.n_h
        m = 3 * n_h
        apow = np.empty((n_h + 1, 6, 6))
        apow[0] = np.eye(6)
        for n in range(1, n_h + 1):
            apow[n] = a @ apow[n - 1]
        gam = np.zeros((n_h, 6, m))
        for n in range(n_h):
            for j in range(n + 1):
                gam[n, :, 3 * j:3 * j + 3] = apow[n - j] @ b
        w6 = self.a_nb.sum() * self.p_w + self.a_i0 * self.q_w
        hess = np.kron(np.eye(n_h), self.r_w)
        fc = np.zeros((m, 6))
        gps = np.zeros((m, 6 * n_h))
        gqs = np.zeros((m, 6 * n_h))
        for n in range(n_h):
            hess += gam[n].T @ w6 @ gam[n]
            fc += gam[n].T @ w6 @ apow[n]
            gps[:, 6 * n:6 * n + 6] = gam[n].T @ self.p_w
            gqs[:, 6 * n:6 * n + 6] = gam[n].T @ self.q_w
        # terminal weight Pf - W on the last state's deviation from the agent's own reference
        self.term = np.zeros((6, 6))
        self.gt = np.zeros((m, 6))
        if self.settings.terminal_cost:
            from scipy.linalg import solve_discrete_are

            self.p_f = solve_discrete_are(a, b, w6, self.r_w)
            self.term[:] = self.p_f - w6
            g_n = gam[n_h - 1]
            hess += g_n.T @ self.term @ g_n
            fc += g_n.T @ self.term @ apow[n_h - 1]
            self.gt[:] = g_n.T @ self.term
        # the drift's effect on the linear cost: x~(n+1) gains sum_{j<n} A^j drift
        fz = np.zeros((m, 6))
        if self.settings.embedding_horizon:
            acc = np.zeros((6, 6))
            for n in range(1, n_h):
                acc = acc + apow[n - 1]
                weight = w6 + (self.term if n == n_h - 1 else 0.0)
                fz += gam[n].T @ weight @ acc
        self.fz = fz
        self.apow, self.gam, self.hess = apow, np.ascontiguousarray(gam), hess
        self.fc, self.gps, self.gqs = fc, gps, gqs
        self.hs = float(np.mean(np.diag(hess)))
        self.ptil = np.ascontiguousarray(hess / self.hs)
        self.penalty_hat = self.settings.relax_penalty / (2.0 * self.hs)
        gp = gam[:, 0:3, :]
        self.ds = self.u_max * max(np.linalg.norm(gp[n], 2) for n in range(n_h))
        self.reach = np.ascontiguousarray(self.u_max * np.linalg.norm(gp, axis=1).sum(axis=1))
        self.c_s = 1.0 / np.linalg.norm(b, 2) ** 2
        self.bpinv = np.ascontiguousarray(np.linalg.pinv(b))
        mmat = b.T @ self.qe @ b
        self.mt = np.ascontiguousarray(self.c_s * mmat)
        if self.contraction_on:
            self.lt = np.ascontiguousarray(np.linalg.cholesky(self.mt).T)
            self.mt_inv = np.ascontiguousarray(np.linalg.inv(self.mt))
        else:
            self.lt = np.zeros((3, 3))
            self.mt_inv = np.zeros((3, 3))
        self.fhat = self.fbar_eff / self.u_max if self.contraction_on else -1.0

    def derive(self, x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws) -> StepProblem:
        """One step's problem from its inputs (contiguous arrays) and warm start."""
        prob = StepProblem(x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws=u_ws)
        n_h = self.n_h
        prob.c = np.empty(6)
        prob.q_hat = np.empty(3 * n_h)
        prob.ghat = np.empty(3)
        prob.xf = np.empty((n_h, 6))
        prob.nrm = np.empty((self.n_nb, n_h, 3))
        prob.u_ref = np.empty((n_h, 3))
        s = self.settings
        kern.step_references(s.embedding_horizon, s.input_deviation, zeta, u_n_seq, self.bpinv, prob.u_ref,
                             prob.drift)
        prob.forced = bool(kern.prepare(
            self.a, self.b, self.apow, self.gam, self.fc, self.gps, self.gqs, self.a_i0, self.a_nb,
            self.d_nb, self.u_max, self.hs, self.qe, self.c_s, self.mt_inv, self.fhat,
            s.embedding, x, u_hat, zeta, tau_seq, u_n_seq[0], nb, prob.u_ws, self.fz, self.gt, self.r_w,
            prob.u_ref, prob.drift, prob.c, prob.q_hat, prob.ghat, prob.xf, prob.nrm))
        return prob

    def check(self, att: Attempt, prob: StepProblem) -> Attempt:
        """Evaluate a plan on the true constraints (fills metrics, prediction, flags)."""
        att.x_pred = np.empty((self.n_h, 6))
        att.active_min = np.zeros(self.n_nb, dtype=bool)
        att.active_max = np.zeros(self.n_nb, dtype=bool)
        att.metrics = np.empty(6)
        kern.evaluate(np.ascontiguousarray(att.u_seq), self.a, self.b, prob.c, self.apow, self.gam,
                      self.p_w, self.q_w, self.r_w, self.a_i0, self.a_nb, self.d_nb, prob.tau_seq, prob.nb,
                      self.u_max, self.r_lo, self.r_hi, self.qe, self.c_s, self.fbar_eff,
                      self.contraction_on, prob.x, prob.u_hat, prob.u_n_seq[0], prob.u_ref, prob.drift,
                      self.term, att.x_pred, att.active_min, att.active_max, att.metrics)
        return att

    def auxiliary(self, prob: StepProblem):
        """The auxiliary candidate ``(u_seq, x_pred)`` of SPEC 7 (warm start and fallback)."""
        s = self.settings
        return auxiliary_rollout(self.a, self.b, self.k_gain, s.u_max, prob.x, prob.u_hat, prob.zeta,
                                 prob.tau_seq, prob.u_n_seq, s.embedding, s.embedding_horizon)


class Backend(ABC):
    """A solver of the modes of one agent's step problem (SPEC 7).

    Built once per agent from its :class:`AgentProblem`; :meth:`solve` is all the step
    sequence of :class:`~tsnr_cli.control.dlmpc.DLMPCController` asks of it. The registry
    of back-ends is :data:`tsnr_cli.control.dlmpc_backends.BACKENDS`.
    """

    #: the numba kernels (:func:`tsnr_cli.kernel_compile.signatures` names) a step calls
    compiled_kernels: tuple[str, ...] = ()
    #: whether it solves only the paper's problem (SPEC 7), not the certified design's
    #: additions (embedding over the horizon, terminal cost, input-deviation cost)
    paper_problem_only: bool = False

    def __init__(self, problem: AgentProblem):
        self.problem = problem

    @abstractmethod
    def solve(self, mode: int, prob: StepProblem) -> Attempt:
        """One solve of ``mode`` (``kern.MODE_HARD``, ``MODE_RELAX``, ``MODE_FIXED``), its
        plan clipped to the box but not yet checked against the constraints."""

    def step(self, raw: tuple):
        """The whole step sequence in one call, for a back-end that has a faster way of
        running it: ``(best, path, status, iterations, solve time)`` as the controller's
        loop returns it, or None to let that loop drive :meth:`solve`."""
        return None
