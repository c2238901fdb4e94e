"""Environment disturbances f1 / f2 / f3 / constant and their sums (SPEC 4).

A disturbance has two parts:

* a *held* part (f1 random draws, constants), drawn once per control step in Python and
  held over the step;
* a *continuous* part (f2, f3), a function of time and the agent's velocity, described by
  two small numeric tables so that the same code (:func:`accel_from_phasors`, compiled
  with numba) serves the discrete plant and the integrators of the continuous and net
  plants at every sub-step. Its time terms come as phasors (cos and sin of each term's
  argument) in a plan (:func:`start_phasors`): exact at its start, then advanced sub-step
  by sub-step with :func:`rotate_phasors` inside the net plant's kernels.

Term table rows ``[component, axis, amplitude, omega, phase_per_agent, trig]`` contribute
``amplitude * trig(omega t + i phase_per_agent)`` (trig 0 = sin, 1 = cos, i = 1-based agent).
Component table rows ``[state_kind, scale, clip]``: ``state_kind`` 1 adds the f3 velocity
polynomial; the component's sum is clipped to ``+-clip`` and then multiplied by ``scale``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tsnr_cli.kernel_cache import drop_if_stale

PI3 = math.pi / 3.0

# f2 of SPEC section 4: (axis, amplitude, omega, phase_per_agent, trig)
_F2_TERMS = [
    (0, 0.006, 0.5, PI3, 0), (0, 0.002, 1.2, 0.0, 1),
    (1, 0.005, 0.8, PI3, 0), (1, 0.003, 2.0, 0.0, 0),
    (2, 0.007, 0.4, PI3, 1), (2, 0.001, 1.5, 0.0, 0),
]
# per-axis sup-norm of f2 (used for fbar = auto)
F2_AXIS_BOUND = 0.008

# f3 time terms; the constant 0.005 on y is a cosine of zero frequency
_F3_TERMS = [
    (0, 0.005, 1.0, PI3, 0),
    (1, 0.004, 0.5, PI3, 1), (1, 0.005, 0.0, 0.0, 1),
    (2, 0.006, 0.8, PI3, 0),
]


# Every kernel called by other kernels is inlined ("always"): numba compiles a function
# that is called, not inlined, once per process, with the fastmath options of whichever
# caller it compiled for first (numba issue 7168). Called by the net kernels (fastmath
# "contract") and by continuous_accel (none), these two made a net kernel's rounding depend
# on which kernel a process compiled first: a chaotic f3 net run ended up to 0.08 m elsewhere.
@njit(cache=True, inline="always")
def phasors_at(t, terms, re, im):
    """Write ``cos`` and ``sin`` of every term's argument ``omega t + i phase`` at time ``t``
    into ``re``, ``im`` (flat, entry ``(i - 1) * n_terms + r`` for agent ``i``, 1-based in the
    argument, and term row ``r``)."""
    nt = terms.shape[0]
    for i in range(re.shape[0] // max(nt, 1)):
        for r in range(nt):
            arg = terms[r, 3] * t + (i + 1) * terms[r, 4]
            re[i * nt + r] = math.cos(arg)
            im[i * nt + r] = math.sin(arg)


@njit(cache=True, inline="always")
def start_phasors(t0, h, terms, comps, m):
    """The phasor plan of ``m`` agents at ``t0``, which :func:`rotate_phasors` advances by
    sub-steps ``h`` and :func:`accel_from_phasors` evaluates.

    A tuple of flat arrays over the (agent, term) pairs, so that the per-sub-step loops run
    over contiguous memory without branches: ``re``, ``im`` (cos and sin of the argument,
    :func:`phasors_at`), ``wr``, ``wi`` (the rotation by ``h``), ``amp_cos``, ``amp_sin``
    (the term's amplitude on its cos or its sin, the other 0), ``slot`` (where the term adds
    in ``acc``: agent, component, axis) and ``acc`` (scratch, ``m * n_comps * 3``).
    """
    nt = terms.shape[0]
    nc = comps.shape[0]
    n = m * nt
    re = np.empty(n)
    im = np.empty(n)
    phasors_at(t0, terms, re, im)
    wr = np.empty(n)
    wi = np.empty(n)
    amp_cos = np.zeros(n)
    amp_sin = np.zeros(n)
    slot = np.empty(n, dtype=np.int64)
    for i in range(m):
        for r in range(nt):
            k = i * nt + r
            wr[k] = math.cos(terms[r, 3] * h)
            wi[k] = math.sin(terms[r, 3] * h)
            if terms[r, 5] == 0.0:
                amp_sin[k] = terms[r, 2]
            else:
                amp_cos[k] = terms[r, 2]
            slot[k] = (i * nc + int(terms[r, 0])) * 3 + int(terms[r, 1])
    return re, im, wr, wi, amp_cos, amp_sin, slot, np.zeros(m * nc * 3)


@njit(cache=True, inline="always")
def rotate_phasors(plan):
    """Advance the phasors of a plan by one sub-step (angle addition: 4 products instead of
    two calls of sin/cos per term). Over the up to a few thousand sub-steps of one control
    step, after which the integrators start again from :func:`start_phasors`, the
    round-off stays below 1e-12 relative (``tests/unit/test_disturbances.py``)."""
    re, im, wr, wi = plan[0], plan[1], plan[2], plan[3]
    for k in range(re.shape[0]):
        c = re[k]
        s = im[k]
        re[k] = c * wr[k] - s * wi[k]
        im[k] = c * wi[k] + s * wr[k]


@njit(cache=True, inline="always")
def accel_from_phasors(vel, comps, plan, out):
    """Add the continuous disturbance for velocities ``vel`` (M, 3) into ``out``, the time
    terms taken from the phasor plan (:func:`start_phasors`).

    Called at every integration sub-step of the net plant: no allocation, no branch per
    term, and inlined (passing arrays to a call cost 15 % of it).
    """
    re, im, amp_cos, amp_sin, slot, acc = plan[0], plan[1], plan[4], plan[5], plan[6], plan[7]
    m = vel.shape[0]
    nc = comps.shape[0]
    # the f3 velocity polynomial first, then the time terms in table order
    for i in range(m):
        xd, yd, zd = vel[i, 0], vel[i, 1], vel[i, 2]
        for c in range(nc):
            j = (i * nc + c) * 3
            poly = comps[c, 0] == 1.0
            acc[j] = xd * yd if poly else 0.0
            acc[j + 1] = xd * yd * zd if poly else 0.0
            acc[j + 2] = xd + yd * zd if poly else 0.0
    for k in range(re.shape[0]):
        acc[slot[k]] += amp_cos[k] * re[k] + amp_sin[k] * im[k]
    for i in range(m):
        for c in range(nc):
            j = (i * nc + c) * 3
            clip, scale = comps[c, 2], comps[c, 1]
            out[i, 0] += scale * min(max(acc[j], -clip), clip)
            out[i, 1] += scale * min(max(acc[j + 1], -clip), clip)
            out[i, 2] += scale * min(max(acc[j + 2], -clip), clip)


@njit(cache=True)
def continuous_accel(t, vel, terms, comps, out):
    """Add the continuous disturbance at time ``t`` for velocities ``vel`` (M, 3) into ``out``
    (trigonometric terms evaluated exactly)."""
    accel_from_phasors(vel, comps, start_phasors(t, 0.0, terms, comps, vel.shape[0]), out)


class Disturbance:
    """Environment disturbance for M agents, built by :func:`build_disturbance`.

    Parameters
    ----------
    n_agents : int
    terms, comps : ndarray
        The continuous part's tables (see module docstring).
    random_amplitude : float
        Half-width of the f1 uniform draws [m/s^2]; 0 for none.
    constant : ndarray, shape (M, 3)
        Constant acceleration added every step [m/s^2].
    seed : int
    fbar : float
        Design bound on ``||f||_2`` that the scenario's own components guarantee [m/s^2].
    """

    def __init__(self, n_agents, terms, comps, random_amplitude, constant, seed, fbar):
        self.n_agents = n_agents
        self.terms = np.ascontiguousarray(terms, dtype=float).reshape(-1, 6)
        self.comps = np.ascontiguousarray(comps, dtype=float).reshape(-1, 3)
        self.random_amplitude = float(random_amplitude)
        self.constant = np.broadcast_to(np.asarray(constant, dtype=float), (n_agents, 3)).copy()
        self.fbar = float(fbar)
        self._rng = np.random.default_rng(seed)

    @property
    def has_continuous(self) -> bool:
        return self.comps.shape[0] > 0

    def held(self, k: int) -> np.ndarray:
        """Part held over control step k: call exactly once per step, in order (draws f1)."""
        f = self.constant.copy()
        if self.random_amplitude > 0.0:
            # one draw of (M, 3) takes the generator's numbers in the order of M draws of 3,
            # agent by agent (SPEC 4), so the values are the same
            a = self.random_amplitude
            f += self._rng.uniform(-a, a, (self.n_agents, 3))
        return f

    def continuous(self, t: float, vel: np.ndarray) -> np.ndarray:
        """Time- and state-dependent part at time t for velocities vel (M, 3)."""
        out = np.zeros((self.n_agents, 3))
        if self.has_continuous:
            continuous_accel(float(t), np.ascontiguousarray(vel, dtype=float), self.terms, self.comps, out)
        return out


def component_tables(kind: str, scale: float = 1.0, clip: float = math.inf, index: int = 0):
    """Term and component rows of one continuous component (``f2`` or ``f3``)."""
    if kind == "f2":
        rows, state_kind = _F2_TERMS, 0.0
    elif kind == "f3":
        rows, state_kind = _F3_TERMS, 1.0
    else:
        raise ValueError(f"{kind!r} has no continuous part")
    terms = np.array([(index, *r) for r in rows], dtype=float)
    comps = np.array([[state_kind, scale, clip]], dtype=float)
    return terms, comps


def sup_bound(cfg, n_agents: int) -> float:
    """A bound on ||f_i||_2 of a ``DisturbanceConfig``: the sum over its active kinds of
    each one's (SPEC 4: f1 ``a sqrt3``, f2 ``0.008 sqrt3``, f3 ``clip sqrt3``, times their
    scales; a constant its largest norm)."""
    s3 = math.sqrt(3.0)
    total = 0.0
    for kind in cfg.active_kinds():
        if kind == "f1":
            total += cfg.f1.amplitude_mps2 * s3
        elif kind == "f2":
            total += cfg.f2.scale * F2_AXIS_BOUND * s3
        elif kind == "f3":
            total += cfg.f3.scale * cfg.f3.clip_mps2 * s3
        elif kind == "constant":
            c = np.broadcast_to(np.asarray(cfg.constant.value_mps2, dtype=float), (n_agents, 3))
            scale = float(np.abs(c).max())  # scaled: an absurd 1e200 gives 1e200, not an overflow
            total += scale * float(np.linalg.norm(c / scale, axis=1).max()) if scale else 0.0
    return total


def axis_bound(cfg, n_agents: int) -> float:
    """A bound on every component |f_i,x|, |f_i,y|, |f_i,z| of a ``DisturbanceConfig``: the
    sum over its active kinds of each one's (f1 ``a``, f2 ``0.008``, f3 ``clip``, times
    their scales; a constant its largest component). Compared with the per-axis input bound."""
    total = 0.0
    for kind in cfg.active_kinds():
        if kind == "f1":
            total += cfg.f1.amplitude_mps2
        elif kind == "f2":
            total += cfg.f2.scale * F2_AXIS_BOUND
        elif kind == "f3":
            total += cfg.f3.scale * cfg.f3.clip_mps2
        elif kind == "constant":
            total += float(np.abs(np.asarray(cfg.constant.value_mps2, dtype=float)).max())
    return total


def design_bound(cfg, n_agents: int) -> float:
    """The controller's fbar: ``fbar_mps2``, or with ``auto`` the scenario's own :func:`sup_bound`."""
    return sup_bound(cfg, n_agents) if cfg.fbar_mps2 == "auto" else float(cfg.fbar_mps2)


def build_disturbance(cfg, n_agents: int, seed: int) -> Disturbance:
    """The :class:`Disturbance` of a validated ``DisturbanceConfig``."""
    kinds = cfg.active_kinds()
    terms, comps = [np.zeros((0, 6))], [np.zeros((0, 3))]
    amplitude = 0.0
    constant = np.zeros((n_agents, 3))
    for kind in kinds:
        if kind == "f1":
            amplitude += cfg.f1.amplitude_mps2
        elif kind == "constant":
            constant += np.broadcast_to(np.asarray(cfg.constant.value_mps2, dtype=float), (n_agents, 3))
        elif kind in ("f2", "f3"):
            params = getattr(cfg, kind)
            clip = params.clip_mps2 if kind == "f3" else math.inf
            t, c = component_tables(kind, params.scale, clip, index=len(comps) - 1)
            terms.append(t)
            comps.append(c)
    return Disturbance(
        n_agents, np.vstack(terms), np.vstack(comps), amplitude, constant, seed, design_bound(cfg, n_agents)
    )


# numba keys its cache on this file alone; kernels here may use the other kernel modules
drop_if_stale(globals())
