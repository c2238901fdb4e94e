"""Compiled per-step assembly and checking of the per-agent DLMPC problem (SPEC 7).

The problem is written in the condensed inputs ``U = u_max v`` (``v`` in the unit box), so
that every number the interior-point solver sees is of order one:

* prediction ``X(n+1) = A^n c + Gam[n] U`` with ``c = A x - zeta`` (embedding) or ``A x``;
* cost ``J = U'HU + 2 q'U + const`` and internal objective ``(J - const) / (2 u_max^2 hs)``
  with ``hs`` the mean diagonal of ``H``;
* contraction, scaled by ``c_s = 1 / ||B||_2^2`` and by ``1 / u_max^2`` (``dv = v0 - vhat``)::

      1/2 dv'Mt dv + ghat'dv + fhat ||Mt dv|| <= sigma,  Mt = c_s B'Q_e B,
      ghat = -c_s B'Q_e e_h / u_max,  fhat = fbar / u_max,

  written with an auxiliary ``t >= ||Mt dv||`` as two second-order cones (the quadratic
  one in rotated form), ``sigma`` being the slack of the relaxed problem (fixed at 0 in
  the hard one) with the exact penalty ``penalty_hat sigma`` in the objective;
* minimum distance, the half-space tangent to the ``R_min + rho`` ball about the
  neighbour's assumed position, with unit normal ``nrm`` pointing from it to the agent's
  warm-start position: ``nrm'(p - p_j) >= R_min + rho`` implies
  ``||p - p_j|| >= R_min + rho`` by Cauchy-Schwarz (``||nrm|| = 1``), so every plan that
  meets the half-space meets the true, non-convex constraint;
* maximum distance, the cone ``||p - p_j|| <= R_max - rho``.

Distance rows are divided by ``ds = u_max max_n ||Gam_p[n]||_2`` (the reach of the
inputs in metres) so that their slacks are of order one as well. Rows that no input in
the box can make active are dropped before the solve (screening, exact for the
half-spaces, a triangle-inequality bound for the balls): they cannot change the optimum.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tsnr_cli.control import conic_ipm
from tsnr_cli.control.base import model_step, rollout_into
from tsnr_cli.kernel_cache import drop_if_stale
from tsnr_cli.kernel_helpers import copy_into

MODE_HARD, MODE_RELAX, MODE_FIXED = 0, 1, 2

# sizes of the contraction cones
_NORM_DIM, _QUAD_DIM = 4, 5
SQRT_HALF = math.sqrt(0.5)


@njit(cache=True, error_model="numpy")
def prepare(a, b, apow, gam, fc, gps, gqs, a_i0, a_nb, d_nb, u_max, hs, qe, c_s, mt_inv,
            fhat, emb, x, u_hat, zeta, tau_seq, u_n0, nb, u_ws, fz, gt, r_w, u_ref, drift,
            c_out, q_out, ghat_out, xf_out, nrm_out):
    """Parameter-dependent vectors of one step; returns True when u~(0) = uhat is forced.

    Forced means that the set of first inputs allowed by the contraction and the box has
    an empty interior: then uhat is its only point (it always belongs to it) and the
    problem is solved with u~(0) fixed, which an interior-point method cannot do on its own.
    ``drift`` (6,) is added to every predicted step after the first (``-zeta`` with the
    embedding held over the horizon, else 0); ``fz`` carries its effect on the linear cost.
    ``u_ref`` (N, 3) is the input the cost ``||u - u_ref||_R`` pulls towards (0: the paper);
    ``gt`` (3N, 6) the terminal cost's pull towards ``tau(N)`` (0 without one).
    The test works in ``w = Mt dv``: the contraction's tangent cone at uhat is the circular
    cone ``h'w >= fhat ||w||`` about ``h = -Mt^-1 ghat``, the box's tangent cone the
    polyhedral cone ``P`` of the saturated axes, and their interiors meet exactly when the
    projection of ``h`` onto ``P`` is longer than ``fhat``.
    """
    n_h = u_ws.shape[0]
    n_nb = nb.shape[0]
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += a[i, j] * x[j]
        c_out[i] = acc - (zeta[i] if emb else 0.0)
    # free predictions and the warm-start positions used for the tangent half-spaces
    for n in range(n_h):
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += apow[n, i, j] * c_out[j]
            xf_out[n, i] = acc
    dsum = np.zeros(6)
    for n in range(1, n_h):
        nxt = drift.copy()
        for i in range(6):
            for j in range(6):
                nxt[i] += a[i, j] * dsum[j]
        dsum[:] = nxt
        for i in range(6):
            xf_out[n, i] += dsum[i]
    # q = Fc c - Gps ybar - a_i0 Gqs tau(1..N)
    m = 3 * n_h
    for r in range(m):
        acc = 0.0
        for j in range(6):
            acc += fc[r, j] * c_out[j]
            acc += fz[r, j] * drift[j]
        for j in range(3):
            acc -= r_w[r % 3, j] * u_ref[r // 3, j]
        for j in range(6):
            acc -= gt[r, j] * tau_seq[n_h, j]
        for n in range(n_h):
            for i in range(6):
                yb = 0.0
                for jn in range(n_nb):
                    yb += a_nb[jn] * (nb[jn, n, i] + d_nb[jn, i])
                acc -= gps[r, 6 * n + i] * yb
                acc -= a_i0 * gqs[r, 6 * n + i] * tau_seq[n + 1, i]
        q_out[r] = acc / (u_max * hs)
    for jn in range(n_nb):
        for n in range(n_h):
            nn = 0.0
            for i in range(3):
                acc = xf_out[n, i]
                for col in range(m):
                    acc += gam[n, i, col] * u_ws[col // 3, col % 3]
                acc -= nb[jn, n, i]
                nrm_out[jn, n, i] = acc
                nn += acc * acc
            nn = math.sqrt(nn)
            if nn > 1e-9:
                for i in range(3):
                    nrm_out[jn, n, i] /= nn
            else:
                # on top of the neighbour any unit normal gives a sound half-space
                nrm_out[jn, n, 0] = 1.0
                nrm_out[jn, n, 1] = 0.0
                nrm_out[jn, n, 2] = 0.0
    # contraction gradient at uhat
    e = tau_seq[0] - x
    eh = np.empty(6)
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += a[i, j] * e[j]
        for j in range(3):
            acc -= b[i, j] * (u_hat[j] - u_n0[j])
        eh[i] = acc
    qeh = qe @ eh
    for j in range(3):
        acc = 0.0
        for i in range(6):
            acc += b[i, j] * qeh[i]
        ghat_out[j] = -c_s * acc / u_max
    if fhat < 0.0:
        return False  # contraction off
    h = -(mt_inv @ ghat_out)
    # normals of the saturated faces in w coordinates: sign(uhat_a) * row a of Mt^-1
    sat = np.zeros(3, np.int64)
    ns = 0
    nmat = np.zeros((3, 3))
    for ax in range(3):
        if abs(u_hat[ax]) >= u_max * (1.0 - 1e-12):
            sgn = 1.0 if u_hat[ax] > 0.0 else -1.0
            for i in range(3):
                nmat[ns, i] = sgn * mt_inv[ax, i]
            sat[ns] = ax
            ns += 1
    best = -1.0
    best_dist = np.inf
    # enumerate active sets of the (at most three) face constraints
    for mask in range(1 << ns):
        idx = np.empty(3, np.int64)
        na = 0
        for s_ in range(ns):
            if mask & (1 << s_):
                idx[na] = s_
                na += 1
        w = h.copy()
        if na > 0:
            nsub = np.empty((na, 3))
            for r in range(na):
                copy_into(nsub[r], nmat[idx[r]])
            gmat = nsub @ nsub.T
            lam = np.linalg.solve(gmat, nsub @ h)
            w = h - nsub.T @ lam
        feasible = True
        for s_ in range(ns):
            if nmat[s_] @ w > 1e-12 * (1.0 + np.sqrt(h @ h)):
                feasible = False
        if feasible:
            lw = math.sqrt(w @ w)
            dist = math.sqrt((h - w) @ (h - w))
            if dist < best_dist:
                best = lw
                best_dist = dist
    return not (best > fhat * (1.0 + 1e-6) + 1e-9)


@njit(cache=True, error_model="numpy", inline="always")
def _cone_body(gc, hc, mc, cmap, mat, vhat):
    """Rows 1-3 of the cone starting at row ``mc``: ``mat (v0 - vhat)``, as ``h - G v``."""
    for i in range(3):
        acc = 0.0
        for j in range(3):
            gc[mc + 1 + i, cmap[j]] = -mat[i, j]
            acc += mat[i, j] * vhat[j]
        hc[mc + 1 + i] = -acc


@njit(cache=True, error_model="numpy")
def assemble(mode, n_h, ptil, gam, ds, u_max, r_lo, r_hi, reach, mt, lt, fhat, penalty_hat,
             contraction_on, u_hat, q_hat, ghat, xf, nb, nrm, u_ws,
             p_out, q_out, lb, ub, has_lb, has_ub, gl, hl, gc, hc, dims, x0):
    """Fill the cone QP of :mod:`conic_ipm` for one mode; returns (n, ml, mc, nc, box_infeasible).

    Column order of the full problem: ``v`` (3N), ``t``, ``sigma``. ``MODE_FIXED`` drops
    ``v0`` (set to ``uhat / u_max``) and the contraction; ``MODE_HARD`` drops ``sigma``.
    The output arrays are preallocated for the largest case and only their leading parts
    are written.

    ``box_infeasible`` is a certificate that the problem has no solution, found without
    solving: some single safety constraint is out of reach for every input in the box (a
    tangent half-space whose largest value over the box is below R_min + rho, or a distance
    cone whose smallest projection on the free prediction's direction exceeds R_max - rho,
    each by more than 1e-9 m). Under f3 on the net most fallback steps are of this kind, and
    the interior-point method then spent 0.2 ms reaching the same verdict.
    """
    m = 3 * n_h
    n_nb = nb.shape[0]
    vhat = u_hat / u_max
    use_con = contraction_on and mode != MODE_FIXED
    # full-column index -> compressed index (-1 dropped)
    nfull = m + 2
    cmap = np.full(nfull, -1, np.int64)
    k = 0
    start = 3 if mode == MODE_FIXED else 0
    for j in range(start, m):
        cmap[j] = k
        k += 1
    if use_con:
        cmap[m] = k
        k += 1
        if mode == MODE_RELAX:
            cmap[m + 1] = k
            k += 1
    n = k
    for i in range(nfull):
        ci = cmap[i]
        if ci < 0:
            continue
        qi = 0.0
        if i < m:
            qi = q_hat[i]
            if mode == MODE_FIXED:
                for j in range(3):
                    qi += ptil[i, j] * vhat[j]
        elif i == m + 1:
            # the slack enters as sigma_v = penalty_hat sigma: unit cost, so the bound's
            # multiplier is of order one (a raw 1e5-size cost made the iterates diverge)
            qi = 1.0
        q_out[ci] = qi
        for jj in range(nfull):
            cj = cmap[jj]
            if cj < 0:
                continue
            p_out[ci, cj] = ptil[i, jj] if (i < m and jj < m) else 0.0
        has_lb[ci] = i < m or i == m + 1
        has_ub[ci] = i < m
        lb[ci] = -1.0 if i < m else 0.0
        ub[ci] = 1.0
        x0[ci] = min(0.9, max(-0.9, u_ws[i // 3, i % 3] / u_max)) if i < m else 0.0
    row = np.empty(nfull)
    box_infeasible = False
    # ---- linear rows: tangent half-spaces of the minimum distance
    ml = 0
    for jn in range(n_nb):
        for nn in range(n_h):
            # g'v with g = -(u_max/ds) nrm' Gam_p[n]; screening by its box minimum
            base = 0.0
            for i in range(3):
                base += nrm[jn, nn, i] * (xf[nn, i] - nb[jn, nn, i])
            l1 = 0.0
            best = base
            for col in range(m):
                acc = 0.0
                for i in range(3):
                    acc += nrm[jn, nn, i] * gam[nn, i, col]
                row[col] = -u_max * acc / ds
                l1 += abs(acc)
                best += u_max * (abs(acc) if cmap[col] >= 0 else acc * vhat[col])
            if best < r_lo[jn] - 1e-9:
                box_infeasible = True
            if base - u_max * l1 - r_lo[jn] >= 1e-9:
                continue
            hval = (base - r_lo[jn]) / ds
            for col in range(m):
                if cmap[col] >= 0:
                    gl[ml, cmap[col]] = row[col]
                else:
                    hval -= row[col] * vhat[col]
            for col in range(m, nfull):
                if cmap[col] >= 0:
                    gl[ml, cmap[col]] = 0.0
            hl[ml] = hval
            ml += 1
    # ---- cones
    mc = 0
    nc = 0
    for jn in range(n_nb):
        for nn in range(n_h):
            dd = 0.0
            for i in range(3):
                dd += (xf[nn, i] - nb[jn, nn, i]) ** 2
            dist = math.sqrt(dd)
            if dist + reach[nn] <= r_hi[jn] - 1e-9:
                continue
            if dist > 0.0:
                # ||p - p_j|| >= d'(p - p_j) for the unit d along the free prediction
                nearest = dist
                for col in range(m):
                    acc = 0.0
                    for i in range(3):
                        acc += (xf[nn, i] - nb[jn, nn, i]) / dist * gam[nn, i, col]
                    nearest -= u_max * (abs(acc) if cmap[col] >= 0 else -acc * vhat[col])
                if nearest > r_hi[jn] + 1e-9:
                    box_infeasible = True
            # (R_hi, p_j - p) / ds with p = xf + u_max Gam_p v
            for col in range(nfull):
                if cmap[col] >= 0:
                    gc[mc, cmap[col]] = 0.0
            hc[mc] = r_hi[jn] / ds
            for i in range(3):
                hval = (nb[jn, nn, i] - xf[nn, i]) / ds
                for col in range(nfull):
                    gv = u_max * gam[nn, i, col] / ds if col < m else 0.0
                    if cmap[col] >= 0:
                        gc[mc + 1 + i, cmap[col]] = gv
                    else:
                        hval -= gv * vhat[col] if col < 3 else 0.0
                hc[mc + 1 + i] = hval
            dims[nc] = 4
            nc += 1
            mc += 4
    if use_con:
        # norm cone (t, Mt (v0 - vhat))
        for r in range(_NORM_DIM):
            for col in range(nfull):
                if cmap[col] >= 0:
                    gc[mc + r, cmap[col]] = 0.0
        gc[mc, cmap[m]] = -1.0
        hc[mc] = 0.0
        _cone_body(gc, hc, mc, cmap, mt, vhat)
        dims[nc] = _NORM_DIM
        nc += 1
        mc += _NORM_DIM
        # rotated quadratic cone: ||Lt dv||^2 <= 2 y, y = sigma - ghat'dv - fhat t
        for r in range(_QUAD_DIM):
            for col in range(nfull):
                if cmap[col] >= 0:
                    gc[mc + r, cmap[col]] = 0.0
        gv = 0.0
        for j in range(3):
            gv += ghat[j] * vhat[j]
        for sgn_row, const in ((0, 1.0), (4, -1.0)):
            for j in range(3):
                gc[mc + sgn_row, cmap[j]] = ghat[j] * SQRT_HALF
            gc[mc + sgn_row, cmap[m]] = fhat * SQRT_HALF
            if mode == MODE_RELAX:
                gc[mc + sgn_row, cmap[m + 1]] = -SQRT_HALF / penalty_hat
            hc[mc + sgn_row] = (const + gv) * SQRT_HALF
        _cone_body(gc, hc, mc, cmap, lt, vhat)
        dims[nc] = _QUAD_DIM
        nc += 1
        mc += _QUAD_DIM
    return n, ml, mc, nc, box_infeasible


@njit(cache=True, error_model="numpy")
def evaluate(u_seq, a, b, c, apow, gam, p_w, q_w, r_w, a_i0, a_nb, d_nb, tau_seq, nb, u_max,
             r_lo, r_hi, qe, c_s, fbar_eff, contraction_on, x, u_hat, u_n0, u_ref, drift, term,
             x_pred, flags_min, flags_max, out):
    """Prediction, cost and every constraint of a plan, checked on the true constraints.

    ``out`` receives ``[J, f_l, box excess, min-distance deficit, max-distance excess,
    scaled contraction excess]``; ``x_pred`` the prediction; the flags mark neighbours whose
    distance is within 1e-6 m of a bound, or beyond it, at some step. ``f_l`` is the SPEC 7 value of the
    first input (nan when the contraction is off); the scaled excess is ``max(0, c_s f_l)``.
    ``u_ref`` and ``drift`` as in :func:`prepare`; ``term`` (6, 6) is the terminal weight
    ``Pf - W`` on ``x~(N) - tau(N)`` (zeros without a terminal cost).
    """
    n_h = u_seq.shape[0]
    n_nb = nb.shape[0]
    xn = c.copy()
    for i in range(6):
        for j in range(3):
            xn[i] += b[i, j] * u_seq[0, j]
    jcost = 0.0
    box = 0.0
    dmin = 0.0
    dmax = 0.0
    for jn in range(n_nb):
        flags_min[jn] = False
        flags_max[jn] = False
    for n in range(n_h):
        if n > 0:
            model_step(a, b, x_pred[n - 1], u_seq[n], xn)
            for i in range(6):
                xn[i] += drift[i]
        copy_into(x_pred[n], xn)
        for j in range(3):
            box = max(box, abs(u_seq[n, j]) - u_max)
        du = u_seq[n] - u_ref[n]
        ru = r_w @ du
        jcost += du @ ru
        if a_i0 != 0.0:
            dv = xn - tau_seq[n + 1]
            jcost += a_i0 * (dv @ (q_w @ dv))
        for jn in range(n_nb):
            dv = xn - nb[jn, n] - d_nb[jn]
            jcost += a_nb[jn] * (dv @ (p_w @ dv))
            dist = math.sqrt((xn[0] - nb[jn, n, 0]) ** 2 + (xn[1] - nb[jn, n, 1]) ** 2
                             + (xn[2] - nb[jn, n, 2]) ** 2)
            dmin = max(dmin, r_lo[jn] - dist)
            dmax = max(dmax, dist - r_hi[jn])
            if dist - r_lo[jn] <= 1e-6:
                flags_min[jn] = True
            if r_hi[jn] - dist <= 1e-6:
                flags_max[jn] = True
    # terminal cost ||x~(N) - tau(N)||^2_{Pf - W}
    for i in range(6):
        for j in range(6):
            jcost += (xn[i] - tau_seq[n_h, i]) * term[i, j] * (xn[j] - tau_seq[n_h, j])
    out[0] = jcost
    if contraction_on:
        e = tau_seq[0] - x
        ae = a @ e
        eu = ae - b @ (u_seq[0] - u_n0)
        eh = ae - b @ (u_hat - u_n0)
        de = eu - eh
        bq = b.T @ (qe @ de)
        fl = 0.5 * (eu @ (qe @ eu)) - 0.5 * (eh @ (qe @ eh)) + fbar_eff * math.sqrt(bq @ bq)
        out[1] = fl
        out[5] = max(0.0, c_s * fl)
    else:
        out[1] = np.nan
        out[5] = 0.0
    out[2] = max(box, 0.0)
    out[3] = dmin
    out[4] = dmax


# ----------------------------------------------------------------------------- packed driver
# Calling a compiled function costs a fraction of a microsecond per array argument; the
# step functions above take some thirty each. The driver below takes the constants packed
# in one float array (offsets in the int array) so that a whole step is one cheap call.

#: the scalars block of the packed array, in order
PACK_SCALARS = ("a_i0", "u_max", "hs", "c_s", "fhat", "ds", "penalty_hat", "fbar_eff", "tol", "embedding",
                "embedding_horizon", "input_deviation")
#: order of the constant blocks in the packed array (name, shape as a function of N, n_nb)
PACK_FIELDS = (
    ("a", lambda n, j: (6, 6)), ("b", lambda n, j: (6, 3)), ("apow", lambda n, j: (n + 1, 6, 6)),
    ("gam", lambda n, j: (n, 6, 3 * n)), ("fc", lambda n, j: (3 * n, 6)),
    ("gps", lambda n, j: (3 * n, 6 * n)), ("gqs", lambda n, j: (3 * n, 6 * n)),
    ("ptil", lambda n, j: (3 * n, 3 * n)), ("qe", lambda n, j: (6, 6)), ("mt", lambda n, j: (3, 3)),
    ("lt", lambda n, j: (3, 3)), ("mt_inv", lambda n, j: (3, 3)), ("a_nb", lambda n, j: (j,)),
    ("d_nb", lambda n, j: (j, 6)), ("r_lo", lambda n, j: (j,)), ("r_hi", lambda n, j: (j,)),
    ("reach", lambda n, j: (n,)), ("p_w", lambda n, j: (6, 6)), ("q_w", lambda n, j: (6, 6)),
    ("r_w", lambda n, j: (3, 3)),
    ("scalars", lambda n, j: (len(PACK_SCALARS),)), ("k_gain", lambda n, j: (3, 6)),
    ("fz", lambda n, j: (3 * n, 6)), ("term", lambda n, j: (6, 6)), ("gt", lambda n, j: (3 * n, 6)),
    ("bpinv", lambda n, j: (3, 6)),
)
#: the leading entries of the int array; the start offset of each block follows them
PACK_INTS = ("n_h", "n_nb", "contraction_on", "relax", "max_iter")
# Named positions in the declarations above: numba freezes module-level ints as
# compile-time constants, and tests/unit/test_dlmpc.py checks each name against its
# declaration, so a reordered declaration cannot be unpacked silently in the old order.
(BLK_A, BLK_B, BLK_APOW, BLK_GAM, BLK_FC, BLK_GPS, BLK_GQS, BLK_PTIL, BLK_QE, BLK_MT, BLK_LT, BLK_MT_INV,
 BLK_A_NB, BLK_D_NB, BLK_R_LO, BLK_R_HI, BLK_REACH, BLK_P_W, BLK_Q_W, BLK_R_W, BLK_SCALARS, BLK_K_GAIN,
 BLK_FZ, BLK_TERM, BLK_GT, BLK_BPINV) = range(len(PACK_FIELDS))
(SC_A_I0, SC_U_MAX, SC_HS, SC_C_S, SC_FHAT, SC_DS, SC_PENALTY_HAT, SC_FBAR_EFF, SC_TOL, SC_EMBEDDING,
 SC_EMBEDDING_HORIZON, SC_INPUT_DEVIATION) = range(len(PACK_SCALARS))
(IN_N_H, IN_N_NB, IN_CONTRACTION_ON, IN_RELAX, IN_MAX_ITER) = range(len(PACK_INTS))
_N_INTS = len(PACK_INTS)

PATH_OPTIMAL, PATH_RELAXED, PATH_AUXILIARY = 0, 1, 2


def pack_constants(blocks: dict, scalars: dict, ints: dict) -> tuple[np.ndarray, np.ndarray]:
    """Pack named constant arrays (:data:`PACK_FIELDS`), scalars (:data:`PACK_SCALARS`) and
    ints (:data:`PACK_INTS`) into one float and one int array."""
    n_h, n_nb = ints["n_h"], ints["n_nb"]
    blocks = dict(blocks, scalars=[scalars[name] for name in PACK_SCALARS])
    offsets, parts, pos = [], [], 0
    for name, shape_fn in PACK_FIELDS:
        arr = np.ascontiguousarray(blocks[name], dtype=float)
        shape = shape_fn(n_h, n_nb)
        if arr.shape != shape:
            raise ValueError(f"packed block {name} has shape {arr.shape}, expected {shape}")
        offsets.append(pos)
        parts.append(arr.reshape(-1))
        pos += arr.size
    offsets.append(pos)
    cpack = np.concatenate(parts) if parts else np.zeros(0)
    ipack = np.array([int(ints[name]) for name in PACK_INTS] + offsets, dtype=np.int64)
    return cpack, ipack


# inlined: as a function of its own numba compiled (and cached) it once per block index
@njit(cache=True, error_model="numpy", inline="always")
def _blk(cpack, ipack, idx):
    return cpack[ipack[_N_INTS + idx]:ipack[_N_INTS + 1 + idx]]


# ----------------------------------------------------------------------------- step sequence
# The per-agent step sequence of every back-end (SPEC 7): which modes are tried in which
# order, and what each verified attempt decides. fast_step (the compiled ipm step) and
# DLMPCController's loop over a back-end's solve() both run these two functions.

#: at most this many modes are tried in one step
MAX_MODES = 3
#: what a verified attempt decides: try the next mode, accept it as the optimum, keep it
#: as the relaxed answer while the next modes are tried, or stop (nothing else can help)
NEXT, ACCEPT, KEEP_RELAXED, STOP = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def first_modes(contraction_on, forced, relax, modes):
    """Fill ``modes`` (:data:`MAX_MODES`,) with the modes to try, in order, -1 after the last.

    Relaxed first when the contraction may be relaxed: by the exactness of its L1 penalty
    its solution is the hard problem's whenever the slack comes out zero, so a feasible
    step costs one solve. Fixed-u0 first when the contraction and the box leave uhat as the
    only first input (``forced``), and after a failed hard solve otherwise (SPEC 7, the
    tip of the cone).
    """
    for i in range(MAX_MODES):
        modes[i] = -1
    if not contraction_on:
        modes[0] = MODE_HARD
    elif forced:
        modes[0] = MODE_FIXED
        if relax:
            modes[1] = MODE_RELAX
    elif relax:
        modes[0] = MODE_RELAX
        modes[1] = MODE_HARD
        modes[2] = MODE_FIXED
    else:
        modes[0] = MODE_HARD
        modes[1] = MODE_FIXED


@njit(cache=True, error_model="numpy")
def decide(mode, safe, feasible):
    """What a solved and checked attempt of ``mode`` decides (:data:`NEXT` ...).

    ``safe``: converged, box and distances met; ``feasible``: that and the contraction.
    A feasible relaxed attempt has zero slack and is the hard optimum. A relaxed attempt
    that is not safe means that safety itself is infeasible (or the solve failed), which
    no other mode can mend; a safe one is the answer unless a later mode is feasible.
    """
    if feasible:
        return ACCEPT
    if mode == MODE_RELAX:
        return KEEP_RELAXED if safe else STOP
    return NEXT


@njit(cache=True, error_model="numpy")
def step_references(horizon, deviation, zeta, u_n_seq, bpinv, u_ref, drift):
    """The drift of the prediction and the input the cost pulls towards, at one step.

    ``horizon``: the disturbance estimate ``-zeta`` is held over every predicted step
    (offset-free MPC, Pannocchia and Rawlings 2003), so ``drift = -zeta``; ``deviation``:
    ``u_ref = u_n``, plus ``pinv(B) zeta`` (the input cancelling the estimate) with
    ``horizon``. Zeros otherwise, which leaves the paper's problem exactly as it was.
    """
    for i in range(6):
        drift[i] = -zeta[i] if horizon else 0.0
    for n in range(u_ref.shape[0]):
        for j in range(3):
            v = 0.0
            if deviation:
                v = u_n_seq[n, j]
                if horizon:
                    for i in range(6):
                        v += bpinv[j, i] * zeta[i]
            u_ref[n, j] = v


@njit(cache=True, error_model="numpy")
def check_tolerances(metrics, u_max, tol_box, tol_dist, tol_con):
    """(safe, feasible) of a checked plan: box and distances; and the contraction too."""
    safe = metrics[2] <= tol_box * u_max and metrics[3] <= tol_dist and metrics[4] <= tol_dist
    return safe, safe and metrics[5] <= tol_con * u_max * u_max


@njit(cache=True, error_model="numpy", nogil=True)
def fast_step(cpack, ipack, tols, x, u_hat, zeta, tau_seq, u_n_seq, nb, u_ws, out_u, out_x,
              out_metrics, out_min, out_max, log):
    """One step of the ``ipm`` back-end (the sequence of :func:`first_modes` and
    :func:`decide`, each mode assembled, solved and checked) in one compiled call.

    ``log`` (8,) receives the modes tried and their solver codes as pairs
    ``mode * 10 + code`` (-1 unused); returns ``(path, iterations, forced)``. On
    ``PATH_AUXILIARY`` the outputs hold the auxiliary candidate (SPEC 7's fallback), checked.
    """
    n_h = ipack[IN_N_H]
    n_nb = ipack[IN_N_NB]
    c_on = ipack[IN_CONTRACTION_ON] != 0
    relax = ipack[IN_RELAX] != 0
    max_iter = ipack[IN_MAX_ITER]
    a = _blk(cpack, ipack, BLK_A).reshape(6, 6)
    b = _blk(cpack, ipack, BLK_B).reshape(6, 3)
    apow = _blk(cpack, ipack, BLK_APOW).reshape(n_h + 1, 6, 6)
    gam = _blk(cpack, ipack, BLK_GAM).reshape(n_h, 6, 3 * n_h)
    fc = _blk(cpack, ipack, BLK_FC).reshape(3 * n_h, 6)
    gps = _blk(cpack, ipack, BLK_GPS).reshape(3 * n_h, 6 * n_h)
    gqs = _blk(cpack, ipack, BLK_GQS).reshape(3 * n_h, 6 * n_h)
    ptil = _blk(cpack, ipack, BLK_PTIL).reshape(3 * n_h, 3 * n_h)
    qe = _blk(cpack, ipack, BLK_QE).reshape(6, 6)
    mt = _blk(cpack, ipack, BLK_MT).reshape(3, 3)
    lt = _blk(cpack, ipack, BLK_LT).reshape(3, 3)
    mt_inv = _blk(cpack, ipack, BLK_MT_INV).reshape(3, 3)
    a_nb = _blk(cpack, ipack, BLK_A_NB)
    d_nb = _blk(cpack, ipack, BLK_D_NB).reshape(n_nb, 6)
    r_lo = _blk(cpack, ipack, BLK_R_LO)
    r_hi = _blk(cpack, ipack, BLK_R_HI)
    reach = _blk(cpack, ipack, BLK_REACH)
    p_w = _blk(cpack, ipack, BLK_P_W).reshape(6, 6)
    q_w = _blk(cpack, ipack, BLK_Q_W).reshape(6, 6)
    r_w = _blk(cpack, ipack, BLK_R_W).reshape(3, 3)
    sc = _blk(cpack, ipack, BLK_SCALARS)
    a_i0, u_max, hs, c_s, fhat = sc[SC_A_I0], sc[SC_U_MAX], sc[SC_HS], sc[SC_C_S], sc[SC_FHAT]
    ds, pen, fbar_eff, tol = sc[SC_DS], sc[SC_PENALTY_HAT], sc[SC_FBAR_EFF], sc[SC_TOL]
    emb = sc[SC_EMBEDDING] != 0.0
    k_gain = _blk(cpack, ipack, BLK_K_GAIN).reshape(3, 6)
    fz = _blk(cpack, ipack, BLK_FZ).reshape(3 * n_h, 6)
    term = _blk(cpack, ipack, BLK_TERM).reshape(6, 6)
    gt = _blk(cpack, ipack, BLK_GT).reshape(3 * n_h, 6)
    u_ref = np.empty((n_h, 3))
    drift = np.empty(6)
    step_references(sc[SC_EMBEDDING_HORIZON] != 0.0, sc[SC_INPUT_DEVIATION] != 0.0, zeta, u_n_seq,
                    _blk(cpack, ipack, BLK_BPINV).reshape(3, 6), u_ref, drift)
    c = np.empty(6)
    q_hat = np.empty(3 * n_h)
    ghat = np.empty(3)
    xf = np.empty((n_h, 6))
    nrm = np.empty((n_nb, n_h, 3))
    forced = prepare(a, b, apow, gam, fc, gps, gqs, a_i0, a_nb, d_nb, u_max, hs, qe, c_s, mt_inv,
                     fhat, emb, x, u_hat, zeta, tau_seq, u_n_seq[0], nb, u_ws, fz, gt, r_w, u_ref, drift,
                     c, q_hat, ghat, xf, nrm)
    for i in range(log.shape[0]):
        log[i] = -1
    total = 0
    n_log = 0
    # the relaxed attempt is kept aside while the hard and fixed ones are tried
    keep_u = np.empty((n_h, 3))
    keep_x = np.empty((n_h, 6))
    keep_m = np.empty(6)
    keep_min = np.zeros(n_nb, np.bool_)
    keep_max = np.zeros(n_nb, np.bool_)
    have_relaxed = False
    modes = np.empty(MAX_MODES, np.int64)
    first_modes(c_on, forced, relax, modes)
    m = 3 * n_h
    nfull = m + 2
    for step in range(MAX_MODES):
        mode = modes[step]
        if mode < 0:
            break
        # one attempt: assemble the mode's cone program, solve it, check the plan
        p_out = np.zeros((nfull, nfull))
        q_out = np.zeros(nfull)
        lb = np.zeros(nfull)
        ub = np.zeros(nfull)
        hlb = np.zeros(nfull, np.bool_)
        hub = np.zeros(nfull, np.bool_)
        x0 = np.zeros(nfull)
        gl = np.zeros((max(n_nb * n_h, 1), nfull))
        hl = np.zeros(max(n_nb * n_h, 1))
        gc = np.zeros((4 * n_nb * n_h + 9, nfull))
        hc = np.zeros(4 * n_nb * n_h + 9)
        dims = np.zeros(n_nb * n_h + 2, np.int64)
        n, ml, mc, nc, box_infeasible = assemble(mode, n_h, ptil, gam, ds, u_max, r_lo, r_hi, reach, mt, lt,
                                                 fhat, pen, c_on, u_hat, q_hat, ghat, xf, nb, nrm, u_ws,
                                                 p_out, q_out, lb, ub, hlb, hub, gl, hl, gc, hc, dims, x0)
        ok = False
        iters = 0
        code = conic_ipm.BOX_INFEASIBLE
        if not box_infeasible:
            xs = np.zeros(n)
            info = np.zeros(3)
            code, iters = conic_ipm.solve(np.ascontiguousarray(p_out[:n, :n]), q_out[:n], lb[:n], ub[:n],
                                          hlb[:n], hub[:n], np.ascontiguousarray(gl[:ml, :n]), hl[:ml],
                                          np.ascontiguousarray(gc[:mc, :n]), hc[:mc], dims[:nc], x0[:n], tol,
                                          max_iter, xs, info)
            # an almost-converged stop is used: the check on the true constraints decides
            ok = code == conic_ipm.CONVERGED or code == conic_ipm.ALMOST
            start = 3 if mode == MODE_FIXED else 0
            for i in range(3):
                out_u[0, i] = u_hat[i]
            for col in range(start, m):
                out_u[col // 3, col % 3] = min(1.0, max(-1.0, xs[col - start])) * u_max
            evaluate(out_u, a, b, c, apow, gam, p_w, q_w, r_w, a_i0, a_nb, d_nb, tau_seq, nb, u_max, r_lo,
                     r_hi, qe, c_s, fbar_eff, c_on, x, u_hat, u_n_seq[0], u_ref, drift, term, out_x, out_min,
                     out_max, out_metrics)
        total += iters
        if n_log < log.shape[0]:
            log[n_log] = mode * 10 + code
            n_log += 1
        safe, feas = check_tolerances(out_metrics, u_max, tols[0], tols[1], tols[2])
        verdict = decide(mode, ok and safe, ok and feas)
        if verdict == ACCEPT:
            return PATH_OPTIMAL, total, forced
        if verdict == STOP:
            break
        if verdict == KEEP_RELAXED:
            have_relaxed = True
            copy_into(keep_u, out_u)
            copy_into(keep_x, out_x)
            copy_into(keep_m, out_metrics)
            copy_into(keep_min, out_min)
            copy_into(keep_max, out_max)
    if have_relaxed:
        copy_into(out_u, keep_u)
        copy_into(out_x, keep_x)
        copy_into(out_metrics, keep_m)
        copy_into(out_min, keep_min)
        copy_into(out_max, keep_max)
        return PATH_RELAXED, total, forced
    rollout_into(a, b, k_gain, u_max, x, u_hat, zeta, tau_seq, u_n_seq, emb, drift, out_u, out_x)
    evaluate(out_u, a, b, c, apow, gam, p_w, q_w, r_w, a_i0, a_nb, d_nb, tau_seq, nb, u_max, r_lo, r_hi,
             qe, c_s, fbar_eff, c_on, x, u_hat, u_n_seq[0], u_ref, drift, term, out_x, out_min, out_max,
             out_metrics)
    return PATH_AUXILIARY, total, forced


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
