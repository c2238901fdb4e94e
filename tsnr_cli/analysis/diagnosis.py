"""Where and why a stored run left the optimal path (for claims that do not reproduce).

Everything here is computed from a stored result: the first step at which an agent did
not apply an optimal plan, which constraints were active around it, and whether the box
and distance constraints alone (no contraction) admit any input at that step, decided by
an exact-constraint IPOPT problem re-built from the stored states, observer corrections
and broadcast predictions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from tsnr_cli.analysis.metrics import at_input_bound, violation_mask
from tsnr_cli.io.results import Result


@dataclass
class Diagnosis:
    first_fallback_step: int | None
    first_fallback_time_s: float | None
    agent: int | None  # 1-based
    status: str
    path_counts: dict
    fallback_fraction: float
    active_min_fraction: float  # share of (step, agent) with a minimum-distance constraint active
    active_max_fraction: float
    box_saturated_fraction: float  # share of applied inputs with some axis at the bound
    safety_only_feasible: bool | None  # box + exact distance constraints admit an input at the first fallback
    safety_only_note: str
    first_violation_time_s: float | None
    u_max_mps2: float | None = None  # the input bound the saturated share is counted against

    def to_dict(self) -> dict:
        return asdict(self)

    def headline(self) -> str:
        """What the run's solver record says, in one paragraph: where it left the optimal path,
        or that it never did, and which bounds were binding. Facts of the stored run only: what
        would make the claim hold is the audit's to say, not this."""
        if self.status.startswith("auxiliary law"):
            return "The auxiliary law: no optimisation to diagnose."
        parts = []
        if self.first_fallback_step is None:
            parts.append("Every step of every spacecraft was solved to optimality (no fallback)")
        else:
            parts.append(f"Spacecraft S{self.agent} first left the optimal path at step {self.first_fallback_step} "
                         f"(t = {self.first_fallback_time_s:.1f} s, {self.status}); {self.fallback_fraction:.1%} of "
                         f"agent-steps took a fallback")
        active = max(self.active_min_fraction, self.active_max_fraction)
        parts.append("no distance constraint was active" if active == 0 else
                     f"a distance constraint was active on {active:.1%} of agent-steps")
        parts.append("no distance left [R_min, R_max]" if self.first_violation_time_s is None else
                     f"a distance first left [R_min, R_max] at t = {self.first_violation_time_s:.1f} s")
        bound = f" u_max = {self.u_max_mps2:g} m/s^2" if self.u_max_mps2 is not None else ""
        saturated = f"the inputs had an axis at their bound{bound} on {self.box_saturated_fraction:.1%} of agent-steps"
        if self.box_saturated_fraction >= 0.5:
            saturated += ": on most steps the optimal input is pinned at the bound"
        return "; ".join(parts[:-1]) + ", and " + parts[-1] + "; " + saturated + "."


def _assumed(res: Result, k: int, i: int, a: np.ndarray) -> np.ndarray:
    """Assumed trajectories of agent i's neighbours at step k, replayed from the broadcasts."""
    from tsnr_cli.model.communication import Mailbox

    cfg = res.config
    pred = res["prediction"]
    adj = np.asarray(res["adjacency"], dtype=bool)[1:, 1:]
    com = cfg.communication
    if com.drop_probability:
        raise ValueError("replay of dropped messages is not supported")
    box = Mailbox(a, res["state"][0], pred.shape[2], com.delay_steps, 0.0, 0, adj)
    for s in range(k):
        for j in range(pred.shape[1]):
            box.broadcast(s, j, pred[s, j])
    nb = [j for j in range(adj.shape[0]) if adj[i, j]]
    return np.stack([box.assumed(k, i, j) for j in nb]) if nb else np.zeros((0, pred.shape[2], 6))


def safety_only_feasible(res: Result, k: int, i: int) -> tuple[bool, str]:
    """Do the input box and the exact distance band admit any plan for agent i at step k?

    Solved with IPOPT from two starts (the auxiliary plan and zero input), minimising
    ``||u - uhat||^2``; a local solver, so "no" means neither start found a feasible plan.
    """
    import casadi as ca

    cfg = res.config
    a, b = np.asarray(res["model/A"]), np.asarray(res["model/B"])
    n_h = res["prediction"].shape[2]
    u_max = cfg.controller.u_max_mps2
    r_min, r_max = cfg.safety.r_min_m, cfg.safety.r_max_m
    embedding = bool(res.attrs["embedding"])
    x = res["state"][k, i]
    zeta = res["observer/zeta"][k, i]
    u_hat = res["input_aux"][k, i]
    nbr = _assumed(res, k, i, a)
    if nbr.shape[0] == 0:
        return True, "agent has no neighbours"
    u = ca.SX.sym("u", 3 * n_h)
    xs, g = ca.DM(x), []
    for n in range(n_h):
        xs = ca.mtimes(ca.DM(a), xs) + ca.mtimes(ca.DM(b), u[3 * n:3 * n + 3])
        if n == 0 and embedding:
            xs = xs - ca.DM(zeta)
        for j in range(nbr.shape[0]):
            d = xs[:3] - ca.DM(nbr[j, n, :3])
            g.append(ca.dot(d, d))
    nlp = {"x": u, "f": ca.sumsqr(u - ca.repmat(ca.DM(u_hat), n_h, 1)), "g": ca.vertcat(*g)}
    solver = ca.nlpsol("safety", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10,
                                                 "ipopt.max_iter": 500, "ipopt.sb": "yes"})
    starts = [np.tile(u_hat, n_h), np.zeros(3 * n_h)]
    for x0 in starts:
        sol = solver(x0=x0, lbx=-u_max, ubx=u_max, lbg=r_min**2, ubg=r_max**2)
        gv = np.sqrt(np.asarray(sol["g"]).ravel())
        uv = np.asarray(sol["x"]).ravel()
        if np.all(gv >= r_min - 1e-6) and np.all(gv <= r_max + 1e-6) and np.all(np.abs(uv) <= u_max + 1e-9):
            return True, f"IPOPT found a plan in the box with distances in [{gv.min():.3f}, {gv.max():.3f}] m"
    return False, (f"IPOPT found no plan in the box keeping every predicted distance in [{r_min:g}, {r_max:g}] m "
                   f"(closest it got: [{gv.min():.3f}, {gv.max():.3f}] m; local solver, two starts)")


def diagnose(res: Result, check_safety: bool = True) -> Diagnosis:
    """The first departure from the optimal path and what constrained it."""
    path = np.asarray(res["solver/path"]) if "solver/path" in res else None
    sat = float(np.mean(at_input_bound(res).any(axis=-1)))
    viol = np.nonzero(violation_mask(res).any(axis=1))[0]
    first_viol = float(res["time"][viol[0]]) if viol.size else None
    u_max = res.config.controller.u_max_mps2
    if path is None or res.is_auxiliary:
        return Diagnosis(None, None, None, "auxiliary law: no optimisation", {}, 1.0, 0.0, 0.0, sat, None, "", first_viol,
                         u_max)
    counts = {p: int(np.count_nonzero(path == p)) for p in ("optimal", "relaxed", "auxiliary")}
    bad = np.argwhere(path != "optimal")
    am = float(np.mean(np.asarray(res["solver/active_min"]).any(axis=-1)))
    ax = float(np.mean(np.asarray(res["solver/active_max"]).any(axis=-1)))
    frac = float(np.mean(path != "optimal"))
    if bad.size == 0:
        return Diagnosis(None, None, None, "every step optimal", counts, frac, am, ax, sat, None, "", first_viol, u_max)
    k, i = (int(v) for v in bad[0])
    status = str(res["solver/status"][k, i])
    feasible, note = (None, "not checked")
    if check_safety:
        try:
            feasible, note = safety_only_feasible(res, k, i)
        except (ValueError, KeyError) as exc:
            feasible, note = None, f"not checked: {exc}"
    return Diagnosis(k, float(res["time"][k]), i + 1, status, counts, frac, am, ax, sat, feasible, note, first_viol,
                     u_max)
