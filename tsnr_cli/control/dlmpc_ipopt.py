"""IPOPT reference back-end of the DLMPC problem (CasADi ``nlpsol``, built once per agent).

Written from the SPEC 7 formulas directly (prediction by recursion, cost term by term,
contraction from ``e(k)``, ``uhat`` and ``u_n(k)``), independently of the condensed
matrices of :mod:`~tsnr_cli.control.dlmpc_kernels`; it shares with the fast back-ends
only the choice of half-space normals and the scalings. Decision variables are the
scaled inputs ``v = U / u_max`` (3N), ``t >= ||Mt dv||`` and the slack ``sigma``; the three
problem modes differ only in bounds, so one solver object serves them all.
"""

from __future__ import annotations

import time

import numpy as np

from tsnr_cli.control import dlmpc_kernels as kern
from tsnr_cli.control.dlmpc_problem import MODE_NAMES, AgentProblem, Attempt, Backend


class IpoptBackend(Backend):
    """``ipopt``: the reference solver of one agent's :class:`AgentProblem`."""

    paper_problem_only = True  # the plain SPEC formulas

    def __init__(self, problem: AgentProblem):
        import casadi as ca

        super().__init__(problem)
        pb = self.problem
        s = pb.settings
        n_h, n_nb, u_max = pb.n_h, pb.n_nb, pb.u_max
        m = 3 * n_h
        w = ca.SX.sym("w", m + 2)
        v, t, sig = w[:m], w[m], w[m + 1]
        px = ca.SX.sym("x", 6)
        puh = ca.SX.sym("uhat", 3)
        pzeta = ca.SX.sym("zeta", 6)
        ptau = ca.SX.sym("tau", 6 * (n_h + 1))
        pun = ca.SX.sym("un0", 3)
        pnb = ca.SX.sym("nb", 6 * n_h * max(n_nb, 1))
        pnrm = ca.SX.sym("nrm", 3 * n_h * max(n_nb, 1))
        a, b = ca.DM(pb.a), ca.DM(pb.b)
        qw, rw, pw, qe = ca.DM(pb.q_w), ca.DM(pb.r_w), ca.DM(pb.p_w), ca.DM(pb.qe)

        def tau(n):
            return ptau[6 * n:6 * n + 6]

        def nbx(j, n):
            o = 6 * (j * n_h + n)
            return pnb[o:o + 6]

        def nrm(j, n):
            o = 3 * (j * n_h + n)
            return pnrm[o:o + 3]

        cost = 0
        g_min, g_max = [], []
        xn = px
        for n in range(n_h):
            u = u_max * v[3 * n:3 * n + 3]
            xn = ca.mtimes(a, xn) + ca.mtimes(b, u)
            if n == 0 and s.embedding:
                xn = xn - pzeta
            cost += ca.mtimes([u.T, rw, u])
            if pb.a_i0 != 0.0:
                dv = xn - tau(n + 1)
                cost += pb.a_i0 * ca.mtimes([dv.T, qw, dv])
            for j in range(n_nb):
                dv = xn - nbx(j, n) - ca.DM(pb.d_nb[j])
                cost += pb.a_nb[j] * ca.mtimes([dv.T, pw, dv])
                rel = xn[:3] - nbx(j, n)[:3]
                g_min.append((ca.dot(nrm(j, n), rel) - pb.r_lo[j]) / pb.ds)
                g_max.append((pb.r_hi[j] ** 2 - ca.dot(rel, rel)) / (2.0 * pb.r_hi[j] * pb.ds))
        e = tau(0) - px
        eh = ca.mtimes(a, e) - ca.mtimes(b, puh - pun)
        ghat = -pb.c_s * ca.mtimes([b.T, qe, eh]) / u_max
        dv0 = v[:3] - puh / u_max
        mt = ca.DM(pb.mt)
        fhat = max(pb.fhat, 0.0)
        g_quad = 0.5 * ca.mtimes([dv0.T, mt, dv0]) + ca.dot(ghat, dv0) + fhat * t - sig
        mdv = ca.mtimes(mt, dv0)
        g_norm = ca.dot(mdv, mdv) - t * t
        obj = cost / (2.0 * u_max**2 * pb.hs) + pb.penalty_hat * sig
        g = ca.vertcat(*g_min, *g_max, g_quad, g_norm)
        p = ca.vertcat(px, puh, pzeta, ptau, pun, pnb, pnrm)
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": max(s.tol, 1e-12), "ipopt.max_iter": max(s.max_iter, 200),
            "ipopt.acceptable_tol": 1e-8, "ipopt.acceptable_iter": 5,
            # the default 1e-4 would accept plans that violate the scaled contraction
            "ipopt.constr_viol_tol": 1e-9,
        }
        self.solver = ca.nlpsol("dlmpc_ref", "ipopt", {"x": w, "p": p, "f": obj, "g": g}, opts)
        self.n_dist = len(g_min)
        self.m = m

    def solve(self, mode: int, prob) -> Attempt:
        """One IPOPT solve of ``mode`` (hard, relaxed or fixed-u0), not yet checked."""
        pb = self.problem
        m, u_max, n_nb, n_h = self.m, pb.u_max, pb.n_nb, pb.n_h
        vhat = prob.u_hat / u_max
        lbx = np.full(m + 2, -1.0)
        ubx = np.full(m + 2, 1.0)
        lbx[m:] = 0.0
        ubx[m] = np.inf
        ubx[m + 1] = np.inf if mode == kern.MODE_RELAX else 0.0
        n_d = self.n_dist
        lbg = np.concatenate([np.zeros(2 * n_d), [-np.inf, -np.inf]])
        ubg = np.concatenate([np.full(2 * n_d, np.inf), [0.0, 0.0]])
        if mode == kern.MODE_FIXED or not pb.contraction_on:
            ubx[m] = 0.0
            ubg[-2:] = np.inf
        if mode == kern.MODE_FIXED:
            lbx[:3] = ubx[:3] = vhat
        x0 = np.zeros(m + 2)
        x0[:m] = np.clip(prob.u_ws.reshape(-1) / u_max, -1.0, 1.0)
        if mode == kern.MODE_FIXED:
            x0[:3] = vhat
        if ubx[m] > 0.0:
            x0[m] = np.linalg.norm(pb.mt @ (x0[:3] - vhat)) + 1e-6
        nb = prob.nb.reshape(-1) if n_nb else np.zeros(6 * n_h)
        nrm = prob.nrm.reshape(-1) if n_nb else np.zeros(3 * n_h)
        p = np.concatenate([prob.x, prob.u_hat, prob.zeta, prob.tau_seq.reshape(-1), prob.u_n_seq[0], nb, nrm])
        t1 = time.perf_counter()
        sol = self.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        # timed here: CasADi's stats carry no total time with print_time off (it was 0 s)
        t_solve = time.perf_counter() - t1
        st = self.solver.stats()
        ret = st.get("return_status", "unknown")
        ok = bool(st.get("success", False)) or ret == "Solved_To_Acceptable_Level"
        w = np.asarray(sol["x"]).reshape(-1)
        u_seq = (np.clip(w[:m], -1.0, 1.0) * u_max).reshape(n_h, 3)
        if mode == kern.MODE_FIXED:
            u_seq[0] = prob.u_hat
        return Attempt(mode, u_seq, ok, f"{MODE_NAMES[mode]}:ipopt:{ret}", int(st.get("iter_count", 0)), t_solve)
