"""Build a scenario from a validated config and run the synchronous closed loop (SPEC 10).

No file I/O here: every step's records go to a ``sink`` callable (the store, or a list
in tests). Plants and controllers plug in through small interfaces:

* plant: ``step(k, t, x, u, f_held) -> (x_next, f_applied)``, ``records()``, ``static()``;
* controller: ``compute(k, x, u_hat, zeta, tau_seq, u_n_seq, neighbour_traj) -> StepSolution``.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass
from typing import Callable

import numpy as np

from tsnr_cli.model.communication import neighbour_pairs, neighbours_of
from tsnr_cli.config.schema import ExperimentConfig, as_matrix
from tsnr_cli.control.base import AuxiliaryController, auxiliary_input
from tsnr_cli.model.design import auxiliary_gain, input_weight_matrix
from tsnr_cli.model.disturbances import Disturbance, build_disturbance, design_bound
from tsnr_cli.model.dynamics import build_reference, discretise, initial_state, reference_inputs, reference_states
from tsnr_cli.errors import SimulationError
from tsnr_cli.model.observer import Observer, observer_matrices
from tsnr_cli.model.theory import compensated, compensation_gain, lyapunov_weights


def build_plant(cfg: ExperimentConfig, disturbance: Disturbance, x0: np.ndarray):
    sim = cfg.simulation
    if sim.plant == "discrete":
        from tsnr_cli.plants.hill import DiscretePlant

        return DiscretePlant(sim.orbit_rate_radps, sim.dt_s, disturbance)
    if sim.plant == "continuous":
        from tsnr_cli.plants.hill import ContinuousPlant

        return ContinuousPlant(sim.orbit_rate_radps, sim.dt_s, disturbance, sim.substeps)
    from tsnr_cli.plants.net import NetPlant

    return NetPlant(cfg.net, sim.orbit_rate_radps, sim.dt_s, x0, disturbance)


def tightening(cfg: ExperimentConfig, a, b) -> np.ndarray:
    """rho_ij = rho_i + rho_j for every ordered agent pair (M, M) [m] (SPEC 11).

    A number in ``safety.tightening`` is rho_ij itself, the same for every pair.
    """
    m = cfg.n_agents
    t = cfg.safety.tightening
    if t == "none":
        return np.zeros((m, m))
    if t == "theorem1":
        from tsnr_cli.model.theory import theorem1_results

        rho_i = np.array([r.rho for r in theorem1_results(cfg)])
        return rho_i[:, None] + rho_i[None, :]
    return np.full((m, m), float(t))


def mpc_settings(cfg: ExperimentConfig, q_e: np.ndarray):
    """The per-agent problem's settings from a validated config (SPEC 7, 8; README dlmpc-certified)."""
    from tsnr_cli.control.dlmpc import MPCSettings

    c, s = cfg.controller, cfg.safety
    embedding, contraction, _ = c.resolved_flags()
    return MPCSettings(
        horizon=c.horizon, Q=as_matrix(c.Q, 6), R=input_weight_matrix(c), P=as_matrix(c.P, 6), Q_e=q_e,
        u_max=c.u_max_mps2, r_min=s.r_min_m, r_max=s.r_max_m, embedding=embedding, contraction=contraction,
        fbar=design_bound(cfg.disturbance, cfg.n_agents), on_infeasible=c.on_infeasible,
        relax_penalty=c.relax_penalty, embedding_horizon=c.embedding_mode() == "horizon",
        terminal_cost=c.design("terminal_cost") == "dare", input_deviation=c.design("input_cost") == "deviation",
        solver=c.solver,
    )


def build_controllers(cfg: ExperimentConfig, a, b, rho, q_e):
    c = cfg.controller
    embedding, contraction, _ = c.resolved_flags()
    k_gain = auxiliary_gain(c)
    if c.variant == "auxiliary":
        return [AuxiliaryController(a, b, k_gain, c.u_max_mps2, embedding) for _ in range(cfg.n_agents)]
    from tsnr_cli.control.dlmpc import DLMPCController

    from tsnr_cli.model.theory import observer_estimate_map

    settings = mpc_settings(cfg, q_e)
    zeta_map = observer_estimate_map(a, b, *observer_matrices(cfg, a))
    adj = np.asarray(cfg.topology.adjacency, dtype=float)
    d = np.asarray(cfg.formation.offsets_m, dtype=float)
    out = []
    for i in range(cfg.n_agents):
        nb = neighbours_of(adj, i)
        d_ij = np.zeros((len(nb), 6))
        d_ij[:, :3] = d[i] - d[nb] if nb else np.zeros((0, 3))
        out.append(DLMPCController(a, b, k_gain, settings, float(adj[i + 1, 0]),
                                   adj[i + 1, [j + 1 for j in nb]], rho[i, nb], d_ij, zeta_map))
    return out


@dataclass
class Scenario:
    """Everything the loop needs, built once from a config."""

    cfg: ExperimentConfig
    a: np.ndarray
    b: np.ndarray
    k_gain: np.ndarray
    q_e: np.ndarray
    q_chi: np.ndarray
    n_steps: int
    horizon: int
    tau: np.ndarray  # (K+N+1, M, 6)
    u_n: np.ndarray  # (K+N, M, 3)
    x0: np.ndarray
    disturbance: Disturbance
    plant: object
    observer: Observer
    controllers: list
    mailbox: object
    neighbours: list[list[int]]
    pairs: list[tuple[int, int]]
    aux_uses_observer: bool
    embedding: bool
    aux_compensation: np.ndarray | None = None  # F (3, 6): uhat also gets + F zeta (README dlmpc-certified)

    @functools.cached_property
    def neighbour_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Receiver and neighbour of every link, receivers in order, each one's neighbours
        in the order of ``neighbours`` (the order of a controller's per-neighbour flags)."""
        rows = np.array([i for i, nb in enumerate(self.neighbours) for _ in nb], dtype=np.intp)
        cols = np.array([j for nb in self.neighbours for j in nb], dtype=np.intp)
        return rows, cols

    @functools.cached_property
    def by_agent(self) -> tuple[np.ndarray, np.ndarray]:
        """``tau`` (M, K+N+1, 6) and ``u_n`` (M, K+N, 3) agent by agent, so that an agent's
        window at a step is a contiguous view the controller uses as it is, not a copy."""
        return np.ascontiguousarray(self.tau.transpose(1, 0, 2)), np.ascontiguousarray(self.u_n.transpose(1, 0, 2))


def build_scenario(cfg: ExperimentConfig) -> Scenario:
    sim = cfg.simulation
    a, b = discretise(sim.orbit_rate_radps, sim.dt_s)
    n_steps = int(round(sim.duration_s / sim.dt_s))
    horizon = cfg.controller.horizon
    times = np.arange(n_steps + horizon + 1) * sim.dt_s
    tau = reference_states(build_reference(cfg), np.asarray(cfg.formation.offsets_m, dtype=float), times)
    u_n = reference_inputs(a, b, tau)
    x0 = initial_state(cfg)
    disturbance = build_disturbance(cfg.disturbance, cfg.n_agents, sim.seed)
    plant = build_plant(cfg, disturbance, x0)
    observer = Observer(a, b, *observer_matrices(cfg, a), x0)
    rho = tightening(cfg, a, b)
    q_e, q_chi = lyapunov_weights(cfg, a, b)
    controllers = build_controllers(cfg, a, b, rho, q_e)
    embedding, _, aux_state = cfg.controller.resolved_flags()
    mailbox = None
    if cfg.controller.variant != "auxiliary":
        from tsnr_cli.model.communication import Mailbox

        drop_seed = int(np.random.SeedSequence([sim.seed, 1]).generate_state(1)[0])
        links = np.asarray(cfg.topology.adjacency, dtype=bool)[1:, 1:]
        mailbox = Mailbox(a, x0, horizon, cfg.communication.delay_steps, cfg.communication.drop_probability,
                          drop_seed, links)
    return Scenario(
        cfg, a, b, auxiliary_gain(cfg.controller), q_e, q_chi, n_steps, horizon, tau, u_n, x0, disturbance, plant, observer,
        controllers, mailbox,
        [neighbours_of(cfg.topology.adjacency, i) for i in range(cfg.n_agents)],
        neighbour_pairs(cfg.topology.adjacency), aux_state == "observer", embedding,
        compensation_gain(a, b, *observer_matrices(cfg, a)) if compensated(cfg) else None,
    )


def _distances(x: np.ndarray, pairs) -> np.ndarray:
    if not pairs:
        return np.zeros(0)
    i, j = _pair_index(tuple(pairs))
    d = x[i, :3] - x[j, :3]
    return np.sqrt(np.add.reduce(d * d, axis=1))  # what np.linalg.norm(d, axis=1) computes, without its checks


@functools.lru_cache(maxsize=64)
def _pair_index(pairs: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of the pairs' first and second agents (built once, read every sample)."""
    i, j = np.array(pairs).T
    return i, j


def static_records(sc: Scenario) -> dict:
    """Datasets written once before the loop."""
    out = {
        "distance_pairs": np.array(sc.pairs, dtype=int).reshape(-1, 2) + 1,  # 1-based agent numbers
        "adjacency": np.asarray(sc.cfg.topology.adjacency, dtype=int),
        "offsets": np.asarray(sc.cfg.formation.offsets_m, dtype=float),
        "model/A": sc.a,
        "model/B": sc.b,
        "model/K": sc.k_gain,
        "fbar": sc.disturbance.fbar,
    }
    out.update(sc.plant.static())
    return out


def sample_record(sc: Scenario, k: int, x: np.ndarray, x_e: np.ndarray | None = None) -> dict:
    """Per-sample datasets at sample k (length K+1 in the file); ``x_e`` the observer error
    at that sample when already computed."""
    if x_e is None:
        x_e, _ = sc.observer.correction(x)
    return {
        "time": k * sc.cfg.simulation.dt_s,
        "state": x,
        "reference": sc.tau[k],
        "distance": _distances(x, sc.pairs),
        "observer/x_o": sc.observer.x_o.copy(),
        "observer/psi": sc.observer.psi.copy(),
        "observer/x_e": x_e,
    }


def run_loop(sc: Scenario, sink: Callable[[dict, bool], None], progress: Callable[[int, int], None] | None = None,
             should_stop: Callable[[], bool] | None = None) -> None:
    """Run the closed loop, calling ``sink(record, is_step)`` for the initial sample and each step.

    ``should_stop`` is asked before every step; when it answers True the loop raises
    KeyboardInterrupt between steps, so a stop never lands inside a half-done step.
    On a fresh install a second process compiles some of the kernels meanwhile
    (:mod:`tsnr_cli.kernel_compile`).
    """
    from tsnr_cli.kernel_compile import BackgroundCompile

    with BackgroundCompile(_helper_kernels(sc)):
        _run_loop(sc, sink, progress, should_stop)


def _helper_kernels(sc: Scenario) -> list[str]:
    """The kernels of :data:`~tsnr_cli.kernel_compile.HELPER_KERNELS` this run calls."""
    from tsnr_cli.kernel_compile import HELPER_KERNELS

    backend = getattr(sc.controllers[0], "backend", None)
    names = [n for n in getattr(backend, "compiled_kernels", ()) if n in HELPER_KERNELS]
    if sc.cfg.simulation.plant == "net":
        if sc.plant.system.grid is not None and not sc.plant.generic_kernel:
            names.append("net_kernel.advance_grid")
        names.append("net_kernel.element_state")
    return names


def _run_loop(sc: Scenario, sink, progress, should_stop) -> None:
    m, n_h, dt = sc.cfg.n_agents, sc.horizon, sc.cfg.simulation.dt_s
    u_max = sc.cfg.controller.u_max_mps2
    x = sc.x0.copy()
    _warm_up(sc)
    x_e, zeta = sc.observer.correction(x)
    sink(sample_record(sc, 0, x, x_e), False)
    record_prediction = sc.cfg.output.record_prediction
    tau_i, u_n_i = sc.by_agent
    for k in range(sc.n_steps):
        if should_stop is not None and should_stop():
            raise KeyboardInterrupt
        t = k * dt
        # 2: x_e(k), zeta(k), computed with the sample record of x(k) below
        x_used = sc.observer.x_o if sc.aux_uses_observer else x
        tau_k, u_n_k = sc.tau[k], sc.u_n[k]
        u_ff = u_n_k if sc.aux_compensation is None else u_n_k + zeta @ sc.aux_compensation.T
        u_hat = auxiliary_input(sc.k_gain, tau_k, x_used, u_ff, u_max)   # 3, every agent
        trajs = _neighbour_trajs(sc, k)
        sols = [sc.controllers[i].compute(k, x[i], u_hat[i], zeta[i], tau_i[i, k:k + n_h + 1],   # 4
                                          u_n_i[i, k:k + n_h], trajs[i]) for i in range(m)]
        u = np.array([sol.u for sol in sols])
        _require_finite(k, dt, input=u)
        psi_k = sc.observer.psi.copy()
        sc.observer.update(u, x_e, zeta)                             # 5
        if sc.mailbox is not None:                                   # 6
            for i in range(m):
                sc.mailbox.broadcast(k, i, sols[i].x_pred)
        chi = np.concatenate((x_e, psi_k), axis=1)
        e = tau_k - x
        lyapunov = 0.5 * np.einsum("ij,jk,ik->i", chi, sc.q_chi, chi) + 0.5 * np.einsum("ij,jk,ik->i", e, sc.q_e, e)
        record = _step_record(sc, u, u_hat, zeta, lyapunov, sols, record_prediction)
        x_next, f_applied = sc.plant.step(k, t, x, u, sc.disturbance.held(k))   # 7
        _require_finite(k, dt, state=x_next, disturbance=f_applied, lyapunov=lyapunov)
        record["disturbance"] = f_applied
        record.update(sc.plant.records())
        x = x_next
        x_e, zeta = sc.observer.correction(x)
        record.update(sample_record(sc, k + 1, x, x_e))
        _require_finite(k, dt, sc.pairs, distance=record["distance"])
        sink(record, True)
        if progress is not None:
            progress(k + 1, sc.n_steps)


_FINITE_LABELS = {"input": "input", "state": "state", "disturbance": "applied disturbance",
                  "lyapunov": "Lyapunov value", "distance": "distance"}


def _require_finite(k: int, dt: float, pairs=(), **quantities: np.ndarray) -> None:
    """Stop the run at step ``k`` (0-based) when a quantity is not finite: per spacecraft
    (axis 0), or per neighbour pair for ``distance``."""
    for name, value in quantities.items():
        if np.isfinite(value).all():
            continue
        bad = ~np.isfinite(value)
        n = int(np.argwhere(bad)[0][0])
        who = f"pair {pairs[n][0] + 1}-{pairs[n][1] + 1}" if name == "distance" else f"spacecraft {n + 1}"
        kept = f"{k} step{'s' if k != 1 else ''}"
        raise SimulationError(f"step {k + 1} (t = {(k + 1) * dt:.3f} s): the {_FINITE_LABELS[name]} of {who} is not "
                              f"finite; the run stops with the {kept} before it stored, marked failed")


def _neighbour_trajs(sc: Scenario, k: int, agents=None) -> list[np.ndarray]:
    """Assumed trajectories of each agent's neighbours at step k, (n_nb, N, 6) per agent (of
    every agent, or of ``agents``). A sender's assumed trajectory depends only on the
    broadcast its receiver holds (the same one for all of them unless drops differ), so each
    distinct one is computed once and copied."""
    agents = range(sc.cfg.n_agents) if agents is None else agents
    if sc.mailbox is None:
        return [np.zeros((0, sc.horizon, 6)) for _ in agents]
    out, known = [], {}
    for i in agents:
        nb = sc.neighbours[i]
        traj = np.empty((len(nb), sc.horizon, 6))
        for n, j in enumerate(nb):
            s = sc.mailbox.source(k, i, j)
            if (j, s) in known:
                traj[n] = known[j, s]
            else:
                known[j, s] = sc.mailbox.trajectory(k, j, s, out=traj[n])
        out.append(traj)
    return out


def _warm_up(sc: Scenario) -> None:
    """Load (or, on a fresh install, compile) the controller's kernels before the first step.

    Otherwise the one-off cost lands in the first step's recorded solve time. The solve is
    thrown away and the controller reset, so the run itself is unchanged.
    """
    ctrl = sc.controllers[0]
    if not hasattr(ctrl, "reset"):
        return
    traj = _neighbour_trajs(sc, 0, (0,))[0]
    x_e, zeta = sc.observer.correction(sc.x0)
    u_hat = auxiliary_input(sc.k_gain, sc.tau[0, 0], sc.x0[0], sc.u_n[0, 0], sc.cfg.controller.u_max_mps2)
    ctrl.compute(0, sc.x0[0], u_hat, zeta[0], sc.tau[: sc.horizon + 1, 0], sc.u_n[: sc.horizon, 0], traj)
    ctrl.reset()


def _step_record(sc: Scenario, u, u_hat, zeta, lyapunov, sols, record_prediction) -> dict:
    """Per-step datasets (length K in the file), except the plant's (``disturbance``, ``net/*``)."""
    m = len(sols)
    active_min = np.zeros((m, m), dtype=bool)
    active_max = np.zeros((m, m), dtype=bool)
    rows, cols = sc.neighbour_index
    if any(s.active_min.size for s in sols):  # the DLMPC flags every neighbour, the auxiliary law none
        active_min[rows, cols] = np.concatenate([s.active_min for s in sols])
        active_max[rows, cols] = np.concatenate([s.active_max for s in sols])
    # the float fields in one array: one conversion per step instead of five
    nums = np.array([(s.solve_time_s, s.wall_time_s, s.objective, s.f_l, s.violation) for s in sols])
    rec = {
        "input": u,
        "input_aux": u_hat,
        "lyapunov": lyapunov,
        "observer/zeta": zeta,
        "solver/path": [s.path for s in sols],
        "solver/status": [s.status for s in sols],
        "solver/fallback": np.array([s.path != "optimal" for s in sols]),
        "solver/iterations": np.array([s.iterations for s in sols], dtype=np.int32),
        "solver/solve_time_s": nums[:, 0],
        "solver/wall_time_s": nums[:, 1],
        "solver/objective": nums[:, 2],
        "solver/f_l": nums[:, 3],
        "solver/violation": nums[:, 4],
        "solver/active_min": active_min,
        "solver/active_max": active_max,
    }
    if record_prediction:
        rec["prediction"] = np.array([s.x_pred for s in sols])
    return rec
