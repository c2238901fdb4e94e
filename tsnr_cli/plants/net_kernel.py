"""Compiled kernel of the lumped-mass plant: point bodies joined by tension-only elements.

The kernel knows nothing about nets: it integrates any set of bodies (positions, velocities,
inverse masses; an inverse mass of 0 pins a body) connected by Kelvin-Voigt elements
(end indices, rest length, stiffness, damping), all under the Hill-frame dynamics of SPEC 1.
A subset of bodies, the *actuated* ones (the spacecraft), also receives a held acceleration
(control input plus the held disturbance) and the continuous disturbance of SPEC 4
(:func:`tsnr_cli.model.disturbances.accel_from_phasors`), evaluated at every sub-step with the
current velocities; its trigonometric terms start exact at the beginning of each call and
advance by angle addition (:func:`tsnr_cli.model.disturbances.rotate_phasors`), not by calls of
sin and cos, which took a third of the time of a run under f3.

Integrator (one sub-step of length h, state x, v, the acceleration a and the acceleration
a_prev of the sub-step before carried along)::

    v_half = v + h/2 a
    x'     = x + h v_half
    v_pred = v_half + h/4 (a + a_prev)   (predictor for velocity-dependent terms)
    a'     = acc(t + h, x', v_pred)
    v'     = v_half + h/2 a'

For position-only forces this is velocity Verlet (symplectic, second order). The damping
forces, the Coriolis terms and the state-dependent disturbance need a velocity at the end
of the sub-step; ``v_pred`` differs from ``v'`` by O(h^2), so the local error stays O(h^3)
and the method stays second order (using ``v_half`` alone would make it first order).
Averaging the last two accelerations in the predictor, instead of taking ``v + h a``,
keeps the damped modes stable up to the limit of central differences with lagged damping,
21 % more than ``v + h a`` allows at the damping of the paper's net, see
:func:`critical_hw`. The history a call continues from, ``a_prev`` and the predicted
velocity the last forces were evaluated with, goes in and out through ``acc_prev`` and
``vel_pred``, so that a sequence of calls takes exactly the sub-steps of one long call;
with ``restart`` it is unknown, and the first sub-step takes ``a_prev = a`` and the
velocity itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tsnr_cli.model.disturbances import accel_from_phasors, rotate_phasors, start_phasors
from tsnr_cli.kernel_cache import drop_if_stale
from tsnr_cli.kernel_helpers import copy_into


def critical_hw(xi: float) -> float:
    """Largest stable ``h * omega`` of the integrator for a damped linear oscillator.

    For ``q'' = -omega^2 q - 2 xi omega q'`` the one-step map of the scheme in the module
    docstring (state ``q, v, a, a_prev``) has spectral radius <= 1 exactly when
    ``h omega <= 2 (sqrt(1 + xi^2) - xi)``, the limit of central differences with the
    damping evaluated at the lagged half-step velocity, but at second order. At ``xi = 0``
    this is the leapfrog limit 2. ``tests/unit/test_net_kernel.py`` checks it against the
    eigenvalues of the scheme's one-step map for xi from 0 to 1.5 and against a run just
    above the limit.

    Parameters
    ----------
    xi : float
        Damping ratio of the mode (>= 0).

    Returns
    -------
    float
        Critical ``h * omega``.
    """
    return 2.0 * (math.sqrt(1.0 + xi * xi) - xi)


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def accelerations(pos, vel, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                  has_cont, comps, plan, vel_act, cont_act, frc, acc, f_act):
    """Accelerations of all bodies for ``pos``, ``vel`` (written into ``acc``), the
    continuous disturbance's time terms given by the phasor ``plan`` of the time.

    ``free`` is 1.0 for a free body and 0.0 for a pinned one (inverse mass 0), which then
    does not move, not even under the Hill terms. ``ea``, ``eb`` are unsigned so that the
    compiled indexing needs no negative-index wrap-around (about a quarter of the cost).
    Side outputs: ``frc`` (n, 3) the element force on every body, ``f_act`` (n_act, 3) the
    element force on each actuated body, ``cont_act`` (n_act, 3) the continuous disturbance
    acceleration on each actuated body. Element e pulls its end ``ea[e]`` towards ``eb[e]``
    and vice versa with ``s = max(0, k (l - l0) + c ldot)`` when ``l > l0``, else 0: a cable
    neither pushes when slack nor is pushed by its own damper while it shortens quickly.
    """
    n = pos.shape[0]
    for i in range(n):
        frc[i, 0] = 0.0
        frc[i, 1] = 0.0
        frc[i, 2] = 0.0
    for e in range(ea.shape[0]):
        a = ea[e]
        b = eb[e]
        dx = pos[b, 0] - pos[a, 0]
        dy = pos[b, 1] - pos[a, 1]
        dz = pos[b, 2] - pos[a, 2]
        ln = math.sqrt(dx * dx + dy * dy + dz * dz)
        # selects instead of branches: whether an element is taut changes from sub-step to
        # sub-step in a towed net, and mispredicted branches cost more than the arithmetic
        inv_l = 1.0 / ln if ln > 0.0 else 0.0
        stretch = ln - l0[e]
        ldot = ((vel[b, 0] - vel[a, 0]) * dx + (vel[b, 1] - vel[a, 1]) * dy
                + (vel[b, 2] - vel[a, 2]) * dz) * inv_l
        s = k[e] * stretch + c[e] * ldot
        s = s if stretch > 0.0 else 0.0
        s = s if s > 0.0 else 0.0
        g = s * inv_l
        fx = g * dx
        fy = g * dy
        fz = g * dz
        frc[a, 0] += fx
        frc[a, 1] += fy
        frc[a, 2] += fz
        frc[b, 0] -= fx
        frc[b, 1] -= fy
        frc[b, 2] -= fz
    w2 = w0 * w0
    for i in range(n):
        inv_m = inv_mass[i]
        fr = free[i]
        acc[i, 0] = frc[i, 0] * inv_m + fr * (3.0 * w2 * pos[i, 0] + 2.0 * w0 * vel[i, 1])
        acc[i, 1] = frc[i, 1] * inv_m - fr * (2.0 * w0 * vel[i, 0])
        acc[i, 2] = frc[i, 2] * inv_m - fr * (w2 * pos[i, 2])
    n_act = act_idx.shape[0]
    for j in range(n_act):
        b = act_idx[j]
        for d in range(3):
            vel_act[j, d] = vel[b, d]
            cont_act[j, d] = 0.0
    if has_cont:
        accel_from_phasors(vel_act, comps, plan, cont_act)
    for j in range(n_act):
        b = act_idx[j]
        for d in range(3):
            acc[b, d] += act_scale[j] * (ext[j, d] + cont_act[j, d])
            f_act[j, d] = frc[b, d]


@njit(cache=True, error_model="numpy", nogil=True, fastmath={"contract"})
def advance(t0, h, nsub, pos, vel, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
            has_cont, terms, comps, acc_prev, vel_pred, restart, f_act_avg, cont_avg):
    """Integrate ``nsub`` sub-steps of length ``h`` from ``t0``, ``ext`` held (ZOH).

    ``pos`` and ``vel`` (n, 3) are updated in place, and so is the history the next call
    continues from (see the module docstring): ``acc_prev`` (n, 3), the acceleration at the
    start of the last sub-step, and ``vel_pred`` (n, 3), the predicted velocity the forces
    at the end of the call were evaluated with. With ``restart`` neither is read: the call
    starts a history (``vel_pred = vel``, ``a_prev = a``).
    ``f_act_avg`` and ``cont_avg`` (n_act, 3) receive the time averages over the call of the
    element force on, and the continuous disturbance acceleration of, the actuated bodies,
    with the trapezoidal weights the velocity update uses, so that for every body
    ``v_end - v_start = sum over sub-steps of h (a_n + a_n+1) / 2`` holds with these
    averages exactly (up to round-off).

    The acceleration at ``t0`` is recomputed from the state passed in, so that a changed
    held input takes effect at the start of the call; continuing a history, its velocity
    argument is ``vel_pred``, so that calls in sequence take exactly the sub-steps of one
    long call (and its stability limit, which recomputing with ``vel`` would lower).
    """
    n = pos.shape[0]
    n_act = act_idx.shape[0]
    acc = np.empty((n, 3))
    frc = np.empty((n, 3))
    vp = np.empty((n, 3))
    vel_act = np.empty((n_act, 3))
    cont_act = np.empty((n_act, 3))
    f_act = np.empty((n_act, 3))
    plan = start_phasors(t0, h, terms, comps, n_act)
    if restart:
        copy_into(vel_pred, vel)
    accelerations(pos, vel_pred, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                  has_cont, comps, plan, vel_act, cont_act, frc, acc, f_act)
    if restart:
        copy_into(acc_prev, acc)
    for j in range(n_act):
        for d in range(3):
            f_act_avg[j, d] = 0.5 * f_act[j, d]
            cont_avg[j, d] = 0.5 * cont_act[j, d]
    hh = 0.5 * h
    hq = 0.25 * h
    for s in range(nsub):
        for i in range(n):
            for d in range(3):
                a = acc[i, d]
                v_half = vel[i, d] + hh * a
                vel[i, d] = v_half
                pos[i, d] += h * v_half
                vp[i, d] = v_half + hq * (a + acc_prev[i, d])
                acc_prev[i, d] = a
        rotate_phasors(plan)
        accelerations(pos, vp, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                      has_cont, comps, plan, vel_act, cont_act, frc, acc, f_act)
        for i in range(n):
            for d in range(3):
                vel[i, d] += hh * acc[i, d]
        # trapezoid: inner sub-step ends count twice, the two ends of the call once
        wgt = 0.5 if s == nsub - 1 else 1.0
        for j in range(n_act):
            for d in range(3):
                f_act_avg[j, d] += wgt * f_act[j, d]
                cont_avg[j, d] += wgt * cont_act[j, d]
    if nsub > 0:
        copy_into(vel_pred, vp)
    inv_n = 1.0 / nsub
    for j in range(n_act):
        for d in range(3):
            f_act_avg[j, d] *= inv_n
            cont_avg[j, d] *= inv_n


@njit(cache=True)
def element_state(pos, vel, ea, eb, l0, k, c, tension, strain_energy):
    """Tension [N] (written into ``tension``) and strain energy [J] (per element) of the state.

    Uses the same tension-only law as :func:`accelerations` with the velocities given.
    """
    for e in range(ea.shape[0]):
        a = ea[e]
        b = eb[e]
        dx = pos[b, 0] - pos[a, 0]
        dy = pos[b, 1] - pos[a, 1]
        dz = pos[b, 2] - pos[a, 2]
        ln = math.sqrt(dx * dx + dy * dy + dz * dz)
        stretch = ln - l0[e]
        if stretch <= 0.0:
            tension[e] = 0.0
            strain_energy[e] = 0.0
            continue
        ldot = ((vel[b, 0] - vel[a, 0]) * dx + (vel[b, 1] - vel[a, 1]) * dy
                + (vel[b, 2] - vel[a, 2]) * dz) / ln
        s = k[e] * stretch + c[e] * ldot
        tension[e] = s if s > 0.0 else 0.0
        strain_energy[e] = 0.5 * k[e] * stretch * stretch


# ---------------------------------------------------------------------------------------
# structured fast path: a regular grid of bodies plus a few unstructured elements
#
# The paper's net is a regular n x n grid: every grid element joins body ``g0 + j`` to
# ``g0 + j + 1`` (horizontal family, j running over the grid in row-major order, the row
# wrap j = r n + n - 1 being a padding element with k = c = 0) or to ``g0 + j + n``
# (vertical family). With positions and velocities stored as one array per coordinate
# (structure of arrays) the element and node loops then run over contiguous memory without
# index arrays, and the compiler vectorises them; the element forces go to padded arrays
# so that every grid node sums its four neighbours' forces without a branch. The few other
# elements (towing cables) and bodies (spacecraft, inner cable nodes) take the scalar path
# of the generic kernel. The whole call is one compiled loop: nothing is allocated and no
# function is called per sub-step (except the continuous disturbance, when there is one),
# and for each body the second half-kick of one sub-step is fused with the first
# half-kick and drift of the next. The arithmetic is that of :func:`advance`; only the
# summation order of the element forces on a node differs (round-off).


@njit(cache=True, error_model="numpy", inline="always")
def _force_over_length(dx, dy, dz, dvx, dvy, dvz, l0, k, c):
    """Tension-only Kelvin-Voigt force divided by the length: the law and operation order of
    :func:`accelerations`, for an element from end a to end b with ``d = x_b - x_a`` and
    ``dv = v_b - v_a``.
    """
    ln = math.sqrt(dx * dx + dy * dy + dz * dz)
    inv_l = 1.0 / ln if ln > 0.0 else 0.0
    stretch = ln - l0
    ldot = (dvx * dx + dvy * dy + dvz * dz) * inv_l
    s = k * stretch + c * ldot
    s = s if stretch > 0.0 else 0.0
    s = s if s > 0.0 else 0.0
    return s * inv_l


@njit(cache=True, error_model="numpy", inline="always")
def _kick(fin, st, h, n, a, ap, v, p, q):
    """Kick-drift of one coordinate of ``n`` bodies with acceleration ``a`` and the one of
    the sub-step before ``ap`` (see advance_grid); ``ap`` moves on only while a sub-step
    follows (``st``)."""
    hh = 0.5 * h
    hq = 0.25 * h
    for j in range(n):
        u = v[j] + fin * (hh * a[j]) + st * (hh * a[j])
        v[j] = u
        p[j] += st * (h * u)
        q[j] = u + hq * (a[j] + ap[j])
        ap[j] = a[j] if st > 0.0 else ap[j]


# fastmath "contract" only (here and in the generic kernel): products and sums fuse into
# FMAs, each rounded once; nothing is reordered or assumed finite. 7 % of the sub-step
# (median ratio of interleaved runs)
@njit(cache=True, error_model="numpy", boundscheck=False, nogil=True, fastmath={"contract"})
def advance_grid(t0, h, nsub, pos, vel, inv_mass, g0, n_side, l0h, kh, ch, l0v, kv, cv,
                 ea, eb, l0, k, c, extra, pinned, w0, act_scale, ext, has_cont, terms, comps,
                 acc_prev, vel_pred, restart, f_act_avg, cont_avg):
    """:func:`advance` for bodies ``g0 .. g0 + n_side^2 - 1`` forming a regular grid.

    Grid elements are given per family: horizontal ``(l0h, kh, ch)`` of length
    ``n_side^2 - 1`` (element j joins grid nodes j and j + 1; k = c = 0 at the row wraps) and
    vertical ``(l0v, kv, cv)`` of length ``n_side^2 - n_side`` (j and j + n_side). Every other
    element is in ``ea, eb, l0, k, c`` (body indices). ``extra`` lists the bodies off the grid,
    the actuated ones first in their order (``act_scale``, ``ext``, the outputs); ``pinned``
    the grid nodes (0-based in the grid) with inverse mass 0. Same outputs and history
    (``acc_prev``, ``vel_pred``, ``restart``) as :func:`advance`.
    """
    nb = pos.shape[0]
    n_act = act_scale.shape[0]
    n_extra = extra.shape[0]
    n = n_side
    ng = n * n
    nh = ng - 1
    nv = ng - n
    # state, structure of arrays: position p, velocity v (v_half between sub-steps), and
    # predicted velocity q (velocity argument of the forces)
    px, py, pz = pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy()
    vx, vy, vz = vel[:, 0].copy(), vel[:, 1].copy(), vel[:, 2].copy()
    if restart:
        qx, qy, qz = vx.copy(), vy.copy(), vz.copy()
    else:
        qx, qy, qz = vel_pred[:, 0].copy(), vel_pred[:, 1].copy(), vel_pred[:, 2].copy()
    # acceleration of the sub-step before (predictor history)
    apx, apy, apz = acc_prev[:, 0].copy(), acc_prev[:, 1].copy(), acc_prev[:, 2].copy()
    # force on end a of horizontal element j at fh*[1 + j], of vertical element j at fv*[n + j];
    # the zero padding lets node j take fh[j + 1] - fh[j] + fv[j + n] - fv[j] everywhere
    fhx = np.zeros(ng + 1)
    fhy = np.zeros(ng + 1)
    fhz = np.zeros(ng + 1)
    fvx = np.zeros(ng + n)
    fvy = np.zeros(ng + n)
    fvz = np.zeros(ng + n)
    # per-body force of the unstructured elements, zero except while they are summed
    fx = np.zeros(nb)
    fy = np.zeros(nb)
    fz = np.zeros(nb)
    # grid views: a family's end a and end b, and the grid nodes, all indexed from 0
    gpx, gpy, gpz = px[g0:g0 + ng], py[g0:g0 + ng], pz[g0:g0 + ng]
    gvx, gvy, gvz = vx[g0:g0 + ng], vy[g0:g0 + ng], vz[g0:g0 + ng]
    gqx, gqy, gqz = qx[g0:g0 + ng], qy[g0:g0 + ng], qz[g0:g0 + ng]
    gapx, gapy, gapz = apx[g0:g0 + ng], apy[g0:g0 + ng], apz[g0:g0 + ng]
    gim = inv_mass[g0:g0 + ng]
    vbx, vby, vbz = px[g0 + n:g0 + ng], py[g0 + n:g0 + ng], pz[g0 + n:g0 + ng]
    vqx, vqy, vqz = qx[g0 + n:g0 + ng], qy[g0 + n:g0 + ng], qz[g0 + n:g0 + ng]
    fvxn, fvyn, fvzn = fvx[n:], fvy[n:], fvz[n:]
    gax = np.empty(ng)
    gay = np.empty(ng)
    gaz = np.empty(ng)
    eax = np.empty(n_extra)
    eay = np.empty(n_extra)
    eaz = np.empty(n_extra)
    vel_act = np.empty((n_act, 3))
    cont_act = np.zeros((n_act, 3))
    plan = start_phasors(t0, h, terms, comps, n_act)
    w2 = w0 * w0
    hh = 0.5 * h
    for j in range(n_act):
        for d in range(3):
            f_act_avg[j, d] = 0.0
            cont_avg[j, d] = 0.0
    for s in range(nsub + 1):
        # s = 0: accelerations of the state passed in, then the first half-kick and drift;
        # 0 < s < nsub: second half-kick of sub-step s fused with first of s + 1;
        # s = nsub: the last second half-kick only. fin, st in {0, 1}: multiplying is exact
        fin = 0.0 if s == 0 else 1.0
        st = 0.0 if s == nsub else 1.0
        if s > 0:
            rotate_phasors(plan)
        # horizontal family: end b of element j is grid node j + 1 (same arrays, offset 1,
        # which keeps the loop's base pointers few enough to stay in registers)
        for j in range(nh):
            dx = gpx[j + 1] - gpx[j]
            dy = gpy[j + 1] - gpy[j]
            dz = gpz[j + 1] - gpz[j]
            g = _force_over_length(dx, dy, dz, gqx[j + 1] - gqx[j], gqy[j + 1] - gqy[j], gqz[j + 1] - gqz[j],
                                   l0h[j], kh[j], ch[j])
            fhx[j + 1] = g * dx
            fhy[j + 1] = g * dy
            fhz[j + 1] = g * dz
        for j in range(nv):
            dx = vbx[j] - gpx[j]
            dy = vby[j] - gpy[j]
            dz = vbz[j] - gpz[j]
            g = _force_over_length(dx, dy, dz, vqx[j] - gqx[j], vqy[j] - gqy[j], vqz[j] - gqz[j], l0v[j], kv[j], cv[j])
            fvxn[j] = g * dx
            fvyn[j] = g * dy
            fvzn[j] = g * dz
        for e in range(ea.shape[0]):
            a = ea[e]
            b = eb[e]
            dx = px[b] - px[a]
            dy = py[b] - py[a]
            dz = pz[b] - pz[a]
            g = _force_over_length(dx, dy, dz, qx[b] - qx[a], qy[b] - qy[a], qz[b] - qz[a], l0[e], k[e], c[e])
            fx[a] += g * dx
            fy[a] += g * dy
            fz[a] += g * dz
            fx[b] -= g * dx
            fy[b] -= g * dy
            fz[b] -= g * dz
        if has_cont:
            for j in range(n_act):
                b = extra[j]
                vel_act[j, 0] = qx[b]
                vel_act[j, 1] = qy[b]
                vel_act[j, 2] = qz[b]
                cont_act[j, 0] = 0.0
                cont_act[j, 1] = 0.0
                cont_act[j, 2] = 0.0
            accel_from_phasors(vel_act, comps, plan, cont_act)
        # grid nodes, one coordinate per loop: each loop touches few arrays, so the
        # compiler's run-time overlap checks stay within its limit and the loops vectorise
        for j in range(ng):
            gax[j] = ((fhx[j + 1] - fhx[j]) + (fvxn[j] - fvx[j])) * gim[j] + (3.0 * w2 * gpx[j] + 2.0 * w0 * gqy[j])
        for j in range(ng):
            gay[j] = ((fhy[j + 1] - fhy[j]) + (fvyn[j] - fvy[j])) * gim[j] - 2.0 * w0 * gqx[j]
        for j in range(ng):
            gaz[j] = ((fhz[j + 1] - fhz[j]) + (fvzn[j] - fvz[j])) * gim[j] - w2 * gpz[j]
        # the unstructured elements' pull on grid nodes (the cable corners)
        for e in range(ea.shape[0]):
            for b in (ea[e], eb[e]):
                if g0 <= b < g0 + ng:
                    gax[b - g0] += fx[b] * inv_mass[b]
                    gay[b - g0] += fy[b] * inv_mass[b]
                    gaz[b - g0] += fz[b] * inv_mass[b]
        for i in range(pinned.shape[0]):
            gax[pinned[i]] = 0.0
            gay[pinned[i]] = 0.0
            gaz[pinned[i]] = 0.0
        # bodies off the grid; the first n_act take the held and continuous input
        for i in range(n_extra):
            b = extra[i]
            fr = 1.0 if inv_mass[b] > 0.0 else 0.0
            ax = fx[b] * inv_mass[b] + fr * (3.0 * w2 * px[b] + 2.0 * w0 * qy[b])
            ay = fy[b] * inv_mass[b] - fr * (2.0 * w0 * qx[b])
            az = fz[b] * inv_mass[b] - fr * (w2 * pz[b])
            if i < n_act:
                ax += act_scale[i] * (ext[i, 0] + cont_act[i, 0])
                ay += act_scale[i] * (ext[i, 1] + cont_act[i, 1])
                az += act_scale[i] * (ext[i, 2] + cont_act[i, 2])
            eax[i] = ax
            eay[i] = ay
            eaz[i] = az
        if s == 0 and restart:
            for j in range(ng):
                gapx[j] = gax[j]
                gapy[j] = gay[j]
                gapz[j] = gaz[j]
            for i in range(n_extra):
                b = extra[i]
                apx[b] = eax[i]
                apy[b] = eay[i]
                apz[b] = eaz[i]
        if s == nsub:
            # the velocity the last forces were evaluated with: the next call's start
            copy_into(vel_pred[:, 0], qx)
            copy_into(vel_pred[:, 1], qy)
            copy_into(vel_pred[:, 2], qz)
        _kick(fin, st, h, ng, gax, gapx, gvx, gpx, gqx)
        _kick(fin, st, h, ng, gay, gapy, gvy, gpy, gqy)
        _kick(fin, st, h, ng, gaz, gapz, gvz, gpz, gqz)
        hq = 0.25 * h
        for i in range(n_extra):
            b = extra[i]
            ux = vx[b] + fin * (hh * eax[i]) + st * (hh * eax[i])
            uy = vy[b] + fin * (hh * eay[i]) + st * (hh * eay[i])
            uz = vz[b] + fin * (hh * eaz[i]) + st * (hh * eaz[i])
            vx[b] = ux
            vy[b] = uy
            vz[b] = uz
            px[b] += st * (h * ux)
            py[b] += st * (h * uy)
            pz[b] += st * (h * uz)
            qx[b] = ux + hq * (eax[i] + apx[b])
            qy[b] = uy + hq * (eay[i] + apy[b])
            qz[b] = uz + hq * (eaz[i] + apz[b])
            if st > 0.0:
                apx[b] = eax[i]
                apy[b] = eay[i]
                apz[b] = eaz[i]
        # trapezoidal time averages: the two ends of the call count once, inner ends twice
        wgt = 0.5 if (s == 0 or s == nsub) else 1.0
        for j in range(n_act):
            b = extra[j]
            f_act_avg[j, 0] += wgt * fx[b]
            f_act_avg[j, 1] += wgt * fy[b]
            f_act_avg[j, 2] += wgt * fz[b]
            cont_avg[j, 0] += wgt * cont_act[j, 0]
            cont_avg[j, 1] += wgt * cont_act[j, 1]
            cont_avg[j, 2] += wgt * cont_act[j, 2]
        for e in range(ea.shape[0]):
            fx[ea[e]] = 0.0
            fy[ea[e]] = 0.0
            fz[ea[e]] = 0.0
            fx[eb[e]] = 0.0
            fy[eb[e]] = 0.0
            fz[eb[e]] = 0.0
    inv_n = 1.0 / nsub
    for j in range(n_act):
        for d in range(3):
            f_act_avg[j, d] *= inv_n
            cont_avg[j, d] *= inv_n
    for out, cx, cy, cz in ((pos, px, py, pz), (vel, vx, vy, vz), (acc_prev, apx, apy, apz)):
        copy_into(out[:, 0], cx)
        copy_into(out[:, 1], cy)
        copy_into(out[:, 2], cz)


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
