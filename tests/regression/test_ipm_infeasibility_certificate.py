"""Regression: the ``ipm`` verdicts on relaxed DLMPC problems of the f3 tethered-net run.

Before the fix, the cone IPM declared infeasibility only on diverging duals and gave up on
the first stall. On ``tsnr run configs/f3.yaml`` (4000 solves) that produced 410
``relaxed:numerical-failure`` verdicts: 404 of them on problems whose box + distance
constraints are in fact inconsistent (mislabelled: the Cholesky factorisation broke down
before the duals passed 1e13), and 6 on feasible problems whose optimum sits at the apex
of the contraction's norm cone (the iterate three steps before the stall was accurate to
1e-8, yet the agent fell back to the auxiliary input). The golden file holds eight of
those problems exactly as the controller saw them (raw inputs and warm start), with the
controller's constants; the verdict stored with each was confirmed by Clarabel on the cone
program, by IPOPT on the relaxed problem and by the max-margin program below.

Each test re-derives the verdict independently: the largest margin ``t`` by which the input
box, the tangent half-spaces of the minimum distance and the maximum-distance balls can all
be met, an SOCP assembled here from A and B alone and solved by Clarabel. The relaxed
problem (contraction softened by an unbounded slack) is feasible exactly when ``t >= 0``.
"""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from tsnr_cli.control.dlmpc import DLMPCController, MPCSettings

GOLDEN = Path(__file__).parent / "golden" / "ipm_f3_relaxed_verdicts.npz"
_DATA = np.load(GOLDEN)
_COUNT = int(_DATA["count"])
_RAW = ("x", "u_hat", "zeta", "tau_seq", "u_n_seq", "neighbour_traj")


def _settings(solver, **over):
    kw = {}
    for key in _DATA.files:
        if key.startswith("settings_"):
            val = _DATA[key]
            kw[key[len("settings_"):]] = val.item() if val.ndim == 0 else val
    kw["solver"] = solver
    kw["horizon"] = int(kw["horizon"])
    kw["max_iter"] = int(kw["max_iter"])
    kw["embedding"] = bool(kw["embedding"])
    kw.update(over)
    return MPCSettings(**kw)


def _controller(n, solver="ipm", **over):
    """The agent's controller with the recorded warm start in place."""
    p = f"p{n}_"
    ctl = DLMPCController(_DATA["a"], _DATA["b"], _DATA["k_gain"], _settings(solver, **over), float(_DATA[p + "a_i0"]),
                          _DATA[p + "a_nb"], _DATA[p + "rho"], _DATA[p + "d_nb"])
    u_ws = _DATA[p + "u_ws"]
    # _warm_start shifts the previous plan and holds its last input: invert that
    ctl._prev_u = np.vstack([u_ws[:1], u_ws[:-1]])
    inst = {name: _DATA[p + name] for name in _RAW}
    return ctl, inst


def _safety_margin(ctl, prob):
    """max t: |U| <= u_max, nrm'(p_n - p_j) >= r_lo + t, ||p_n - p_j|| <= r_hi - t [m]."""
    import clarabel

    a, b, n_h, u_max = ctl.problem.a, ctl.problem.b, ctl.problem.n_h, ctl.problem.u_max
    m = 3 * n_h
    apow = [np.eye(6)]
    for _ in range(n_h):
        apow.append(a @ apow[-1])
    gp = np.zeros((n_h, 3, m))
    for n in range(n_h):
        for j in range(n + 1):
            gp[n, :, 3 * j:3 * j + 3] = u_max * (apow[n - j] @ b)[:3]
    nv = m + 1  # v (scaled inputs), t
    eye = np.eye(nv)
    g_rows = [eye[:m], -eye[:m], eye[m:]]
    h_rows = [np.ones(m), np.ones(m), [100.0]]
    socs_g, socs_h = [], []
    for jn in range(ctl.problem.n_nb):
        for n in range(n_h):
            pf = (apow[n] @ prob.c)[:3] - prob.nb[jn, n, :3]
            nrm = prob.nrm[jn, n]
            row = np.zeros(nv)
            row[:m] = -nrm @ gp[n]
            row[m] = 1.0
            g_rows.append(row[None])
            h_rows.append([nrm @ pf - ctl.problem.r_lo[jn]])
            g = np.zeros((4, nv))
            g[0, m] = 1.0
            g[1:, :m] = -gp[n]
            socs_g.append(g)
            socs_h.append(np.concatenate([[ctl.problem.r_hi[jn]], pf]))
    n_lin = sum(np.atleast_2d(r).shape[0] for r in g_rows)
    g_all = np.vstack([np.atleast_2d(r) for r in g_rows] + socs_g)
    h_all = np.concatenate([np.ravel(h) for h in h_rows] + socs_h)
    cones = [clarabel.NonnegativeConeT(n_lin)] + [clarabel.SecondOrderConeT(4)] * len(socs_g)
    q = np.zeros(nv)
    q[m] = -1.0
    st = clarabel.DefaultSettings()
    st.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, sp.csc_matrix(g_all), h_all, cones, st).solve()
    assert str(sol.status) == "Solved"
    return float(np.asarray(sol.x)[m])


def _attempts(status):
    return [part.split(":", 1) for part in status.split("; ")]


@pytest.mark.parametrize("n", range(_COUNT))
def test_relaxed_verdict_matches_independent_feasibility(n):
    p = f"p{n}_"
    # the recorded failure this instance stands for
    assert "numerical-failure" in str(_DATA[p + "status_before"])
    ctl, inst = _controller(n)
    sol = ctl.compute(0, **inst)
    prob = ctl.last_problem
    np.testing.assert_array_equal(prob.u_ws, _DATA[p + "u_ws"])
    margin = _safety_margin(ctl, prob)
    feasible = bool(_DATA[p + "feasible"])
    assert (margin >= 0.0) == feasible, (margin, float(_DATA[p + "margin"]))
    np.testing.assert_allclose(margin, float(_DATA[p + "margin"]), atol=1e-6)
    attempts = _attempts(sol.status)
    # every attempt of ipm ended with a point or a certificate (the solver's, or the box
    # check's before solving), without the fallback
    certificates = ("infeasible", "infeasible-over-box")
    assert all(code in ("converged", "almost-converged", *certificates) for _, code in attempts), sol.status
    if feasible:
        assert sol.path == "optimal", sol.status
        assert sol.violation <= 1e-7
    else:
        assert sol.path == "auxiliary", sol.status
        assert any(mode == "relaxed" and code in certificates for mode, code in attempts), sol.status


@pytest.mark.parametrize("n", range(_COUNT))
def test_clarabel_back_end_agrees(n):
    ctl, inst = _controller(n)
    ref, inst_c = _controller(n, "clarabel")
    a = ctl.compute(0, **inst)
    c = ref.compute(0, **inst_c)
    assert a.path == c.path, (a.status, c.status)
    if a.path == "optimal":
        assert abs(a.objective - c.objective) <= 1e-6 * (1.0 + abs(c.objective))


@pytest.mark.parametrize("n", range(_COUNT))
def test_inconclusive_solves_fall_back_to_clarabel(n):
    """With an iteration limit too small to finish, the verdict still comes out right."""
    ctl, inst = _controller(n, max_iter=3)
    sol = ctl.compute(0, **inst)
    feasible = bool(_DATA[f"p{n}_feasible"])
    if all(code == "infeasible-over-box" for _, code in _attempts(sol.status)):
        assert not feasible      # decided before any solve: nothing for Clarabel to do
    else:
        assert ">clarabel:" in sol.status, sol.status
    assert sol.path == ("optimal" if feasible else "auxiliary"), sol.status


@pytest.mark.parametrize("n", [i for i in range(_COUNT) if not bool(_DATA[f"p{i}_feasible"])])
@pytest.mark.parametrize("solver", ["ipm", "clarabel"])
def test_box_certificate_agrees_with_the_solvers_own(n, solver):
    # the infeasible instances are now decided by the box check before any solve; the
    # solvers, asked anyway, must certify the same relaxed problem infeasible
    from tsnr_cli.control import dlmpc_kernels as kern

    ctl, inst = _controller(n, solver)
    ctl.compute(0, **inst)
    prob = ctl.last_problem
    assert ctl.backend.solve(kern.MODE_RELAX, prob).status == "relaxed:infeasible-over-box"
    att = ctl.backend.solve(kern.MODE_RELAX, prob, box_check=False)
    assert att.status in ("relaxed:infeasible", "relaxed:primalinfeasible"), att.status
