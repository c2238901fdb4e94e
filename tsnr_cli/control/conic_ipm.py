"""A small dense primal-dual interior-point solver for second-order cone QPs (numba).

Problem (all dense, a few tens of variables)::

    minimise    1/2 x'P x + q'x
    subject to  lb_i <= x_i <= ub_i        (only where has_lb / has_ub)
                Gl x <= hl                  (linear rows)
                hc - Gc x in K_1 x ... x K_p  (second-order cones, dims in cone_dims)

with P positive definite on the variables that carry no cone (the DLMPC problem always
has R > 0 on the inputs and every auxiliary variable lies in a cone or a bound).

Method: infeasible-start path following with Nesterov-Todd scaling and Mehrotra's
predictor-corrector, as in Vandenberghe, "The CVXOPT linear and quadratic cone program
solvers" (2010), sections 2-4. The Newton system is reduced to the normal equations
``(P + G' W^-2 G) dx = r`` and solved by a dense Cholesky factorisation; the bounds
contribute a diagonal only, which is why they are kept apart from ``Gl``. Why a custom
solver: the per-agent problem has fixed size and is solved some 10^4 times per run;
generic solvers spend most of their time in set-up and Python calls (SPEC issue 5).

Compiled with ``error_model="numpy"`` so that a division by zero gives inf/nan (caught
as a numerical failure) instead of raising. Status codes of :func:`solve`: 0 converged;
1 iteration limit and 2 numerical failure (non-positive pivot, no progress, or diverging
duals without a certificate), both without a usable point; 3 primal infeasible, with a
Farkas certificate in the duals (see :data:`CERT_TOL`); 4 almost converged (a stall or the
iteration limit after reaching :data:`ACCEPT_NUMERICAL`, the best iterate returned).

Infeasibility used to be declared on diverging duals alone (``max z > 1e13``); on the f3
net run (SPEC 7: provably infeasible safety sets after some 30 s) the Cholesky
factorisation broke down first on about a fifth of those problems, which were then
counted as numerical failures, and a stall right at an apex-degenerate optimum threw away
an iterate that was already accurate to 1e-8. The certificate test catches the former
within the usual iteration count, the best-iterate rule the latter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tsnr_cli.kernel_cache import drop_if_stale
from tsnr_cli.kernel_helpers import copy_into

CONVERGED, MAX_ITER, NUMERICAL, INFEASIBLE, ALMOST = 0, 1, 2, 3, 4
#: not returned by :func:`solve`: the caller's own certificate before solving, that some
#: single constraint cannot be met anywhere in the input box (see dlmpc_kernels.assemble)
BOX_INFEASIBLE = 5
#: a stall or the iteration limit whose best iterate has scaled residuals and
#: complementarity all below this is reported as ``ALMOST`` and used (the caller verifies
#: every plan on the true constraints anyway): near a degenerate solution (the optimum at
#: the apex of the contraction's norm cone, or distance cones whose constants are some 1e5
#: in scaled units) the Newton system becomes too ill-conditioned for ``tol``
ACCEPT_NUMERICAL = 1e-6
#: the duals of an iterate are taken as a certificate of primal infeasibility when
#: ``h'z < 0`` and ``||G'z||_inf <= CERT_TOL (-h'z)``: then ``z's >= 0`` shows that any
#: feasible point would need ``||x||_1 >= 1 / CERT_TOL``, while the box keeps the inputs
#: in ``[-1, 1]`` (measured on the f3 net run: feasible problems never get below 0.6)
CERT_TOL = 1e-9
STATUS_NAMES = ("converged", "iteration-limit", "numerical-failure", "infeasible", "almost-converged",
                "infeasible-over-box")
#: codes after which a solve has given neither a usable point nor an infeasibility verdict
INCONCLUSIVE = (MAX_ITER, NUMERICAL)


@njit(cache=True, error_model="numpy")
def _matvec(a, x, out):
    """out = a @ x without a BLAS call (the matrices are tiny)."""
    for r in range(a.shape[0]):
        acc = 0.0
        for j in range(a.shape[1]):
            acc += a[r, j] * x[j]
        out[r] = acc


@njit(cache=True, error_model="numpy")
def _cone_matvec(gc, offs, dims, ccols, ncc, x, out):
    """out = Gc @ x touching only the columns each cone block uses."""
    for c in range(offs.shape[0]):
        for r in range(offs[c], offs[c] + dims[c]):
            acc = 0.0
            for jj in range(ncc[c]):
                j = ccols[c, jj]
                acc += gc[r, j] * x[j]
            out[r] = acc


@njit(cache=True, error_model="numpy")
def _cone_rmatvec_add(gc, offs, dims, ccols, ncc, y, scale, out):
    """out += scale * Gc' y over the used columns."""
    for c in range(offs.shape[0]):
        for r in range(offs[c], offs[c] + dims[c]):
            yr = scale * y[r]
            if yr != 0.0:
                for jj in range(ncc[c]):
                    j = ccols[c, jj]
                    out[j] += gc[r, j] * yr


@njit(cache=True, error_model="numpy")
def _dot(a, b):
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@njit(cache=True, error_model="numpy")
def _step_dot(s, ds, z, dz, alpha):
    """(s + alpha ds)'(z + alpha dz)."""
    acc = 0.0
    for i in range(s.shape[0]):
        acc += (s[i] + alpha * ds[i]) * (z[i] + alpha * dz[i])
    return acc


@njit(cache=True, error_model="numpy")
def _axpy(alpha, d, x):
    for i in range(x.shape[0]):
        x[i] += alpha * d[i]


@njit(cache=True, error_model="numpy")
def _soc_step(x, d, off, dim):
    """Largest alpha >= 0 with x + alpha d in the cone x[off:off+dim] (inf when unbounded)."""
    x0 = x[off]
    d0 = d[off]
    xx = 0.0
    dd = 0.0
    xd = 0.0
    for i in range(off + 1, off + dim):
        xx += x[i] * x[i]
        dd += d[i] * d[i]
        xd += x[i] * d[i]
    # f(alpha) = a alpha^2 + 2 b alpha + c, c > 0 inside; the first positive root of f is the
    # exit point (the segment cannot reach the negative nappe without crossing f = 0).
    a = d0 * d0 - dd
    b = x0 * d0 - xd
    c = (x0 - math.sqrt(xx)) * (x0 + math.sqrt(xx))
    if c <= 0.0:
        return 0.0
    if a == 0.0:
        if b < 0.0:
            return -c / (2.0 * b)
        return np.inf
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf
    sq = math.sqrt(disc)
    # stable roots of a r^2 + 2 b r + c
    if b >= 0.0:
        qq = -(b + sq)
    else:
        qq = -b + sq
    r1 = qq / a
    r2 = c / qq if qq != 0.0 else np.inf
    best = np.inf
    if r1 > 0.0 and r1 < best:
        best = r1
    if r2 > 0.0 and r2 < best:
        best = r2
    return best


@njit(cache=True, error_model="numpy")
def _orth_step(x, d):
    """Largest alpha >= 0 with x + alpha d >= 0 componentwise."""
    best = np.inf
    for i in range(x.shape[0]):
        if d[i] < 0.0:
            r = -x[i] / d[i]
            if r < best:
                best = r
    return best


@njit(cache=True, error_model="numpy")
def _nt_scaling(s, z, off, dim, w_out, winv_out, lam):
    """Nesterov-Todd scaling W (symmetric) of one cone block, its inverse, and lambda = W z."""
    s0 = s[off]
    z0 = z[off]
    ss = 0.0
    zz = 0.0
    for i in range(off + 1, off + dim):
        ss += s[i] * s[i]
        zz += z[i] * z[i]
    sn2 = (s0 - math.sqrt(ss)) * (s0 + math.sqrt(ss))
    zn2 = (z0 - math.sqrt(zz)) * (z0 + math.sqrt(zz))
    if sn2 <= 0.0 or zn2 <= 0.0:
        return False
    sn = math.sqrt(sn2)
    zn = math.sqrt(zn2)
    sz = 0.0
    for i in range(dim):
        si = s[off + i] / sn
        zi = z[off + i] / zn
        sz += si * zi
    gamma = math.sqrt(max((1.0 + sz) * 0.5, 1e-300))
    wbar = np.empty(dim)
    for i in range(dim):
        si = s[off + i] / sn
        zi = z[off + i] / zn
        wbar[i] = (si + (zi if i == 0 else -zi)) / (2.0 * gamma)
    beta = math.sqrt(sn / zn)
    # W = beta [[w0, w1'], [w1, I + w1 w1'/(1 + w0)]]; W^-1 flips the sign of w1 and
    # divides by beta (CVXOPT notes, section 4.2: the hyperbolic Householder form)
    c1 = 1.0 / (1.0 + wbar[0])
    w_out[0, 0] = beta * wbar[0]
    winv_out[0, 0] = wbar[0] / beta
    for i in range(1, dim):
        w_out[0, i] = beta * wbar[i]
        w_out[i, 0] = beta * wbar[i]
        winv_out[0, i] = -wbar[i] / beta
        winv_out[i, 0] = -wbar[i] / beta
        for j in range(1, dim):
            v = wbar[i] * wbar[j] * c1 + (1.0 if i == j else 0.0)
            w_out[i, j] = beta * v
            winv_out[i, j] = v / beta
    for i in range(dim):
        acc = 0.0
        for j in range(dim):
            acc += w_out[i, j] * z[off + j]
        lam[off + i] = acc
    return True


@njit(cache=True, error_model="numpy")
def _v_v_plus(v, off, dim, x, rho, mid, out):
    """``mid = V x + rho`` and ``out = V mid`` on one cone block (``V`` its rows of ``v``)."""
    for i in range(dim):
        acc = 0.0
        for p in range(dim):
            acc += v[off + i, p] * x[off + p]
        mid[off + i] = acc + rho[off + i]
    for i in range(dim):
        acc = 0.0
        for p in range(dim):
            acc += v[off + i, p] * mid[off + p]
        out[off + i] = acc


@njit(cache=True, error_model="numpy")
def _soc_inv_prod(lam, r, off, dim, out):
    """Solve lam o x = r for x in one cone block (o the Jordan product of the SOC)."""
    l0 = lam[off]
    ll = 0.0
    lr = 0.0
    for i in range(off + 1, off + dim):
        ll += lam[i] * lam[i]
        lr += lam[i] * r[i]
    det = (l0 - math.sqrt(ll)) * (l0 + math.sqrt(ll))
    x0 = (l0 * r[off] - lr) / det
    out[off] = x0
    for i in range(off + 1, off + dim):
        out[i] = (r[i] - x0 * lam[i]) / l0


@njit(cache=True, error_model="numpy")
def _soc_prod(u, v, off, dim, out):
    """Jordan product u o v of one cone block into out."""
    acc = 0.0
    for i in range(off, off + dim):
        acc += u[i] * v[i]
    out[off] = acc
    for i in range(off + 1, off + dim):
        out[i] = u[off] * v[i] + v[off] * u[i]


@njit(cache=True, error_model="numpy")
def _cholesky(k, n):
    """In-place lower Cholesky factor of k[:n, :n]; False on a non-positive pivot."""
    for j in range(n):
        acc = k[j, j]
        for p in range(j):
            acc -= k[j, p] * k[j, p]
        if acc <= 0.0 or not np.isfinite(acc):
            return False
        d = math.sqrt(acc)
        k[j, j] = d
        for i in range(j + 1, n):
            acc = k[i, j]
            for p in range(j):
                acc -= k[i, p] * k[j, p]
            k[i, j] = acc / d
    return True


@njit(cache=True, error_model="numpy")
def _chol_solve(lf, b, n):
    """Solve (L L') x = b in place for the factor in lf."""
    for i in range(n):
        acc = b[i]
        for p in range(i):
            acc -= lf[i, p] * b[p]
        b[i] = acc / lf[i, i]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for p in range(i + 1, n):
            acc -= lf[p, i] * b[p]
        b[i] = acc / lf[i, i]


@njit(cache=True, error_model="numpy")
def solve(P, q, lb, ub, has_lb, has_ub, Gl, hl, Gc, hc, cone_dims, x0, tol, max_iter, x_out, info):
    """Solve the cone QP of the module docstring.

    Parameters
    ----------
    P : (n, n) ; q : (n,)
    lb, ub : (n,) bounds, used where ``has_lb`` / ``has_ub`` (bool arrays) are true.
    Gl : (ml, n), hl : (ml,) linear rows ``Gl x <= hl``.
    Gc : (mc, n), hc : (mc,) cone rows; ``cone_dims`` (nc,) int64, summing to mc.
    x0 : (n,) starting point (any; slacks are shifted into the cones).
    tol : float
        Absolute tolerance on the residuals and on the average complementarity.
    max_iter : int
    x_out : (n,) receives the solution, the last iterate (infeasible) or the best one.
    info : (3,) or (4,) receives the primal residual, dual residual (relative to
        ``max(1, ||q||_inf)``) and average complementarity of the returned iterate, and, if
        it has a fourth entry, the smallest certificate ratio ``||G'z|| / (-h'z)`` seen.

    Returns
    -------
    status : int, iterations : int
    """
    n = q.shape[0]
    ml = hl.shape[0]
    mc = hc.shape[0]
    nc = cone_dims.shape[0]
    nlb = 0
    nub = 0
    for i in range(n):
        if has_lb[i]:
            nlb += 1
        if has_ub[i]:
            nub += 1
    ilb = np.empty(nlb, np.int64)
    iub = np.empty(nub, np.int64)
    a_ = 0
    b_ = 0
    for i in range(n):
        if has_lb[i]:
            ilb[a_] = i
            a_ += 1
        if has_ub[i]:
            iub[b_] = i
            b_ += 1
    offs = np.empty(nc, np.int64)
    o = 0
    for c in range(nc):
        offs[c] = o
        o += cone_dims[c]
    deg = nlb + nub + ml + nc
    # columns each cone block uses: the contraction cones touch 5 of some 20 columns
    ccols = np.zeros((max(nc, 1), max(n, 1)), np.int64)
    ncc = np.zeros(max(nc, 1), np.int64)
    for c in range(nc):
        for j in range(n):
            used = False
            for r in range(offs[c], offs[c] + cone_dims[c]):
                if Gc[r, j] != 0.0:
                    used = True
            if used:
                ccols[c, ncc[c]] = j
                ncc[c] += 1

    x = x0.copy()
    # slacks from x0, shifted to at least 1 inside every cone; duals at the cone identity
    sl = np.empty(nlb)
    su = np.empty(nub)
    for a in range(nlb):
        sl[a] = max(x[ilb[a]] - lb[ilb[a]], 1.0)
    for a in range(nub):
        su[a] = max(ub[iub[a]] - x[iub[a]], 1.0)
    sg = np.empty(ml)
    _matvec(Gl, x, sg)
    for r in range(ml):
        sg[r] = hl[r] - sg[r]
    for r in range(ml):
        sg[r] = max(sg[r], 1.0)
    sc = np.empty(mc)
    _cone_matvec(Gc, offs, cone_dims, ccols, ncc, x, sc)
    for r in range(mc):
        sc[r] = hc[r] - sc[r]
    for c in range(nc):
        off = offs[c]
        dim = cone_dims[c]
        nrm = 0.0
        for i in range(off + 1, off + dim):
            nrm += sc[i] * sc[i]
        nrm = math.sqrt(nrm)
        if sc[off] - nrm < 1.0:
            sc[off] = nrm + 1.0
    zl = np.ones(nlb)
    zu = np.ones(nub)
    zg = np.ones(ml)
    zc = np.zeros(mc)
    for c in range(nc):
        zc[offs[c]] = 1.0

    kk = np.empty((n, n))
    rhs = np.empty(n)
    gdx = np.empty(ml)
    gcdx = np.empty(mc)
    rx = np.empty(n)
    rl = np.empty(nlb)
    ru = np.empty(nub)
    rg = np.empty(ml)
    rc = np.empty(mc)
    lam_c = np.empty(mc)
    wmat = np.zeros((mc, 8))
    wimat = np.zeros((mc, 8))
    tmpw = np.empty((8, 8))
    tmpwi = np.empty((8, 8))
    vg = np.empty((8, n))
    dx = np.empty(n)
    dsl = np.empty(nlb)
    dzl = np.empty(nlb)
    dsu = np.empty(nub)
    dzu = np.empty(nub)
    dsg = np.empty(ml)
    dzg = np.empty(ml)
    dsc = np.empty(mc)
    dzc = np.empty(mc)
    rs_c = np.empty(mc)
    rho_c = np.empty(mc)
    tmp_c = np.empty(mc)
    tmp2_c = np.empty(mc)
    dzt_c = np.empty(mc)
    dst_c = np.empty(mc)
    # affine-direction products in the scaled space, for Mehrotra's corrector
    corr_l = np.zeros(nlb)
    corr_u = np.zeros(nub)
    corr_g = np.zeros(ml)
    corr_c = np.zeros(mc)
    lam_l = np.empty(nlb)
    lam_u = np.empty(nub)
    lam_g = np.empty(ml)

    qnorm = 1.0
    for i in range(n):
        qnorm = max(qnorm, abs(q[i]))
    gtz = np.empty(n)
    x_best = x.copy()
    merit_best = np.inf
    info_best = np.zeros(3)
    cert_best = np.inf

    status = MAX_ITER
    it = 0
    for it in range(max_iter + 1):
        # ---- residuals; gtz = G'z over every constraint (bounds included)
        for i in range(n):
            acc = 0.0
            for r in range(ml):
                acc += Gl[r, i] * zg[r]
            gtz[i] = acc
        _cone_rmatvec_add(Gc, offs, cone_dims, ccols, ncc, zc, 1.0, gtz)
        hz = _dot(hl, zg) + _dot(hc, zc)
        for a in range(nlb):
            gtz[ilb[a]] -= zl[a]
            hz -= lb[ilb[a]] * zl[a]
            rl[a] = -x[ilb[a]] + sl[a] + lb[ilb[a]]
        for a in range(nub):
            gtz[iub[a]] += zu[a]
            hz += ub[iub[a]] * zu[a]
            ru[a] = x[iub[a]] + su[a] - ub[iub[a]]
        gtz_max = 0.0
        for i in range(n):
            acc = q[i] + gtz[i]
            for j in range(n):
                acc += P[i, j] * x[j]
            rx[i] = acc
            gtz_max = max(gtz_max, abs(gtz[i]))
        _matvec(Gl, x, rg)
        for r in range(ml):
            rg[r] += sg[r] - hl[r]
        _cone_matvec(Gc, offs, cone_dims, ccols, ncc, x, rc)
        for r in range(mc):
            rc[r] += sc[r] - hc[r]
        gap = _dot(sl, zl) + _dot(su, zu) + _dot(sg, zg) + _dot(sc, zc)
        mu = gap / deg
        pres = 0.0
        for a in range(nlb):
            pres = max(pres, abs(rl[a]))
        for a in range(nub):
            pres = max(pres, abs(ru[a]))
        for r in range(ml):
            pres = max(pres, abs(rg[r]))
        for r in range(mc):
            pres = max(pres, abs(rc[r]))
        dres = 0.0
        for i in range(n):
            dres = max(dres, abs(rx[i]))
        if pres <= tol and dres <= tol * qnorm and mu <= tol:
            status = CONVERGED
            break
        merit = max(pres, dres / qnorm, mu)
        if merit < merit_best:
            merit_best = merit
            copy_into(x_best, x)
            info_best[0] = pres
            info_best[1] = dres / qnorm
            info_best[2] = mu
        # Farkas certificate of primal infeasibility: z in K* (every iterate is interior)
        # with G'z = 0 and h'z < 0; z grows along it when the constraints are inconsistent
        if hz < 0.0:
            cert = gtz_max / (-hz)
            cert_best = min(cert_best, cert)
            if cert <= CERT_TOL:
                status = INFEASIBLE
                break
        if it == max_iter:
            break
        zmax = 0.0
        for a in range(nlb):
            zmax = max(zmax, zl[a])
        for a in range(nub):
            zmax = max(zmax, zu[a])
        for r in range(ml):
            zmax = max(zmax, zg[r])
        for c in range(nc):
            zmax = max(zmax, zc[offs[c]])
        if zmax > 1e13 or not np.isfinite(zmax):
            # diverging duals without a certificate: no verdict
            status = NUMERICAL
            break

        # ---- scaling and the reduced matrix K = P + G' W^-2 G
        copy_into(kk, P)
        for a in range(nlb):
            lam_l[a] = math.sqrt(sl[a] * zl[a])
            kk[ilb[a], ilb[a]] += zl[a] / sl[a]
        for a in range(nub):
            lam_u[a] = math.sqrt(su[a] * zu[a])
            kk[iub[a], iub[a]] += zu[a] / su[a]
        for r in range(ml):
            lam_g[r] = math.sqrt(sg[r] * zg[r])
            dr = zg[r] / sg[r]
            for i in range(n):
                gi = Gl[r, i] * dr
                if gi != 0.0:
                    for j in range(n):
                        kk[i, j] += gi * Gl[r, j]
        ok = True
        for c in range(nc):
            off = offs[c]
            dim = cone_dims[c]
            if not _nt_scaling(sc, zc, off, dim, tmpw, tmpwi, lam_c):
                ok = False
                break
            for i in range(dim):
                for j in range(dim):
                    wmat[off + i, j] = tmpw[i, j]
                    wimat[off + i, j] = tmpwi[i, j]
            # V G with V = W^-1, then K += (V G)'(V G), on the block's columns only
            nk = ncc[c]
            for i in range(dim):
                for jj in range(nk):
                    j = ccols[c, jj]
                    acc = 0.0
                    for p in range(dim):
                        acc += tmpwi[i, p] * Gc[off + p, j]
                    vg[i, jj] = acc
            for ii in range(nk):
                i = ccols[c, ii]
                for jj in range(ii, nk):
                    j = ccols[c, jj]
                    acc = 0.0
                    for p in range(dim):
                        acc += vg[p, ii] * vg[p, jj]
                    kk[i, j] += acc
                    if j != i:
                        kk[j, i] += acc
        if not ok:
            status = NUMERICAL
            break
        if not _cholesky(kk, n):
            status = NUMERICAL
            break

        # ---- predictor (sig = 0) then corrector, one factorisation
        alpha = 0.0
        sig = 0.0
        for phase in range(2):
            # rs = -lam o lam - corr + sig mu e ; rho = lam \ rs (orthant: elementwise)
            # rhs of the normal equations: -rx - G'(V^2 rp + V rho)
            for i in range(n):
                rhs[i] = -rx[i]
            for a in range(nlb):
                rs = -lam_l[a] * lam_l[a] - corr_l[a] + sig * mu
                rho = rs / lam_l[a]
                w = math.sqrt(sl[a] / zl[a])
                rhs[ilb[a]] += rl[a] / (w * w) + rho / w
                dzl[a] = rho  # stash rho
            for a in range(nub):
                rs = -lam_u[a] * lam_u[a] - corr_u[a] + sig * mu
                rho = rs / lam_u[a]
                w = math.sqrt(su[a] / zu[a])
                rhs[iub[a]] -= ru[a] / (w * w) + rho / w
                dzu[a] = rho
            for r in range(ml):
                rs = -lam_g[r] * lam_g[r] - corr_g[r] + sig * mu
                rho = rs / lam_g[r]
                w = math.sqrt(sg[r] / zg[r])
                coef = rg[r] / (w * w) + rho / w
                dzg[r] = rho
                for i in range(n):
                    rhs[i] -= Gl[r, i] * coef
            for c in range(nc):
                off = offs[c]
                dim = cone_dims[c]
                _soc_prod(lam_c, lam_c, off, dim, tmp_c)
                for i in range(off, off + dim):
                    rs_c[i] = -tmp_c[i] - corr_c[i]
                rs_c[off] += sig * mu
                _soc_inv_prod(lam_c, rs_c, off, dim, rho_c)
                # V^2 rc + V rho = V (V rc + rho)
                _v_v_plus(wimat, off, dim, rc, rho_c, tmp2_c, tmp_c)
                for i in range(dim):
                    coef = tmp_c[off + i]
                    for jj in range(ncc[c]):
                        j = ccols[c, jj]
                        rhs[j] -= Gc[off + i, j] * coef
            _chol_solve(kk, rhs, n)
            copy_into(dx, rhs)
            # recover dz, then ds = W (rho - W dz)
            for a in range(nlb):
                w = math.sqrt(sl[a] / zl[a])
                rho = dzl[a]
                dz = (-dx[ilb[a]] + rl[a]) / (w * w) + rho / w
                dzt = w * dz
                dsl[a] = w * (rho - dzt)
                dzl[a] = dz
                if phase == 0:
                    corr_l[a] = (rho - dzt) * dzt
            for a in range(nub):
                w = math.sqrt(su[a] / zu[a])
                rho = dzu[a]
                dz = (dx[iub[a]] + ru[a]) / (w * w) + rho / w
                dzt = w * dz
                dsu[a] = w * (rho - dzt)
                dzu[a] = dz
                if phase == 0:
                    corr_u[a] = (rho - dzt) * dzt
            _matvec(Gl, dx, gdx)
            for r in range(ml):
                w = math.sqrt(sg[r] / zg[r])
                rho = dzg[r]
                dz = (gdx[r] + rg[r]) / (w * w) + rho / w
                dzt = w * dz
                dsg[r] = w * (rho - dzt)
                dzg[r] = dz
                if phase == 0:
                    corr_g[r] = (rho - dzt) * dzt
            _cone_matvec(Gc, offs, cone_dims, ccols, ncc, dx, gcdx)
            for c in range(nc):
                off = offs[c]
                dim = cone_dims[c]
                for i in range(dim):
                    tmp_c[off + i] = gcdx[off + i] + rc[off + i]
                # dz = V (V (G dx + rc) + rho)
                _v_v_plus(wimat, off, dim, tmp_c, rho_c, tmp2_c, dzc)
                # dz~ = W dz = V (G dx + rc) + rho ; ds~ = rho - dz~ ; ds = W ds~
                for i in range(dim):
                    dzt_c[off + i] = tmp2_c[off + i]
                    dst_c[off + i] = rho_c[off + i] - tmp2_c[off + i]
                for i in range(dim):
                    acc = 0.0
                    for p in range(dim):
                        acc += wmat[off + i, p] * dst_c[off + p]
                    dsc[off + i] = acc
                if phase == 0:
                    _soc_prod(dst_c, dzt_c, off, dim, corr_c)
            # step length to the cone boundaries
            amax = min(_orth_step(sl, dsl), _orth_step(zl, dzl))
            amax = min(amax, min(_orth_step(su, dsu), _orth_step(zu, dzu)))
            amax = min(amax, min(_orth_step(sg, dsg), _orth_step(zg, dzg)))
            for c in range(nc):
                amax = min(amax, _soc_step(sc, dsc, offs[c], cone_dims[c]))
                amax = min(amax, _soc_step(zc, dzc, offs[c], cone_dims[c]))
            if phase == 0:
                alpha_a = min(1.0, amax)
                gap_a = (_step_dot(sl, dsl, zl, dzl, alpha_a) + _step_dot(su, dsu, zu, dzu, alpha_a)
                         + _step_dot(sg, dsg, zg, dzg, alpha_a) + _step_dot(sc, dsc, zc, dzc, alpha_a))
                ratio = max(gap_a, 0.0) / max(gap, 1e-300)
                sig = min(1.0, ratio) ** 3
            else:
                alpha = min(1.0, 0.99 * amax)
        # error_model="numpy": a zero pivot or a zero lambda shows up as inf/nan here
        finite = True
        for i in range(n):
            if not np.isfinite(dx[i]):
                finite = False
        if not (alpha > 1e-12) or not finite:
            status = NUMERICAL
            break
        _axpy(alpha, dx, x)
        _axpy(alpha, dsl, sl)
        _axpy(alpha, dzl, zl)
        _axpy(alpha, dsu, su)
        _axpy(alpha, dzu, zu)
        _axpy(alpha, dsg, sg)
        _axpy(alpha, dzg, zg)
        _axpy(alpha, dsc, sc)
        _axpy(alpha, dzc, zc)
        corr_l[:] = 0.0
        corr_u[:] = 0.0
        corr_g[:] = 0.0
        corr_c[:] = 0.0
    if status == CONVERGED or status == INFEASIBLE:
        copy_into(x_out, x)
        info[0] = pres
        info[1] = dres / qnorm
        info[2] = mu
    else:
        # a stall or the iteration limit: hand back the most accurate iterate seen, which
        # on degenerate problems (optimum at a cone apex) precedes the stall by a few steps
        copy_into(x_out, x_best)
        info[0] = info_best[0]
        info[1] = info_best[1]
        info[2] = info_best[2]
        if merit_best <= ACCEPT_NUMERICAL:
            status = ALMOST
    if info.shape[0] > 3:
        info[3] = cert_best
    return status, it


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
