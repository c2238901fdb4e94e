"""The dense cone IPM on small problems with known answers: solutions, infeasibility
certificates (and no false ones on a barely feasible problem), the iteration limit."""

import numpy as np
import pytest

from tsnr_cli.control import conic_ipm as ipm


def qp(n, lb=None, ub=None, gl=None, hl=None, gc=None, hc=None, dims=()):
    lb_ = np.full(n, -np.inf) if lb is None else np.asarray(lb, float)
    ub_ = np.full(n, np.inf) if ub is None else np.asarray(ub, float)
    gl_ = np.zeros((0, n)) if gl is None else np.atleast_2d(np.asarray(gl, float))
    hl_ = np.zeros(0) if hl is None else np.asarray(hl, float)
    gc_ = np.zeros((0, n)) if gc is None else np.atleast_2d(np.asarray(gc, float))
    hc_ = np.zeros(0) if hc is None else np.asarray(hc, float)
    return dict(lb=np.where(np.isfinite(lb_), lb_, 0.0), ub=np.where(np.isfinite(ub_), ub_, 0.0),
                has_lb=np.isfinite(lb_), has_ub=np.isfinite(ub_), gl=gl_, hl=hl_, gc=gc_, hc=hc_,
                dims=np.asarray(dims, np.int64))


def run(p_mat, q, pr, max_iter=60, tol=1e-10):
    n = q.shape[0]
    x = np.zeros(n)
    info = np.zeros(4)
    code, iters = ipm.solve(np.asarray(p_mat, float), np.asarray(q, float), pr["lb"], pr["ub"], pr["has_lb"],
                            pr["has_ub"], pr["gl"], pr["hl"], pr["gc"], pr["hc"], pr["dims"], np.zeros(n), tol,
                            max_iter, x, info)
    return code, iters, x, info


def test_box_qp_solution():
    code, _, x, info = run(np.eye(2), np.array([-2.0, -0.5]), qp(2, lb=[-1, -1], ub=[1, 1]))
    assert code == ipm.CONVERGED
    np.testing.assert_allclose(x, [1.0, 0.5], atol=1e-8)
    assert info[:3].max() <= 1e-10


def test_cone_qp_solution():
    # min 1/2||x||^2 - 3 x1  s.t. ||x|| <= 1  ->  x = (1, 0)
    pr = qp(2, gc=[[0, 0], [-1, 0], [0, -1]], hc=[1.0, 0, 0], dims=[3])
    code, _, x, _ = run(np.eye(2), np.array([-3.0, 0.0]), pr)
    assert code == ipm.CONVERGED
    np.testing.assert_allclose(x, [1.0, 0.0], atol=1e-7)


@pytest.mark.parametrize("case", ["bound-vs-row", "bound-vs-cone", "rows"])
def test_infeasible_problems_are_certified(case):
    if case == "bound-vs-row":
        pr = qp(1, lb=[1.0], ub=[2.0], gl=[[1.0]], hl=[0.0])          # 1 <= x <= 2, x <= 0
    elif case == "bound-vs-cone":
        pr = qp(2, lb=[2.0, -5.0], gc=[[0, 0], [-1, 0], [0, -1]], hc=[1.0, 0, 0], dims=[3])  # x1 >= 2, ||x|| <= 1
    else:
        pr = qp(2, gl=[[1.0, 1.0], [-1.0, -1.0]], hl=[1.0, -1.5])        # x1 + x2 <= 1 and >= 1.5
    n = pr["lb"].shape[0]
    code, _, _, info = run(np.eye(n), np.zeros(n), pr)
    assert code == ipm.INFEASIBLE
    assert info[3] <= ipm.CERT_TOL


def test_barely_feasible_problem_is_not_called_infeasible():
    # 1 <= x <= 1 + 1e-7 (a bound and a row): the only points are a sliver next to 1
    pr = qp(1, lb=[1.0], gl=[[1.0]], hl=[1.0 + 1e-7])
    code, _, x, info = run(np.eye(1), np.array([5.0]), pr)
    assert code in (ipm.CONVERGED, ipm.ALMOST)
    assert 1.0 - 1e-9 <= x[0] <= 1.0 + 1e-7 + 1e-9
    assert info[3] > ipm.CERT_TOL


def test_iteration_limit_returns_best_iterate_and_no_verdict():
    code, iters, x, info = run(np.eye(2), np.array([-2.0, -0.5]), qp(2, lb=[-1, -1], ub=[1, 1]), max_iter=2)
    assert code == ipm.MAX_ITER and iters == 2
    assert code in ipm.INCONCLUSIVE
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(info[:3]))
    assert info[:3].max() > ipm.ACCEPT_NUMERICAL
