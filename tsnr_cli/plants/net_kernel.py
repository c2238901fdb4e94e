"""Compiled kernel of the lumped-mass plant: point bodies joined by tension-only elements.

The kernel knows nothing about nets: it integrates any set of bodies (positions, velocities,
inverse masses; an inverse mass of 0 pins a body) connected by Kelvin-Voigt elements
(end indices, rest length, stiffness, damping), all under the Hill-frame dynamics of SPEC 1.
A subset of bodies, the *actuated* ones (the spacecraft), also receives a held acceleration
(control input plus the held disturbance) and the continuous disturbance of SPEC 4
(:func:`tsnr_cli.disturbances.continuous_accel`), evaluated at every sub-step with the
current velocities.

Integrator (one sub-step of length h, state x, v and the acceleration a carried along)::

    v_half = v + h/2 a
    x'     = x + h v_half
    v_pred = v_half + h/2 a              (= v + h a, predictor for velocity-dependent terms)
    a'     = acc(t + h, x', v_pred)
    v'     = v_half + h/2 a'

For position-only forces this is velocity Verlet (symplectic, second order). The damping
forces, the Coriolis terms and the state-dependent disturbance need a velocity at the end
of the sub-step; the explicit predictor ``v_pred`` differs from ``v'`` by O(h^2), so the
local error stays O(h^3) and the method stays second order (using ``v_half`` instead would
make it first order). The price is a smaller stability limit for damped modes, see
:func:`critical_hw`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tsnr_cli.disturbances import continuous_accel


def critical_hw(xi: float) -> float:
    """Largest stable ``h * omega`` of the integrator for a damped linear oscillator.

    For ``q'' = -omega^2 q - 2 xi omega q'`` the one-step map of the scheme in the module
    docstring has spectral radius <= 1 exactly when ``h omega <= 2 (sqrt(1 + 4 xi^2) - 2 xi)``:
    the limit of central differences with the damping ratio doubled, because the predicted
    velocity ``v + h a`` overshoots the damping by one step. At ``xi = 0`` this is the
    leapfrog limit 2. ``tests/unit/test_net_kernel.py`` checks it against the eigenvalues
    of the kernel's own one-step map and against a run just above the limit.

    Parameters
    ----------
    xi : float
        Damping ratio of the mode (>= 0).

    Returns
    -------
    float
        Critical ``h * omega``.
    """
    return 2.0 * (math.sqrt(1.0 + 4.0 * xi * xi) - 2.0 * xi)


@njit(cache=True, error_model="numpy")
def accelerations(t, pos, vel, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                  has_cont, terms, comps, vel_act, cont_act, frc, acc, f_act):
    """Accelerations of all bodies at time ``t`` for ``pos``, ``vel`` (written into ``acc``).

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
        im = inv_mass[i]
        fr = free[i]
        acc[i, 0] = frc[i, 0] * im + fr * (3.0 * w2 * pos[i, 0] + 2.0 * w0 * vel[i, 1])
        acc[i, 1] = frc[i, 1] * im - fr * (2.0 * w0 * vel[i, 0])
        acc[i, 2] = frc[i, 2] * im - fr * (w2 * pos[i, 2])
    n_act = act_idx.shape[0]
    for j in range(n_act):
        b = act_idx[j]
        for d in range(3):
            vel_act[j, d] = vel[b, d]
            cont_act[j, d] = 0.0
    if has_cont:
        continuous_accel(t, vel_act, terms, comps, cont_act)
    for j in range(n_act):
        b = act_idx[j]
        for d in range(3):
            acc[b, d] += act_scale[j] * (ext[j, d] + cont_act[j, d])
            f_act[j, d] = frc[b, d]


@njit(cache=True, error_model="numpy")
def advance(t0, h, nsub, pos, vel, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
            has_cont, terms, comps, f_act_avg, cont_avg):
    """Integrate ``nsub`` sub-steps of length ``h`` from ``t0``, ``ext`` held (ZOH).

    ``pos`` and ``vel`` (n, 3) are updated in place. ``f_act_avg`` and ``cont_avg``
    (n_act, 3) receive the time averages over the call of the element force on, and the
    continuous disturbance acceleration of, the actuated bodies, with the trapezoidal
    weights the velocity update uses, so that for every body
    ``v_end - v_start = sum over sub-steps of h (a_n + a_n+1) / 2`` holds with these
    averages exactly (up to round-off).

    The acceleration at ``t0`` is recomputed from the state passed in, so that a changed
    held input takes effect at the start of the call and no stale acceleration survives.
    """
    n = pos.shape[0]
    n_act = act_idx.shape[0]
    acc = np.empty((n, 3))
    frc = np.empty((n, 3))
    vp = np.empty((n, 3))
    vel_act = np.empty((n_act, 3))
    cont_act = np.empty((n_act, 3))
    f_act = np.empty((n_act, 3))
    accelerations(t0, pos, vel, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                  has_cont, terms, comps, vel_act, cont_act, frc, acc, f_act)
    for j in range(n_act):
        for d in range(3):
            f_act_avg[j, d] = 0.5 * f_act[j, d]
            cont_avg[j, d] = 0.5 * cont_act[j, d]
    hh = 0.5 * h
    for s in range(nsub):
        for i in range(n):
            for d in range(3):
                a = acc[i, d]
                v_half = vel[i, d] + hh * a
                vel[i, d] = v_half
                pos[i, d] += h * v_half
                vp[i, d] = v_half + hh * a
        t1 = t0 + (s + 1) * h
        accelerations(t1, pos, vp, inv_mass, free, ea, eb, l0, k, c, w0, act_idx, act_scale, ext,
                      has_cont, terms, comps, vel_act, cont_act, frc, acc, f_act)
        for i in range(n):
            for d in range(3):
                vel[i, d] += hh * acc[i, d]
        # trapezoid: inner sub-step ends count twice, the two ends of the call once
        wgt = 0.5 if s == nsub - 1 else 1.0
        for j in range(n_act):
            for d in range(3):
                f_act_avg[j, d] += wgt * f_act[j, d]
                cont_avg[j, d] += wgt * cont_act[j, d]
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
