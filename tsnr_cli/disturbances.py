"""Environment disturbances f1 / f2 / f3 / constant and their sums (SPEC 4).

A disturbance has two parts:

* a *held* part (f1 random draws, constants), drawn once per control step in Python and
  held over the step;
* a *continuous* part (f2, f3), a function of time and the agent's velocity, described by
  two small numeric tables so that the same code (:func:`accel_from_phasors`, compiled
  with numba) serves the discrete plant and the integrators of the continuous and net
  plants at every sub-step. Its time terms come as phasors (cos and sin of each term's
  argument): exact from :func:`phasors_at`, or advanced sub-step by sub-step with
  :func:`rotate_phasors` inside the net plant's kernels.

Term table rows ``[component, axis, amplitude, omega, phase_per_agent, trig]`` contribute
``amplitude * trig(omega t + i phase_per_agent)`` (trig 0 = sin, 1 = cos, i = 1-based agent).
Component table rows ``[state_kind, scale, clip]``: ``state_kind`` 1 adds the f3 velocity
polynomial; the component's sum is clipped to ``+-clip`` and then multiplied by ``scale``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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


@njit(cache=True)
def phasors_at(t, terms, re, im):
    """Write ``cos`` and ``sin`` of every term's argument ``omega t + i phase`` at time ``t``
    into ``re``, ``im`` (M, n_terms), agent ``i`` 1-based in the argument."""
    for i in range(re.shape[0]):
        for r in range(terms.shape[0]):
            arg = terms[r, 3] * t + (i + 1) * terms[r, 4]
            re[i, r] = math.cos(arg)
            im[i, r] = math.sin(arg)


@njit(cache=True)
def start_phasors(t0, h, terms, m):
    """Phasors of ``m`` agents at ``t0`` (:func:`phasors_at`) and the rotation by a sub-step
    ``h`` that :func:`rotate_phasors` applies: ``(re, im, wr, wi)``."""
    re = np.empty((m, terms.shape[0]))
    im = np.empty((m, terms.shape[0]))
    phasors_at(t0, terms, re, im)
    wr = np.empty(terms.shape[0])
    wi = np.empty(terms.shape[0])
    for r in range(terms.shape[0]):
        wr[r] = math.cos(terms[r, 3] * h)
        wi[r] = math.sin(terms[r, 3] * h)
    return re, im, wr, wi


@njit(cache=True, inline="always")
def rotate_phasors(re, im, wr, wi):
    """Advance the phasors by one sub-step (angle addition: 4 products instead of two calls
    of sin/cos per term). Over the up to a few thousand sub-steps of one control step,
    after which the integrators start again from :func:`phasors_at`, the round-off stays
    below 1e-12 relative (``tests/unit/test_disturbances.py``)."""
    for i in range(re.shape[0]):
        for r in range(wr.shape[0]):
            c = re[i, r]
            s = im[i, r]
            re[i, r] = c * wr[r] - s * wi[r]
            im[i, r] = c * wi[r] + s * wr[r]


@njit(cache=True, inline="always")
def accel_from_phasors(vel, terms, comps, re, im, out):
    """Add the continuous disturbance for velocities ``vel`` (M, 3) into ``out``, the time
    terms taken from the phasors ``re`` = cos, ``im`` = sin of their arguments.

    Called at every integration sub-step of the net plant: scalars only, no allocation, and
    inlined (passing its six arrays cost 15 % of the call).
    """
    m = vel.shape[0]
    for i in range(m):
        for c in range(comps.shape[0]):
            a0 = a1 = a2 = 0.0
            if comps[c, 0] == 1.0:
                xd, yd, zd = vel[i, 0], vel[i, 1], vel[i, 2]
                a0 = xd * yd
                a1 = xd * yd * zd
                a2 = xd + yd * zd
            for r in range(terms.shape[0]):
                if terms[r, 0] != c:
                    continue
                val = terms[r, 2] * (im[i, r] if terms[r, 5] == 0.0 else re[i, r])
                axis = int(terms[r, 1])
                if axis == 0:
                    a0 += val
                elif axis == 1:
                    a1 += val
                else:
                    a2 += val
            clip, scale = comps[c, 2], comps[c, 1]
            out[i, 0] += scale * min(max(a0, -clip), clip)
            out[i, 1] += scale * min(max(a1, -clip), clip)
            out[i, 2] += scale * min(max(a2, -clip), clip)


@njit(cache=True)
def continuous_accel(t, vel, terms, comps, out):
    """Add the continuous disturbance at time ``t`` for velocities ``vel`` (M, 3) into ``out``
    (trigonometric terms evaluated exactly)."""
    re = np.empty((vel.shape[0], terms.shape[0]))
    im = np.empty((vel.shape[0], terms.shape[0]))
    phasors_at(t, terms, re, im)
    accel_from_phasors(vel, terms, comps, re, im, out)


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
            a = self.random_amplitude
            for i in range(self.n_agents):
                f[i] += self._rng.uniform(-a, a, 3)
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
        n_agents, np.vstack(terms), np.vstack(comps), amplitude, constant, seed, cfg.resolved_fbar(n_agents)
    )
