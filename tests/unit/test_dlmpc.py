"""Per-agent DLMPC problem (SPEC 7, 8): optimality against an independent formulation,
constraint satisfaction, infeasibility handling and the controller variants."""

import casadi as ca
import numpy as np
import pytest

from tsnr_cli.control import dlmpc_kernels as kern
from tsnr_cli.control.base import auxiliary_input
from tsnr_cli.control.dlmpc import DLMPCController, MPCSettings
from tsnr_cli.control.dlmpc_problem import Attempt
from tsnr_cli.model.dynamics import TRAJECTORY_1, discretise, reference_inputs, reference_states

# paper set-up, SPEC 2
W0, T, N = 7.2388e-5, 0.1, 6
A, B = discretise(W0, T)
K_GAIN = np.hstack([9.4 * np.eye(3), 10.4 * np.eye(3)])
OFFSETS = np.array([[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6.0]])
ADJ = np.array([[0, 0, 0, 0, 0], [0, 0, 1, 0, 0], [0, 1, 0, 1, 0], [0, 0, 1, 0, 1], [1, 0, 0, 1, 0]])
U_MAX, FBAR = 0.02, 0.01 * np.sqrt(3)


def settings(**kw):
    base = dict(horizon=N, Q=5 * np.eye(6), R=np.eye(3), P=5 * np.eye(6), Q_e=np.eye(6), u_max=U_MAX,
                r_min=10.0, r_max=15.0, embedding=True, contraction="worst_case", fbar=FBAR)
    base.update(kw)
    return MPCSettings(**base)


def paper_controller(i, **kw):
    nbs = [j for j in range(1, 5) if ADJ[i, j]]
    dij = np.zeros((len(nbs), 6))
    dij[:, :3] = OFFSETS[i - 1] - OFFSETS[np.array(nbs) - 1]
    st = settings(**kw)
    ctl = DLMPCController(A, B, K_GAIN, st, float(ADJ[i, 0]), np.ones(len(nbs)), np.zeros(len(nbs)), dij)
    return ctl, nbs


def instance(rng, i, nbs, n_h=N, pos_sd=0.2, vel_sd=0.02):
    """A state near the formation, neighbours near theirs coasting, uhat from the auxiliary law."""
    k = int(rng.integers(0, 900))
    tau = reference_states(TRAJECTORY_1, OFFSETS, (k + np.arange(n_h + 2)) * T)
    un = reference_inputs(A, B, tau)
    x = tau[0, i - 1] + np.concatenate([rng.normal(0, pos_sd, 3), rng.normal(0, vel_sd, 3)])
    x_o = x + rng.normal(0, 1e-3, 6)
    zeta = -B @ rng.uniform(-0.01, 0.01, 3)
    u_hat = auxiliary_input(K_GAIN, tau[0, i - 1], x_o, un[0, i - 1], U_MAX)
    nb = np.empty((len(nbs), n_h, 6))
    for a, j in enumerate(nbs):
        xj = tau[0, j - 1] + np.concatenate([rng.normal(0, pos_sd, 3), rng.normal(0, vel_sd, 3)])
        for n in range(n_h):
            xj = A @ xj
            nb[a, n] = xj
    return dict(x=x, u_hat=u_hat, zeta=zeta, tau_seq=tau[: n_h + 1, i - 1], u_n_seq=un[:n_h, i - 1],
                neighbour_traj=nb)


def f_l(ctl, inst, u0):
    """SPEC 7 contraction value, written out again."""
    e = inst["tau_seq"][0] - inst["x"]
    un = inst["u_n_seq"][0]
    eu = A @ e - B @ (u0 - un)
    eh = A @ e - B @ (inst["u_hat"] - un)
    qe = ctl.settings.Q_e
    return 0.5 * eu @ qe @ eu - 0.5 * eh @ qe @ eh + ctl.problem.fbar_eff * np.linalg.norm(B.T @ qe @ (eu - eh))


def constraint_violation(ctl, inst, u_seq, x_pred):
    """Largest violation of box, true distance band and contraction (scaled), from scratch."""
    s = ctl.settings
    x = inst["x"]
    xn = A @ x + B @ u_seq[0] - (inst["zeta"] if s.embedding else 0.0)
    worst = [np.abs(u_seq).max() - s.u_max]
    for n in range(ctl.problem.n_h):
        if n:
            xn = A @ xn + B @ u_seq[n]
        assert np.allclose(xn, x_pred[n], atol=1e-12)
        for j in range(ctl.problem.n_nb):
            dist = np.linalg.norm(xn[:3] - inst["neighbour_traj"][j, n, :3])
            worst += [ctl.problem.r_lo[j] - dist, dist - ctl.problem.r_hi[j]]
    if ctl.problem.contraction_on:
        worst.append(ctl.problem.c_s * f_l(ctl, inst, u_seq[0]) / s.u_max**2 * 1e-3)
    return max(worst)


class Independent:
    """The same problem with states as decision variables (CasADi Opti + IPOPT).

    Uses the controller's tangent half-space normals; inputs are scaled by u_max and the
    contraction norm goes through an epigraph variable. Solved with u~(0) free and, when
    that fails or ends at uhat, with u~(0) = uhat (a second problem without the
    contraction, which uhat meets by construction); the cheaper verified answer is kept.
    """

    def __init__(self, ctl):
        self.ctl = ctl
        self.free = self._build(ctl, fixed=False)
        self.fixed = self._build(ctl, fixed=True)

    @staticmethod
    def _build(ctl, fixed):
        s = ctl.settings
        n_h, n_nb = ctl.problem.n_h, ctl.problem.n_nb
        op = ca.Opti()
        d = {"op": op, "X": op.variable(6, n_h + 1), "V": op.variable(3, n_h), "t": op.variable(),
             "x": op.parameter(6), "uh": op.parameter(3), "z": op.parameter(6),
             "tau": op.parameter(6, n_h + 1), "un": op.parameter(3),
             "nb": [op.parameter(6, n_h) for _ in range(n_nb)],
             "nrm": [op.parameter(3, n_h) for _ in range(n_nb)]}
        X, U = d["X"], s.u_max * d["V"]
        op.subject_to(X[:, 0] == d["x"])
        cost = 0
        for n in range(n_h):
            nxt = ca.mtimes(A, X[:, n]) + ca.mtimes(B, U[:, n])
            if n == 0 and s.embedding:
                nxt = nxt - d["z"]
            op.subject_to(X[:, n + 1] == nxt)
            op.subject_to(op.bounded(-1.0, d["V"][:, n], 1.0))
            cost += ca.mtimes([U[:, n].T, s.R, U[:, n]])
            if ctl.problem.a_i0:
                dx = X[:, n + 1] - d["tau"][:, n + 1]
                cost += ctl.problem.a_i0 * ca.mtimes([dx.T, s.Q, dx])
            for j in range(n_nb):
                dx = X[:, n + 1] - d["nb"][j][:, n] - ctl.problem.d_nb[j]
                cost += ctl.problem.a_nb[j] * ca.mtimes([dx.T, s.P, dx])
                rel = X[:3, n + 1] - d["nb"][j][:3, n]
                op.subject_to(ca.dot(d["nrm"][j][:, n], rel) >= ctl.problem.r_lo[j])
                op.subject_to(ca.dot(rel, rel) <= ctl.problem.r_hi[j] ** 2)
        if fixed:
            op.subject_to(U[:, 0] == d["uh"])
        elif ctl.problem.contraction_on:
            e = d["tau"][:, 0] - d["x"]
            eu = ca.mtimes(A, e) - ca.mtimes(B, U[:, 0] - d["un"])
            eh = ca.mtimes(A, e) - ca.mtimes(B, d["uh"] - d["un"])
            w = ca.mtimes([B.T, s.Q_e, eu - eh]) * ctl.problem.c_s / s.u_max
            fl = 0.5 * ca.mtimes([eu.T, s.Q_e, eu]) - 0.5 * ca.mtimes([eh.T, s.Q_e, eh])
            op.subject_to(ctl.problem.c_s * fl / s.u_max**2 + ctl.problem.fbar_eff / s.u_max * d["t"] <= 0)
            op.subject_to(d["t"] >= 0)
            op.subject_to(ca.dot(w, w) - d["t"] ** 2 <= 0)
        op.minimize(cost)
        op.solver("ipopt", {"print_time": False, "ipopt.sb": "yes"},
                  {"print_level": 0, "tol": 1e-11, "constr_viol_tol": 1e-10, "max_iter": 150})
        return d

    def _solve(self, d, inst, nrm):
        op, ctl = d["op"], self.ctl
        op.set_value(d["x"], inst["x"])
        op.set_value(d["uh"], inst["u_hat"])
        op.set_value(d["z"], inst["zeta"])
        op.set_value(d["tau"], inst["tau_seq"].T)
        op.set_value(d["un"], inst["u_n_seq"][0])
        for j in range(ctl.problem.n_nb):
            op.set_value(d["nb"][j], inst["neighbour_traj"][j].T)
            op.set_value(d["nrm"][j], nrm[j].T)
        op.set_initial(d["V"], np.zeros((3, ctl.problem.n_h)))
        op.set_initial(d["t"], 1.0)
        try:
            sol = op.solve()
        except RuntimeError:
            return None
        u = ctl.problem.u_max * np.atleast_2d(sol.value(d["V"])).reshape(3, ctl.problem.n_h).T
        xp = np.atleast_2d(sol.value(d["X"])).reshape(6, ctl.problem.n_h + 1).T[1:]
        if constraint_violation(ctl, inst, u, xp) > 1e-7:
            return None
        return float(sol.value(op.f)), u

    def solve(self, inst, nrm):
        best = self._solve(self.free, inst, nrm)
        if best is None or np.abs(best[1][0] - inst["u_hat"]).max() <= 1e-6 * U_MAX:
            fixed = self._solve(self.fixed, inst, nrm)
            if fixed is not None and (best is None or fixed[0] < best[0]):
                best = fixed
        return best


@pytest.fixture(scope="module")
def paper_agents():
    return {i: paper_controller(i) for i in (1, 2, 4)}


def test_default_backend_matches_independent_formulation(paper_agents):
    """Random feasible instances: same optimum as states-as-variables IPOPT, all constraints met."""
    rng = np.random.default_rng(20260512)
    compared = 0
    worst_u, worst_j = 0.0, 0.0
    for i, (ctl, nbs) in paper_agents.items():
        ref = Independent(ctl)
        for _ in range(68):
            inst = instance(rng, i, nbs)
            ctl.reset()
            sol = ctl.compute(0, **inst)
            assert sol.path == "optimal", sol.status
            assert constraint_violation(ctl, inst, np.vstack([sol.u, _plan(ctl, inst, sol)[1:]]), sol.x_pred) <= 1e-7
            best = ref.solve(inst, ctl.last_problem.nrm)
            if best is None:
                continue
            compared += 1
            j_ref, u_ref = best
            # the fast answer is never worse than a verified feasible reference point
            assert sol.objective <= j_ref + 1e-7 * (1 + abs(j_ref))
            worst_j = max(worst_j, abs(sol.objective - j_ref) / (1 + abs(j_ref)))
            worst_u = max(worst_u, np.abs(sol.u - u_ref[0]).max())
    assert compared >= 200, compared
    assert worst_j <= 1e-6, worst_j
    assert worst_u <= 1e-5 * U_MAX * 100, worst_u


def _plan(ctl, inst, sol):
    """Recover the input sequence from the broadcast prediction (B has full column rank)."""
    s = ctl.settings
    xs = np.vstack([inst["x"], sol.x_pred])
    u = np.empty((ctl.problem.n_h, 3))
    for n in range(ctl.problem.n_h):
        rhs = xs[n + 1] - A @ xs[n] + (inst["zeta"] if (n == 0 and s.embedding) else 0.0)
        u[n] = np.linalg.lstsq(B, rhs, rcond=None)[0]
    return u


def test_fields_filled_and_f_l_of_uhat_is_zero(paper_agents):
    ctl, nbs = paper_agents[2]
    rng = np.random.default_rng(1)
    inst = instance(rng, 2, nbs)
    ctl.reset()
    sol = ctl.compute(0, **inst)
    assert sol.path == "optimal" and sol.status and sol.iterations > 0
    assert 0.0 < sol.solve_time_s <= sol.wall_time_s
    assert sol.active_min.shape == (2,) and sol.active_max.shape == (2,)
    assert sol.x_pred.shape == (N, 6) and np.isfinite(sol.objective)
    assert sol.f_l <= 1e-12 and sol.f_l == pytest.approx(f_l(ctl, inst, sol.u), abs=1e-15)
    # f_l(uhat) = 0 by construction, evaluated by the controller's own checker
    plan = Attempt(-1, np.tile(inst["u_hat"], (N, 1)), True, "", 0, 0.0)
    assert abs(ctl.problem.check(plan, ctl.last_problem).metrics[1]) <= 1e-18


def test_corner_case_u0_equals_uhat():
    """uhat saturated in a box corner with the contraction leaving nothing else: u~(0) = uhat."""
    ctl, nbs = paper_controller(4)
    ref, _ = paper_controller(4, solver="ipopt")
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(40):
        inst = instance(rng, 4, nbs, pos_sd=0.5)
        if not np.all(np.abs(inst["u_hat"]) == U_MAX):
            continue
        ctl.reset()
        sol = ctl.compute(0, **inst)
        if not ctl.last_problem.forced:
            continue
        hits += 1
        assert sol.path == "optimal"
        np.testing.assert_array_equal(sol.u, inst["u_hat"])
        ref.reset()
        r = ref.compute(0, **inst)
        assert r.path == "optimal"
        assert sol.objective == pytest.approx(r.objective, rel=1e-7)
    assert hits >= 3


def closing_instance(gap, speed, toward_neighbour_ref):
    """Agent 1 closing on its neighbour (agent 2) along z at ``R_min + gap`` [m]."""
    rng = np.random.default_rng(0)
    inst = instance(rng, 1, [2])
    nbp = inst["neighbour_traj"][0, 0, :3].copy()
    x = inst["x"].copy()
    x[:3] = nbp + np.array([0.0, 0.0, 10.0 + gap])
    x[3:] = np.array([0.0, 0.0, -speed])
    nb = np.empty((1, N, 6))
    for n in range(N):
        nb[0, n, :3], nb[0, n, 3:] = nbp, 0.0
    inst.update(x=x, neighbour_traj=nb, zeta=np.zeros(6))
    tau = inst["tau_seq"].copy()
    tau[:, :3] = x[:3] + (np.array([0, 0, -5.0]) if toward_neighbour_ref else 0.0)
    tau[:, 3:] = 0.0
    inst.update(tau_seq=tau, u_n_seq=np.zeros((N, 3)))
    inst["u_hat"] = auxiliary_input(K_GAIN, tau[0], x, np.zeros(3), U_MAX)
    return inst


@pytest.mark.parametrize("solver", ["ipm", "ipopt"])
def test_infeasible_instances_fall_back_without_exception(solver):
    ctl, _ = paper_controller(1, solver=solver)
    # braking can keep R_min but the contraction wants to accelerate inwards: relaxed
    inst = closing_instance(gap=0.004, speed=0.01, toward_neighbour_ref=True)
    ctl.reset()
    sol = ctl.compute(0, **inst)
    assert sol.path == "relaxed", sol.status
    dist = np.linalg.norm(sol.x_pred[:, :3] - inst["neighbour_traj"][0, :, :3], axis=1)
    assert dist.min() >= 10.0 - 1e-7 and sol.f_l > 0.0
    assert sol.active_min[0]
    # already inside R_min: nothing is safe, the auxiliary candidate is applied
    inst = closing_instance(gap=-0.5, speed=0.01, toward_neighbour_ref=True)
    ctl.reset()
    sol = ctl.compute(0, **inst)
    assert sol.path == "auxiliary", sol.status
    np.testing.assert_array_equal(sol.u, inst["u_hat"])
    assert sol.violation >= 0.49
    # with on_infeasible = auxiliary the first case goes straight to the candidate
    ctl, _ = paper_controller(1, solver=solver, on_infeasible="auxiliary")
    inst = closing_instance(gap=0.004, speed=0.01, toward_neighbour_ref=True)
    assert ctl.compute(0, **inst).path == "auxiliary"


def test_variants_change_the_problem_as_specified():
    rng = np.random.default_rng(3)
    variants = {c: paper_controller(2, contraction=c)[0] for c in ("worst_case", "nominal", "off")}
    no_emb = paper_controller(2, embedding=False)[0]
    strict = 0
    violated_off = 0
    for _ in range(40):
        inst = instance(rng, 2, [1, 3])
        sols = {}
        for name, ctl in variants.items():
            ctl.reset()
            sols[name] = ctl.compute(0, **inst)
            assert sols[name].path == "optimal"
        wc, nom, off = sols["worst_case"], sols["nominal"], sols["off"]
        # nested feasible sets: worst-case within nominal within no contraction
        assert off.objective <= nom.objective + 1e-9 and nom.objective <= wc.objective + 1e-9
        assert np.isnan(off.f_l)
        # nominal drops the fbar term only
        ctl_n = variants["nominal"]
        assert ctl_n.problem.fbar_eff == 0.0 and f_l(ctl_n, inst, nom.u) <= 1e-12
        strict += wc.objective > off.objective + 1e-6
        violated_off += f_l(variants["worst_case"], inst, off.u) > 1e-12
        # observer embedding: x~(1|k) = A x + B u - zeta, without it A x + B u
        np.testing.assert_allclose(wc.x_pred[0] - A @ inst["x"] - B @ wc.u, -inst["zeta"], atol=1e-14)
        no_emb.reset()
        ne = no_emb.compute(0, **inst)
        np.testing.assert_allclose(ne.x_pred[0] - A @ inst["x"] - B @ ne.u, 0.0, atol=1e-14)
    assert strict >= 5 and violated_off >= 5


@pytest.mark.parametrize("n_nb,n_h", [(0, 6), (1, 1), (2, 3), (5, 6), (3, 10)])
def test_any_neighbour_count_and_horizon_agree_with_clarabel(n_nb, n_h):
    rng = np.random.default_rng(n_nb * 100 + n_h)
    dij = np.zeros((n_nb, 6))
    nbs_pos = []
    for j in range(n_nb):
        ang = 2 * np.pi * j / max(n_nb, 1)
        dij[j, 1:3] = -12.0 * np.array([np.cos(ang), np.sin(ang)])
        nbs_pos.append(-dij[j, :3])
    kw = dict(horizon=n_h)
    ctls = {}
    for solver in ("ipm", "clarabel"):
        st = settings(solver=solver, **kw)
        ctls[solver] = DLMPCController(A, B, K_GAIN, st, 1.0 if n_nb != 5 else 0.0, np.ones(n_nb),
                                       np.zeros(n_nb), dij)
    for _ in range(5):
        inst = instance(rng, 1, [], n_h=n_h)
        nb = np.empty((n_nb, n_h, 6))
        for j in range(n_nb):
            xj = inst["x"] + np.concatenate([nbs_pos[j] + rng.normal(0, 0.3, 3), rng.normal(0, 0.01, 3)])
            for n in range(n_h):
                xj = A @ xj
                nb[j, n] = xj
        inst["neighbour_traj"] = nb
        out = {}
        for solver, ctl in ctls.items():
            ctl.reset()
            out[solver] = ctl.compute(0, **inst)
        a, c = out["ipm"], out["clarabel"]
        assert a.path == c.path
        if a.path == "optimal":
            assert a.objective == pytest.approx(c.objective, rel=1e-6, abs=1e-9)
            np.testing.assert_allclose(a.u, c.u, atol=1e-6 * U_MAX * 100)
            assert a.violation <= 1e-7


def test_warm_start_is_previous_plan_shifted(paper_agents):
    ctl, nbs = paper_agents[1]
    rng = np.random.default_rng(9)
    inst = instance(rng, 1, nbs)
    ctl.reset()
    ctl.compute(0, **inst)
    prev = ctl._prev_u.copy()
    ctl.compute(1, **inst)
    ws = ctl.last_problem.u_ws
    np.testing.assert_array_equal(ws[:-1], prev[1:])
    np.testing.assert_array_equal(ws[-1], prev[-1])


def test_backend_registry_matches_the_schema():
    """controller.solver lists exactly the registered back-ends, plus auto."""
    from typing import get_args

    from tsnr_cli.config.schema import ControllerConfig
    from tsnr_cli.control.dlmpc_backends import BACKENDS

    names = set(get_args(ControllerConfig.model_fields["solver"].annotation))
    assert names == set(BACKENDS) | {"auto"}


def test_packed_constants_are_unpacked_by_name():
    """Each named index of dlmpc_kernels is its entry's position in the declaration, so a
    reordered PACK_FIELDS (or scalars, or ints) fails here instead of mis-unpacking."""
    for prefix, names in (("BLK_", [f for f, _ in kern.PACK_FIELDS]), ("SC_", kern.PACK_SCALARS),
                          ("IN_", kern.PACK_INTS)):
        declared = {k: v for k, v in vars(kern).items() if k.startswith(prefix)}
        assert declared == {prefix + name.upper(): i for i, name in enumerate(names)}
    ctl, _ = paper_controller(2)
    pb, cpack, ipack = ctl.problem, ctl.backend.cpack, ctl.backend.ipack
    assert ipack[kern.IN_N_H] == pb.n_h and ipack[kern.IN_N_NB] == pb.n_nb

    def block(idx):
        return cpack[ipack[len(kern.PACK_INTS) + idx]:ipack[len(kern.PACK_INTS) + idx + 1]]

    np.testing.assert_array_equal(block(kern.BLK_GAM), pb.gam.reshape(-1))
    np.testing.assert_array_equal(block(kern.BLK_BPINV), pb.bpinv.reshape(-1))
    sc = block(kern.BLK_SCALARS)
    assert (sc[kern.SC_U_MAX], sc[kern.SC_HS], sc[kern.SC_FBAR_EFF]) == (pb.u_max, pb.hs, pb.fbar_eff)


@pytest.mark.parametrize("c_on,forced,relax", [(c, f, r) for c in (0, 1) for f in (0, 1) for r in (0, 1)])
def test_step_sequence_tries_every_mode_once(c_on, forced, relax):
    """SPEC 7: without the contraction only the hard problem; the relaxed one only when it
    may be relaxed; fixed-u0 whenever the contraction is on; no mode twice."""
    modes = np.empty(kern.MAX_MODES, np.int64)
    kern.first_modes(bool(c_on), bool(forced), bool(relax), modes)
    tried = [int(m) for m in modes if m >= 0]
    assert len(set(tried)) == len(tried) and all(m < 0 for m in modes[len(tried):])
    if not c_on:
        assert tried == [kern.MODE_HARD]
    else:
        assert (kern.MODE_RELAX in tried) == bool(relax) and kern.MODE_FIXED in tried
        assert tried[0] == (kern.MODE_FIXED if forced else kern.MODE_RELAX if relax else kern.MODE_HARD)
    # a feasible answer ends the step; an unsafe relaxed one too; a safe relaxed one is kept
    for mode in tried:
        assert kern.decide(mode, True, True) == kern.ACCEPT
    assert kern.decide(kern.MODE_RELAX, False, False) == kern.STOP
    assert kern.decide(kern.MODE_RELAX, True, False) == kern.KEEP_RELAXED
    assert kern.decide(kern.MODE_HARD, True, False) == kern.NEXT


def test_solver_names_are_resolved_in_the_back_end_registry_alone():
    """auto is the default back-end, and what a back-end can solve is its own property: the
    config check asks the registry instead of testing a solver's name."""
    from pathlib import Path

    from tsnr_cli import load_config
    from tsnr_cli.control.dlmpc_backends import BACKENDS, DEFAULT_SOLVER, backend_class
    from tsnr_cli.errors import ConfigError

    assert backend_class("auto") is BACKENDS[DEFAULT_SOLVER] and backend_class("clarabel") is BACKENDS["clarabel"]
    assert [n for n, cls in BACKENDS.items() if cls.paper_problem_only] == ["ipopt"]
    with pytest.raises(ConfigError, match="ipopt is the reference of the paper's problem only"):
        load_config(Path(__file__).parents[2] / "configs" / "base.yaml",
                    {"controller.variant": "dlmpc-certified", "controller.solver": "ipopt"})
