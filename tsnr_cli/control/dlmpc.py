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

Back-ends (``MPCSettings.solver``):

``ipm`` (default)
    A compiled dense interior-point method for the second-order cone form
    (:mod:`~tsnr_cli.control.conic_ipm`), assembled by compiled code from matrices
    precomputed at construction. It first solves the relaxed problem, whose exact L1
    penalty makes its solution the hard problem's whenever the slack comes out zero; only
    otherwise does it also try the hard problem, so a feasible step costs one solve.
    Infeasibility is only declared on a Farkas certificate found in the duals; a solve
    that ends with neither a point nor a certificate (iteration limit, numerical failure)
    is repeated with Clarabel before its mode is given up (status ``mode:code>clarabel:...``).
``clarabel``
    The same cone program handed to Clarabel (a fresh solver per solve; kept as an
    independent conic cross-check of ``ipm``).
``ipopt``
    The reference: a CasADi ``nlpsol`` built once per agent with the plain SPEC formulas
    (prediction by recursion, cost as written, ``||.||`` through an auxiliary variable),
    parameters re-set each step, following SPEC 7 literally: hard problem, then with
    ``u~(0) = uhat`` fixed when the first attempt fails or ends at the tip, the better
    verified answer kept, then the relaxed problem.

Whatever the back-end, the returned plan is re-evaluated here on the true (non-convex)
constraints and only called ``optimal`` when it meets all of them within
:data:`VERIFY_TOL`; a relaxed plan must meet the safety and box constraints; otherwise the
agent falls back to the auxiliary candidate. A step never raises for infeasibility.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from tsnr_cli.control import conic_ipm, dlmpc_kernels as kern
from tsnr_cli.control.base import StepSolution, auxiliary_rollout
from tsnr_cli.errors import ConfigError

CONTRACTIONS = ("worst_case", "nominal", "off")
ON_INFEASIBLE = ("relax-contraction", "auxiliary")
SOLVERS = ("ipm", "clarabel", "ipopt")

#: Verification tolerances: input box (relative to u_max), distances [m], and the
#: contraction as ``c_s f_l / u_max^2`` (dimensionless, ``c_s = 1/||B||^2``; 1e-6 of it is
#: about 1e-7 of the values f_l takes on the paper's problem).
VERIFY_TOL = {"box": 1e-9, "distance": 1e-7, "contraction": 1e-6}
#: iteration limit of the Clarabel fallback of ``ipm`` (it needs some 10..40)
CLARABEL_FALLBACK_ITER = 200


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the per-agent DLMPC problem (SPEC 7, 8).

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
        Back-end: ``ipm`` (default), ``clarabel`` or ``ipopt``.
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
    solver: str = "ipm"
    tol: float = 1e-10
    max_iter: int = 60

    def __post_init__(self):
        if int(self.horizon) < 1:
            raise ConfigError(f"controller horizon must be >= 1, got {self.horizon!r} (paper: 6)")
        for name, shape in (("Q", (6, 6)), ("R", (3, 3)), ("P", (6, 6)), ("Q_e", (6, 6))):
            mat = np.asarray(getattr(self, name), dtype=float)
            if mat.shape != shape:
                raise ConfigError(f"controller weight {name} must have shape {shape}, got {mat.shape}")
            if not np.allclose(mat, mat.T) or np.linalg.eigvalsh(0.5 * (mat + mat.T)).min() < -1e-12:
                raise ConfigError(f"controller weight {name} must be symmetric positive semidefinite")
        if np.linalg.eigvalsh(np.asarray(self.R, dtype=float)).min() <= 0.0:
            raise ConfigError("controller weight R must be positive definite (e.g. R = I3)")
        if not self.u_max > 0.0:
            raise ConfigError(f"u_max must be > 0 m/s^2, got {self.u_max!r} (paper: 0.02)")
        if not 0.0 <= self.r_min < self.r_max:
            raise ConfigError(f"need 0 <= r_min < r_max, got r_min={self.r_min!r}, r_max={self.r_max!r}")
        if self.contraction not in CONTRACTIONS:
            raise ConfigError(f"contraction must be one of {CONTRACTIONS}, got {self.contraction!r}")
        if self.on_infeasible not in ON_INFEASIBLE:
            raise ConfigError(f"on_infeasible must be one of {ON_INFEASIBLE}, got {self.on_infeasible!r}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"solver must be one of {SOLVERS}, got {self.solver!r} (default 'ipm')")
        if self.embedding_horizon and not self.embedding:
            raise ConfigError("embedding over the horizon needs the embedding on (controller.embedding: horizon)")
        if self.solver == "ipopt" and (self.embedding_horizon or self.terminal_cost or self.input_deviation):
            raise ConfigError("solver ipopt is the reference of the paper's problem only; with embedding horizon, "
                              "terminal_cost dare or input_cost deviation use solver: ipm (or clarabel)")
        if not self.fbar >= 0.0:
            raise ConfigError(f"fbar must be >= 0 m/s^2, got {self.fbar!r}")
        if not self.relax_penalty > 0.0:
            raise ConfigError(f"relax_penalty must be > 0, got {self.relax_penalty!r} (default 1e5)")
        if self.contraction != "off" and np.linalg.eigvalsh(np.asarray(self.Q_e, dtype=float)).min() <= 0.0:
            raise ConfigError("Q_e must be positive definite when the contraction is on")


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
class _Attempt:
    """One solve of one problem mode, already checked against the true constraints."""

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

    def safe(self, u_max: float) -> bool:
        """Converged, and box and distance constraints met within :data:`VERIFY_TOL`."""
        m = self.metrics
        return bool(self.converged and m[2] <= VERIFY_TOL["box"] * u_max
                    and m[3] <= VERIFY_TOL["distance"] and m[4] <= VERIFY_TOL["distance"])

    def feasible(self, u_max: float) -> bool:
        """Converged, and every constraint of the hard problem met (contraction included)."""
        return self.safe(u_max) and self.metrics[5] <= VERIFY_TOL["contraction"] * u_max**2

_MODE_NAMES = {kern.MODE_HARD: "hard", kern.MODE_RELAX: "relaxed", kern.MODE_FIXED: "fixed-u0"}
_PATHS = {kern.PATH_OPTIMAL: "optimal", kern.PATH_RELAXED: "relaxed", kern.PATH_AUXILIARY: "auxiliary"}


@functools.lru_cache(maxsize=None)
def _log_status(log: tuple) -> tuple[str, bool]:
    """Status text of a :func:`~dlmpc_kernels.fast_step` log and whether an attempt ended
    inconclusive (a handful of distinct logs occur, so each is formatted once)."""
    codes = [c for c in log if c >= 0]
    status = "; ".join(f"{_MODE_NAMES[c // 10]}:{conic_ipm.STATUS_NAMES[c % 10]}" for c in codes)
    return status, any(c % 10 in conic_ipm.INCONCLUSIVE for c in codes)


class DLMPCController:
    """Per-agent DLMPC problem, built once, solved at every step (SPEC 7).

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
    zeta_map : ndarray, optional
        (6, 6) applied to zeta before it enters the problem when the embedding is held over
        the horizon (:func:`~tsnr_cli.model.theory.observer_estimate_map`: exact in steady state);
        identity when not given.
    """

    def __init__(self, a, b, k_gain, settings: MPCSettings, a_i0: float,
                 neighbour_weights: np.ndarray, rho: np.ndarray, d_ij: np.ndarray, zeta_map=None):
        s = settings
        self.zeta_map = None if zeta_map is None or not s.embedding_horizon else np.asarray(zeta_map, dtype=float)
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
        self.r_hi = np.ascontiguousarray(s.r_max - self.rho)
        if np.any(self.r_lo >= self.r_hi):
            raise ConfigError("the tightened safe set [r_min + rho, r_max - rho] is empty for some neighbour")
        self.n_h = n_h = int(s.horizon)
        self.u_max = float(s.u_max)
        self.q_w = np.ascontiguousarray(s.Q, dtype=float)
        self.r_w = np.ascontiguousarray(s.R, dtype=float)
        self.p_w = np.ascontiguousarray(s.P, dtype=float)
        self.qe = np.ascontiguousarray(s.Q_e, dtype=float)
        self.contraction_on = s.contraction != "off"
        self.fbar_eff = float(s.fbar) if s.contraction == "worst_case" else 0.0
        self._build_constants()
        self._prev_u = None
        self._last_raw = None
        if s.solver == "ipopt":
            from tsnr_cli.control.dlmpc_ipopt import IpoptBackend

            self._ipopt = IpoptBackend(self)
        else:
            self._ipopt = None
        if s.solver == "clarabel":
            import clarabel  # noqa: F401  (fail at construction, not at the first step)

    # ------------------------------------------------------------------ constants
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
        # largest problem: v, t, sigma; every half-space and cone kept
        nfull = m + 2
        self._p = np.zeros((nfull, nfull))
        self._q = np.zeros(nfull)
        self._lb = np.zeros(nfull)
        self._ub = np.zeros(nfull)
        self._hlb = np.zeros(nfull, dtype=np.bool_)
        self._hub = np.zeros(nfull, dtype=np.bool_)
        self._x0 = np.zeros(nfull)
        self._xs = np.zeros(nfull)
        ml = self.n_nb * n_h
        mc = 4 * self.n_nb * n_h + 9
        self._gl = np.zeros((max(ml, 1), nfull))
        self._hl = np.zeros(max(ml, 1))
        self._gc = np.zeros((mc, nfull))
        self._hc = np.zeros(mc)
        self._dims = np.zeros(self.n_nb * n_h + 2, dtype=np.int64)
        self._info = np.zeros(3)
        s = self.settings
        blocks = {
            "a": a, "b": b, "apow": apow, "gam": gam, "fc": fc, "gps": gps, "gqs": gqs,
            "ptil": self.ptil, "qe": self.qe, "mt": self.mt, "lt": self.lt, "mt_inv": self.mt_inv,
            "a_nb": self.a_nb, "d_nb": self.d_nb, "r_lo": self.r_lo, "r_hi": self.r_hi,
            "reach": self.reach, "p_w": self.p_w, "q_w": self.q_w, "r_w": self.r_w, "k_gain": self.k_gain,
            "scalars": [self.a_i0, self.u_max, self.hs, self.c_s, self.fhat, self.ds, self.penalty_hat,
                        self.fbar_eff, s.tol, float(s.embedding), float(s.embedding_horizon),
                        float(s.input_deviation)],
            "fz": self.fz, "term": self.term, "gt": self.gt, "bpinv": self.bpinv,
        }
        ints = (n_h, self.n_nb, int(self.contraction_on), int(s.on_infeasible == "relax-contraction"),
                int(s.max_iter))
        self._cpack, self._ipack = kern.pack_constants(blocks, n_h, self.n_nb, ints)
        self._tols = np.array([VERIFY_TOL["box"], VERIFY_TOL["distance"], VERIFY_TOL["contraction"]])
        self._log = np.zeros(8, dtype=np.int64)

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
        if self.settings.solver == "ipm":
            sol = self._compute_ipm(t0, x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj)
            if sol is not None:
                return sol
            # an attempt ended without a point or a verdict: the same sequence once more,
            # each inconclusive solve handed to Clarabel (see _solve_conic)
            prob = self._derive(*self._last_raw)
        else:
            prob = self._prepare(x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj)
        if self._ipopt is not None:
            best, path, status, iters, t_solve = self._flow_reference(prob)
        else:
            best, path, status, iters, t_solve = self._flow_fast(prob)
        if best is None:
            u_seq, x_pred = self._auxiliary(prob)
            best = self._check(_Attempt(-1, u_seq, True, "", 0, 0.0), prob)
            path = "auxiliary"
        self._prev_u = best.u_seq.copy()
        fl = float(best.metrics[1])
        # box [m/s^2], distances [m] and the scaled contraction excess c_s max(f_l, 0)
        violation = float(np.max(best.metrics[2:6]))
        return StepSolution(
            u=best.u_seq[0].copy(), x_pred=best.x_pred, path=path, status=status,
            iterations=iters, solve_time_s=t_solve, wall_time_s=time.perf_counter() - t0,
            objective=best.objective, f_l=fl, active_min=best.active_min,
            active_max=best.active_max, violation=float(violation),
        )

    def _warm_start(self, x, u_hat, zeta, tau_seq, u_n_seq):
        if self._prev_u is None:
            return np.ascontiguousarray(auxiliary_rollout(
                self.a, self.b, self.k_gain, self.u_max, x, u_hat, zeta, tau_seq, u_n_seq,
                self.settings.embedding, self.settings.embedding_horizon)[0])
        # the previous plan shifted by one step, its last input held
        u_ws = np.empty_like(self._prev_u)
        u_ws[:-1] = self._prev_u[1:]
        u_ws[-1] = self._prev_u[-1]
        return u_ws

    def _compute_ipm(self, t0, x, u_hat, zeta, tau_seq, u_n_seq, nb) -> StepSolution | None:
        """The ``ipm`` back-end: the whole sequence of attempts in one compiled call.

        Returns None, leaving the warm start untouched, when the step did not end optimal
        and some attempt ended inconclusive (iteration limit or numerical failure): the
        caller then re-runs the sequence with the Clarabel fallback, so that a step is
        never counted infeasible on the strength of a failed solve (SPEC 7).
        """
        x = np.ascontiguousarray(x, dtype=float)
        u_hat = np.ascontiguousarray(u_hat, dtype=float)
        zeta = np.ascontiguousarray(zeta, dtype=float)
        tau_seq = np.ascontiguousarray(tau_seq, dtype=float)
        u_n_seq = np.ascontiguousarray(u_n_seq, dtype=float)
        nb = np.ascontiguousarray(nb, dtype=float).reshape(self.n_nb, self.n_h, 6)
        u_ws = self._warm_start(x, u_hat, zeta, tau_seq, u_n_seq)
        self._last_raw = (x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws)
        u_seq = np.empty((self.n_h, 3))
        x_pred = np.empty((self.n_h, 6))
        metrics = np.empty(6)
        a_min = np.zeros(self.n_nb, dtype=bool)
        a_max = np.zeros(self.n_nb, dtype=bool)
        log = self._log
        t1 = time.perf_counter()
        path, iters, _ = kern.fast_step(self._cpack, self._ipack, self._tols, x, u_hat, zeta, tau_seq,
                                        u_n_seq, nb, u_ws, u_seq, x_pred, metrics, a_min, a_max, log)
        t_solve = time.perf_counter() - t1
        status, inconclusive = _log_status(tuple(log.tolist()))
        if path != kern.PATH_OPTIMAL and inconclusive:
            return None
        self._prev_u = u_seq
        return StepSolution(
            u=u_seq[0].copy(), x_pred=x_pred, path=_PATHS[path], status=status, iterations=int(iters),
            solve_time_s=t_solve, wall_time_s=time.perf_counter() - t0, objective=float(metrics[0]),
            f_l=float(metrics[1]), active_min=a_min, active_max=a_max,
            violation=float(max(metrics[2], metrics[3], metrics[4], metrics[5])),
        )

    @property
    def last_problem(self) -> StepProblem | None:
        """The problem of the latest :meth:`compute` call with its derived data."""
        if self._last_raw is None:
            return None
        return self._derive(*self._last_raw)

    def reset(self):
        """Forget the previous plan (the next warm start is the auxiliary rollout)."""
        self._prev_u = None

    # ------------------------------------------------------------------ pieces
    def _auxiliary(self, prob: StepProblem):
        s = self.settings
        return auxiliary_rollout(self.a, self.b, self.k_gain, s.u_max, prob.x, prob.u_hat, prob.zeta,
                                 prob.tau_seq, prob.u_n_seq, s.embedding, s.embedding_horizon)

    def _prepare(self, x, u_hat, zeta, tau_seq, u_n_seq, nb) -> StepProblem:
        x = np.ascontiguousarray(x, dtype=float)
        u_hat = np.ascontiguousarray(u_hat, dtype=float)
        zeta = np.ascontiguousarray(zeta, dtype=float)
        tau_seq = np.ascontiguousarray(tau_seq, dtype=float)
        u_n_seq = np.ascontiguousarray(u_n_seq, dtype=float)
        nb = np.ascontiguousarray(np.asarray(nb, dtype=float).reshape(self.n_nb, self.n_h, 6))
        u_ws = self._warm_start(x, u_hat, zeta, tau_seq, u_n_seq)
        self._last_raw = (x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws)
        return self._derive(*self._last_raw)

    def _derive(self, x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws) -> StepProblem:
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

    def _check(self, att: _Attempt, prob: StepProblem) -> _Attempt:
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

    def _feasible(self, att: _Attempt) -> bool:
        return att.feasible(self.u_max)

    def _safe(self, att: _Attempt) -> bool:
        return att.safe(self.u_max)

    def _solve_conic(self, mode: int, prob: StepProblem, max_iter: int | None = None,
                     box_check: bool = True) -> _Attempt:
        """Assemble the cone program of one mode and solve it with ``ipm`` or ``clarabel``
        (unless the assembly certifies it infeasible over the box and ``box_check``)."""
        n, ml, mc, nc, box_infeasible = kern.assemble(
            mode, self.n_h, self.ptil, self.gam, self.ds, self.u_max, self.r_lo, self.r_hi, self.reach,
            self.mt, self.lt, self.fhat, self.penalty_hat, self.contraction_on, prob.u_hat, prob.q_hat,
            prob.ghat, prob.xf, prob.nb, prob.nrm, prob.u_ws, self._p, self._q, self._lb, self._ub,
            self._hlb, self._hub, self._gl, self._hl, self._gc, self._hc, self._dims, self._x0)
        if box_infeasible and box_check:
            att = _Attempt(mode, self._auxiliary(prob)[0], False,
                           f"{_MODE_NAMES[mode]}:{conic_ipm.STATUS_NAMES[conic_ipm.BOX_INFEASIBLE]}", 0, 0.0)
            return self._check(att, prob)
        max_iter = self.settings.max_iter if max_iter is None else max_iter
        args = (self._p[:n, :n], self._q[:n], self._lb[:n], self._ub[:n], self._hlb[:n], self._hub[:n],
                self._gl[:ml, :n], self._hl[:ml], self._gc[:mc, :n], self._hc[:mc], self._dims[:nc])
        if self.settings.solver == "clarabel":
            xs, ok, status, iters, t_solve = _clarabel_solve(*args, self.settings.tol, max_iter)
        else:
            xs = self._xs[:n]
            t1 = time.perf_counter()
            code, iters = conic_ipm.solve(*args, self._x0[:n], self.settings.tol, max_iter, xs, self._info)
            t_solve = time.perf_counter() - t1
            # an almost-converged stop is used: the check on the true constraints decides
            ok = code in (conic_ipm.CONVERGED, conic_ipm.ALMOST)
            status = conic_ipm.STATUS_NAMES[code]
            if code in conic_ipm.INCONCLUSIVE:
                # no point and no infeasibility certificate: ask Clarabel (homogeneous
                # embedding, so it either solves or certifies) before giving up on the mode
                xs, ok, c_status, c_iters, c_time = _clarabel_solve(
                    *args, self.settings.tol, max(max_iter, CLARABEL_FALLBACK_ITER))
                status = f"{status}>clarabel:{c_status}"
                iters += c_iters
                t_solve += c_time
        u_seq = np.empty((self.n_h, 3))
        flat = u_seq.reshape(-1)
        if mode == kern.MODE_FIXED:
            flat[:3] = prob.u_hat
            flat[3:] = np.clip(xs[:3 * self.n_h - 3], -1.0, 1.0) * self.u_max
        else:
            flat[:] = np.clip(xs[:3 * self.n_h], -1.0, 1.0) * self.u_max
        att = _Attempt(mode, u_seq, bool(ok), f"{_MODE_NAMES[mode]}:{status}", int(iters), t_solve)
        return self._check(att, prob)

    def _flow_fast(self, prob: StepProblem):
        """Relaxed-first sequence of the cone back-ends (see the module docstring)."""
        relax = self.settings.on_infeasible == "relax-contraction"
        tried = []

        def run(mode, max_iter=None):
            att = self._solve_conic(mode, prob, max_iter)
            tried.append(att)
            return att

        def done(att, path):
            iters = sum(t.iterations for t in tried)
            t_solve = sum(t.solve_time_s for t in tried)
            status = "; ".join(t.status for t in tried)
            return att, path, status, iters, t_solve

        if not self.contraction_on:
            att = run(kern.MODE_HARD)
            return done(att if self._feasible(att) else None, "optimal")
        if prob.forced:
            att = run(kern.MODE_FIXED)
            if self._feasible(att):
                return done(att, "optimal")
        elif relax:
            att = run(kern.MODE_RELAX)
            if self._feasible(att):
                # zero slack: by exactness of the L1 penalty this is the hard optimum
                return done(att, "optimal")
            if not self._safe(att):
                return done(None, "auxiliary")
            relaxed = att
            hard = run(kern.MODE_HARD)
            if self._feasible(hard):
                return done(hard, "optimal")
            fixed = run(kern.MODE_FIXED)
            if self._feasible(fixed):
                return done(fixed, "optimal")
            return done(relaxed, "relaxed")
        else:
            att = run(kern.MODE_HARD)
            if self._feasible(att):
                return done(att, "optimal")
            att = run(kern.MODE_FIXED)
            if self._feasible(att):
                return done(att, "optimal")
        if relax:
            att = run(kern.MODE_RELAX)
            if self._safe(att):
                return done(att, "relaxed")
        return done(None, "auxiliary")

    def _flow_reference(self, prob: StepProblem):
        """SPEC 7 taken literally, with IPOPT: hard, fixed-u0 when needed, relaxed."""
        tried = []

        def run(mode):
            u_seq, ok, status, iters, t_solve = self._ipopt.solve(mode, prob)
            att = self._check(_Attempt(mode, u_seq, ok, f"{_MODE_NAMES[mode]}:{status}", iters, t_solve), prob)
            tried.append(att)
            return att

        def done(att, path):
            return (att, path, "; ".join(t.status for t in tried), sum(t.iterations for t in tried),
                    sum(t.solve_time_s for t in tried))

        cands = []
        if not self.contraction_on:
            att = run(kern.MODE_HARD)
            return done(att if self._feasible(att) else None, "optimal")
        if prob.forced:
            att = run(kern.MODE_FIXED)
            if self._feasible(att):
                cands.append(att)
        else:
            att = run(kern.MODE_HARD)
            if self._feasible(att):
                cands.append(att)
            near_tip = np.max(np.abs(att.u_seq[0] - prob.u_hat)) <= 1e-6 * self.u_max
            if not cands or near_tip:
                fixed = run(kern.MODE_FIXED)
                if self._feasible(fixed):
                    cands.append(fixed)
        if cands:
            return done(min(cands, key=lambda t: t.objective), "optimal")
        if self.settings.on_infeasible == "relax-contraction":
            att = run(kern.MODE_RELAX)
            if self._safe(att):
                return done(att, "relaxed")
        return done(None, "auxiliary")


def _clarabel_solve(p, q, lb, ub, has_lb, has_ub, gl, hl, gc, hc, dims, tol, max_iter):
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
