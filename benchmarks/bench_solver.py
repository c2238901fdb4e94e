"""Per-agent DLMPC solve time and agreement of the back-ends (issue 5).

Runs a short closed loop of the paper's scenario (SPEC 2: four agents, chain topology,
trajectory 1, discrete plant with f3, observer of SPEC 5, D = 0) with the default
back-end, records every agent's problem, then replays the recorded problems with each
back-end and with the "obvious" baseline (a CasADi Opti + IPOPT problem rebuilt every
step) and prints median / p95 wall time per solve, the ratio to the baseline, the
agreement with the IPOPT reference and the constraint satisfaction.

A second part records the problems of the tethered-net f3 run (``configs/f3.yaml``) after
``--net-from`` seconds, where the safety set becomes provably infeasible for many steps
(SPEC 7), and replays them with ``ipm`` and ``clarabel``: median / p95 per solve, apart for
the steps that end optimal and those that do not, and the verdicts of the two compared.

A third part replays the first ``--certified`` seconds of the ``dlmpc-certified`` variant
(README) on the discrete f3 run with ``ipm`` and ``clarabel``.

Usage: ``python benchmarks/bench_solver.py [--steps 150] [--baseline 60] [--net-from 30]
[--net-to 45] [--certified 30]`` (``--net-to 0`` / ``--certified 0`` skip those parts)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from tsnr_cli.model.communication import Mailbox
from tsnr_cli.control.base import auxiliary_input
from tsnr_cli.control.dlmpc import DLMPCController, MPCSettings
from tsnr_cli.model.disturbances import Disturbance, component_tables
from tsnr_cli.model.dynamics import TRAJECTORY_1, discretise, reference_inputs, reference_states

W0, T, N, M = 7.2388e-5, 0.1, 6, 4
OFFSETS = np.array([[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6.0]])
X0_POS = np.array([[0, -6, 5], [0, -5, -5.5], [0, 6, -5], [0.5, 5, 5.0]])
ADJ = np.array([[0, 0, 0, 0, 0], [0, 0, 1, 0, 0], [0, 1, 0, 1, 0], [0, 0, 1, 0, 1], [1, 0, 0, 1, 0]])
K_GAIN = np.hstack([9.4 * np.eye(3), 10.4 * np.eye(3)])
U_MAX, FBAR = 0.02, 0.01 * np.sqrt(3)


def settings(solver):
    return MPCSettings(horizon=N, Q=5 * np.eye(6), R=np.eye(3), P=5 * np.eye(6), Q_e=np.eye(6), u_max=U_MAX,
                       r_min=10.0, r_max=15.0, embedding=True, contraction="worst_case", fbar=FBAR,
                       solver=solver)


def neighbours(i):
    return [j for j in range(1, M + 1) if ADJ[i, j]]


def controller(i, solver, a, b):
    nbs = neighbours(i)
    dij = np.zeros((len(nbs), 6))
    dij[:, :3] = OFFSETS[i - 1] - OFFSETS[np.array(nbs) - 1]
    return DLMPCController(a, b, K_GAIN, settings(solver), float(ADJ[i, 0]), np.ones(len(nbs)),
                           np.zeros(len(nbs)), dij)


def closed_loop(steps):
    """Run the paper scenario with the default back-end; return the recorded problems."""
    a, b = discretise(W0, T)
    times = np.arange(steps + N + 2) * T
    tau = reference_states(TRAJECTORY_1, OFFSETS, times)
    u_n = reference_inputs(a, b, tau)
    terms, comps = component_tables("f3", 1.0, 0.01)
    dist = Disturbance(M, terms, comps, 0.0, np.zeros((M, 3)), 0, FBAR)
    x = np.hstack([X0_POS, np.zeros((M, 3))])
    x_o = x.copy()
    psi = np.zeros((M, 6))
    a_psi, b_psi, c_psi, d_psi = 0.5 * np.eye(6), 0.1 * np.eye(6), -0.75 * np.eye(6), -a
    adj = ADJ[1:, 1:].astype(bool)
    mail = Mailbox(a, x, N, delay_steps=0, adjacency=adj)
    ctls = [controller(i, "ipm", a, b) for i in range(1, M + 1)]
    records = []
    for k in range(steps):
        x_e = x - x_o
        zeta = x_e @ d_psi.T + psi @ c_psi.T
        u = np.empty((M, 3))
        preds = []
        for i in range(M):
            u_hat = auxiliary_input(K_GAIN, tau[k, i], x_o[i], u_n[k, i], U_MAX)
            nb = np.array([mail.assumed(k, i, j - 1) for j in neighbours(i + 1)])
            inst = dict(x=x[i].copy(), u_hat=u_hat, zeta=zeta[i].copy(), tau_seq=tau[k:k + N + 1, i].copy(),
                        u_n_seq=u_n[k:k + N, i].copy(), neighbour_traj=nb)
            prev = None if ctls[i]._prev_u is None else ctls[i]._prev_u.copy()
            sol = ctls[i].compute(k, **inst)
            records.append((i + 1, k, inst, prev, sol))
            u[i] = sol.u
            preds.append(sol.x_pred)
        x_o = x_o @ a.T + u @ b.T - zeta
        psi = psi @ a_psi.T + x_e @ b_psi.T
        for i in range(M):
            mail.broadcast(k, i, preds[i])
        f = dist.held(k) + dist.continuous(k * T, x[:, 3:])
        x = x @ a.T + (u + f) @ b.T
    return records


def opti_rebuilt(i, inst, nrm, a, b):
    """The obvious baseline: a fresh CasADi Opti problem (condensed inputs) per solve."""
    import casadi as ca

    s = settings("ipopt")
    nbs = neighbours(i)
    op = ca.Opti()
    v = op.variable(3, N)
    t = op.variable()
    u = U_MAX * v
    xn = ca.DM(inst["x"])
    cost = 0
    for n in range(N):
        xn = ca.mtimes(a, xn) + ca.mtimes(b, u[:, n]) - (inst["zeta"] if n == 0 else 0)
        cost += ca.sumsqr(u[:, n])
        if ADJ[i, 0]:
            cost += 5 * ca.sumsqr(xn - inst["tau_seq"][n + 1])
        for jj, j in enumerate(nbs):
            dij = np.concatenate([OFFSETS[i - 1] - OFFSETS[j - 1], np.zeros(3)])
            cost += 5 * ca.sumsqr(xn - inst["neighbour_traj"][jj, n] - dij)
            rel = xn[:3] - inst["neighbour_traj"][jj, n, :3]
            op.subject_to(ca.dot(nrm[jj, n], rel) >= s.r_min)
            op.subject_to(ca.sumsqr(rel) <= s.r_max**2)
        op.subject_to(op.bounded(-1, v[:, n], 1))
    e = inst["tau_seq"][0] - inst["x"]
    eu = a @ e - ca.mtimes(b, u[:, 0] - inst["u_n_seq"][0])
    eh = a @ e - b @ (inst["u_hat"] - inst["u_n_seq"][0])
    c_s = 1.0 / np.linalg.norm(b, 2) ** 2
    w = c_s * ca.mtimes(b.T, eu - eh) / U_MAX
    fl = 0.5 * ca.sumsqr(eu) - 0.5 * float(eh @ eh)
    op.subject_to(c_s * fl / U_MAX**2 + FBAR / U_MAX * t <= 0)
    op.subject_to(t >= 0)
    op.subject_to(ca.sumsqr(w) <= t**2)
    op.minimize(cost)
    op.set_initial(t, 1.0)
    op.solver("ipopt", {"print_time": False, "ipopt.sb": "yes"}, {"print_level": 0})
    try:
        sol = op.solve()
        return np.asarray(sol.value(u))[:, 0]
    except RuntimeError:
        return None


def replay(records, solver, a, b):
    """Solve every recorded problem with ``solver``, warm start as in the recording."""
    ctls = {i: controller(i, solver, a, b) for i in range(1, M + 1)}
    out = []
    for i, k, inst, prev, _ in records:
        ctl = ctls[i]
        ctl._prev_u = prev
        out.append(ctl.compute(k, **inst))
    return out


class _Recorder:
    """Stands in for one controller of a scenario and keeps every problem it is given."""

    def __init__(self, ctl, k_from, out):
        self.ctl, self.k_from, self.out = ctl, k_from, out

    def compute(self, k, *args):
        prev = None if self.ctl._prev_u is None else self.ctl._prev_u.copy()
        sol = self.ctl.compute(k, *args)
        if k >= self.k_from:
            self.out.append((self.ctl, k, tuple(np.array(a, copy=True) for a in args), prev, sol))
        return sol


F3_CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "f3.yaml")
CERTIFIED = ["controller.variant=dlmpc-certified", "simulation.plant=discrete"]


def net_records(t_from, t_to, config=F3_CONFIG, sets=()):
    """Problems of the f3 tethered-net closed loop (or of ``config`` with ``sets``) between
    ``t_from`` and ``t_to`` seconds."""
    from tsnr_cli.config.loading import load_experiment
    from tsnr_cli.sim.loop import build_scenario, run_loop

    cfg = load_experiment(config, [f"simulation.duration_s={t_to}", *sets])
    sc = build_scenario(cfg)
    k_from = int(round(t_from / cfg.simulation.dt_s))
    out = []
    idx = {}
    for i, ctl in enumerate(sc.controllers):
        idx[id(ctl)] = i
        sc.controllers[i] = _Recorder(ctl, k_from, out)
    run_loop(sc, lambda rec, is_step: None)
    return config, t_to, [(idx[id(c)], k, args, prev, sol) for c, k, args, prev, sol in out]


def net_replay(config, t_to, records, solver, sets=()):
    """Replay recorded net problems with ``solver`` (fresh controllers, recorded warm starts)."""
    from tsnr_cli.config.loading import load_experiment
    from tsnr_cli.sim.loop import build_scenario

    cfg = load_experiment(config, [f"simulation.duration_s={t_to}", f"controller.solver={solver}", *sets])
    ctls = build_scenario(cfg).controllers
    out = []
    for i, k, args, prev, _ in records:
        ctls[i]._prev_u = prev
        out.append(ctls[i].compute(k, *args))
    return out


def net_part(t_from, t_to):
    t0 = time.perf_counter()
    config, t_end, records = net_records(t_from, t_to)
    paths = [r[4].path for r in records]
    print(f"\nnet f3 run, t in [{t_from:g}, {t_to:g}) s: {len(records)} problems in {time.perf_counter() - t0:.1f} s; "
          "paths: " + ", ".join(f"{p} {paths.count(p)}" for p in ("optimal", "relaxed", "auxiliary")))
    results = {}
    for solver in ("ipm", "clarabel"):
        net_replay(config, t_end, records[:8], solver)
        results[solver] = net_replay(config, t_end, records, solver)
    print(f"{'back-end':<12}{'steps':<14}{'count':>6}{'median ms':>11}{'p95 ms':>9}{'iters med':>10}")
    for solver, sols in results.items():
        for label, keep in (("optimal", lambda p: p == "optimal"), ("non-optimal", lambda p: p != "optimal")):
            sel = [s for s in sols if keep(s.path)]
            if not sel:
                continue
            med, p95 = stats([s.wall_time_s for s in sel])
            it = np.median([s.iterations for s in sel])
            print(f"{solver:<12}{label:<14}{len(sel):>6}{med:>11.3f}{p95:>9.3f}{it:>10.0f}")
    ipm, cla = results["ipm"], results["clarabel"]
    differ = sum(a.path != c.path for a, c in zip(ipm, cla))
    fallback = sum(">clarabel" in s.status for s in ipm)
    failed = sum(("numerical-failure" in s.status or "iteration-limit" in s.status) for s in ipm)
    print(f"ipm vs clarabel: {differ} of {len(ipm)} steps with a different path; ipm steps with a "
          f"numerical failure or iteration limit: {failed}, of them handed to the clarabel fallback: {fallback}")


def certified_part(t_to):
    """dlmpc-certified (README) on the discrete f3 run: solve time and ipm / clarabel agreement."""
    t0 = time.perf_counter()
    config, t_end, records = net_records(0.0, t_to, sets=CERTIFIED)
    print(f"\ndlmpc-certified, discrete f3, t in [0, {t_to:g}) s: {len(records)} problems in "
          f"{time.perf_counter() - t0:.1f} s")
    results = {}
    for solver in ("ipm", "clarabel"):
        net_replay(config, t_end, records[:8], solver, CERTIFIED)
        results[solver] = net_replay(config, t_end, records, solver, CERTIFIED)
    both = [(s, c) for s, c in zip(results["ipm"], results["clarabel"]) if s.path == c.path == "optimal"]
    du = max((np.abs(s.u - c.u).max() for s, c in both), default=np.nan)
    for solver, sols in results.items():
        med, p95 = stats([s.wall_time_s for s in sols])
        counts = "/".join(str(sum(s.path == p for s in sols)) for p in ("optimal", "relaxed", "auxiliary"))
        viol = max((s.violation for s in sols if s.path == "optimal"), default=0.0)
        print(f"{solver:<12}median {med:.3f} ms  p95 {p95:.3f} ms  paths (opt/rel/aux) {counts}  max viol {viol:.1e}")
    print(f"ipm vs clarabel, both optimal on {len(both)} problems: max |du| {du:.2e} m/s^2")


def stats(times_s):
    t = np.asarray(times_s) * 1e3
    return np.median(t), np.percentile(t, 95)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150, help="closed-loop steps (0.1 s each)")
    ap.add_argument("--baseline", type=int, default=60, help="problems solved by the Opti-rebuild baseline")
    ap.add_argument("--net-from", type=float, default=30.0, help="start of the recorded f3 net window [s]")
    ap.add_argument("--net-to", type=float, default=45.0, help="end of the f3 net window [s] (0: skip)")
    ap.add_argument("--certified", type=float, default=30.0,
                    help="seconds of the dlmpc-certified discrete f3 run to replay (0: skip)")
    args = ap.parse_args()
    a, b = discretise(W0, T)
    t0 = time.perf_counter()
    records = closed_loop(args.steps)
    paths = [r[4].path for r in records]
    print(f"closed loop: {args.steps} steps x {M} agents = {len(records)} problems in "
          f"{time.perf_counter() - t0:.1f} s; paths: "
          + ", ".join(f"{p} {paths.count(p)}" for p in ("optimal", "relaxed", "auxiliary")))
    results = {}
    for solver in ("ipm", "clarabel", "ipopt"):
        # a first pass compiles / loads everything; the timed pass follows
        replay(records[:8], solver, a, b)
        results[solver] = replay(records, solver, a, b)
    ref = results["ipopt"]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(records), size=min(args.baseline, len(records)), replace=False)
    base_t, base_du = [], []
    for idx in pick:
        i, k, inst, prev, _ = records[idx]
        ctl = controller(i, "ipm", a, b)
        ctl._prev_u = prev
        ctl.compute(k, **inst)
        nrm = ctl.last_problem.nrm
        t1 = time.perf_counter()
        u0 = opti_rebuilt(i, inst, nrm, a, b)
        base_t.append(time.perf_counter() - t1)
        if u0 is not None and ref[idx].path == "optimal":
            base_du.append(np.abs(u0 - ref[idx].u).max())
    b_med, b_p95 = stats(base_t)
    print(f"\n{'back-end':<22}{'median ms':>10}{'p95 ms':>9}{'x faster':>10}{'max|du|':>11}"
          f"{'obj rel':>10}{'max viol':>10}  paths (opt/rel/aux)")
    print(f"{'opti-rebuilt (base)':<22}{b_med:>10.3f}{b_p95:>9.3f}{1.0:>10.1f}"
          f"{(max(base_du) if base_du else np.nan):>11.2e}{'':>10}{'':>10}  {len(pick)} problems")
    for solver, sols in results.items():
        med, p95 = stats([s.wall_time_s for s in sols])
        both = [(s, r) for s, r in zip(sols, ref) if s.path == r.path == "optimal"]
        du = max((np.abs(s.u - r.u).max() for s, r in both), default=np.nan)
        dj = max((abs(s.objective - r.objective) / (1 + abs(r.objective)) for s, r in both), default=np.nan)
        viol = max((s.violation for s in sols if s.path == "optimal"), default=0.0)
        counts = "/".join(str(sum(s.path == p for s in sols)) for p in ("optimal", "relaxed", "auxiliary"))
        print(f"{solver:<22}{med:>10.3f}{p95:>9.3f}{b_med / med:>10.1f}{du:>11.2e}{dj:>10.1e}{viol:>10.1e}  {counts}")
        # never worse than the reference when both are optimal and verified
        worse = sum(s.objective > r.objective + 1e-7 * (1 + abs(r.objective)) for s, r in both)
        if worse:
            print(f"  {solver}: {worse} problems with a higher objective than the reference")
    if args.net_to > args.net_from:
        net_part(args.net_from, args.net_to)
    if args.certified > 0:
        certified_part(args.certified)


if __name__ == "__main__":
    main()
