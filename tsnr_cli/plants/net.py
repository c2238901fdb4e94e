"""High-fidelity ``net`` plant: four spacecraft towing a lumped-mass tethered net (SPEC 9).

Three layers, each usable on its own:

* :class:`LumpedSystem`: any bodies joined by tension-only Kelvin-Voigt elements under the
  Hill-frame dynamics, integrated by the compiled kernel of
  :mod:`tsnr_cli.plants.net_kernel`; the unit tests build two-body and line systems with it.
* :func:`build_net` and :func:`choose_substep`: the paper's net as one such system, and the
  sub-step the integrator may use for it.
* :class:`NetPlant`: what the simulation loop calls once per control step.

Modelling choices that SPEC 9 leaves open, and why:

* The cable mass share on a spacecraft rides with it, so a spacecraft is one body of mass
  ``m_sc + share``. Thrust ``u`` and the environment disturbance are accelerations of the
  spacecraft proper (mass ``m_sc``). The *net's force on the spacecraft* is the force the
  cable with its lumped share transmits at the attachment,
  ``F = m_sc / (m_sc + share) * (T - share * (u + f_env))`` with ``T`` the cable tension
  vector, so that the spacecraft obeys exactly ``a = Hill + u + f_env + F / m_sc``, the
  form in which SPEC 9 adds the net to the disturbance.
* The element force ``k (l - l0) + c ldot`` is clipped at zero while the element is taut,
  as "tension only" requires: a cable shortening fast enough for its damper to dominate
  goes limp instead of pushing.
* The integrator is explicit (see the kernel module) because it must resolve the
  longitudinal waves the tests check (speed ``sqrt(E / rho)``); its sub-step comes from the
  element-by-element frequency bound, see :func:`LumpedSystem.stability_limit`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from tsnr_cli.errors import ConfigError, SimulationError
from tsnr_cli.plants import net_kernel

_EMPTY_TERMS = np.zeros((0, 6))
_EMPTY_COMPS = np.zeros((0, 3))


def reduced_mass(ma: np.ndarray, mb: np.ndarray) -> np.ndarray:
    """Reduced mass ``ma mb / (ma + mb)``; an infinite (pinned) end leaves the other mass."""
    ma = np.asarray(ma, dtype=float)
    mb = np.asarray(mb, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(np.isinf(ma), 0.0, 1.0 / ma) + np.where(np.isinf(mb), 0.0, 1.0 / mb)
        return 1.0 / inv


@dataclass
class LumpedSystem:
    """Point bodies joined by tension-only Kelvin-Voigt elements, in the Hill frame.

    Parameters
    ----------
    pos, vel : ndarray, shape (n, 3)
        Body positions [m] and velocities [m/s]; integrated in place.
    mass : ndarray, shape (n,)
        Body masses [kg]; ``inf`` pins a body.
    ea, eb : ndarray of int, shape (E,)
        Element end bodies.
    l0, k, c : ndarray, shape (E,)
        Rest length [m], stiffness [N/m] and damping [N s/m] of each element.
    w0 : float
        Mean motion of the Hill frame [1/s]; 0 gives an inertial frame.
    act_idx : ndarray of int, shape (n_act,)
        Actuated bodies (spacecraft): they receive the held input and the continuous
        disturbance.
    act_scale : ndarray, shape (n_act,)
        Factor from the input acceleration to the body's acceleration
        (``m_sc / body mass``; 1 when the input acts on the whole body).
    element_mass : ndarray, shape (E,), optional
        Own mass of each element [kg]; only weights the partition of body masses among
        elements in :meth:`stability_limit`. Equal weights when omitted.
    grid : (int, int), optional
        ``(g0, n_side)``: bodies ``g0 .. g0 + n_side^2 - 1`` form a row-major square grid.
        The elements joining grid neighbours then take the structured fast path of
        :func:`net_kernel.advance_grid` (same physics as the generic kernel up to the
        summation order of round-off, see ``tests/unit/test_net_kernel.py``); actuated
        bodies must lie off the grid. The fast path keeps its own copies of the element
        constants: after changing ``mass``, the elements or their ``l0``, ``k``, ``c``, call
        ``__post_init__()`` again (as for the generic kernel's derived arrays).

    The integrator carries a history from one :meth:`advance` to the next (the last
    sub-step's acceleration and predicted velocity, see :mod:`~tsnr_cli.plants.net_kernel`),
    so that calls in sequence integrate exactly like one long call. It is used only when
    the call continues the last one: same sub-step, and ``pos`` and ``vel`` exactly as that
    call left them; a state set from outside starts a new history.
    """

    pos: np.ndarray
    vel: np.ndarray
    mass: np.ndarray
    ea: np.ndarray
    eb: np.ndarray
    l0: np.ndarray
    k: np.ndarray
    c: np.ndarray
    w0: float = 0.0
    act_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    act_scale: np.ndarray = field(default_factory=lambda: np.zeros(0))
    element_mass: np.ndarray | None = None
    grid: tuple[int, int] | None = None

    def __post_init__(self):
        self.pos = np.ascontiguousarray(self.pos, dtype=float).reshape(-1, 3).copy()
        self.vel = np.ascontiguousarray(self.vel, dtype=float).reshape(-1, 3).copy()
        n = self.pos.shape[0]
        self.mass = np.asarray(self.mass, dtype=float).reshape(n)
        if self.vel.shape != (n, 3):
            raise ValueError(f"vel has shape {self.vel.shape}, expected {(n, 3)}")
        if not np.all(self.mass > 0.0):
            raise ValueError("every body mass must be positive (inf pins a body)")
        self.inv_mass = np.where(np.isinf(self.mass), 0.0, 1.0 / self.mass)
        self._free = (self.inv_mass > 0.0).astype(float)
        self.ea = np.ascontiguousarray(self.ea, dtype=np.int64)
        self.eb = np.ascontiguousarray(self.eb, dtype=np.int64)
        n_el = self.ea.shape[0]
        self.l0 = np.ascontiguousarray(np.broadcast_to(self.l0, (n_el,)), dtype=float).copy()
        self.k = np.ascontiguousarray(np.broadcast_to(self.k, (n_el,)), dtype=float).copy()
        self.c = np.ascontiguousarray(np.broadcast_to(self.c, (n_el,)), dtype=float).copy()
        if self.eb.shape != (n_el,) or np.any(self.ea == self.eb):
            raise ValueError("ea and eb must have equal length and distinct ends")
        if n_el and (min(self.ea.min(), self.eb.min()) < 0 or max(self.ea.max(), self.eb.max()) >= n):
            raise ValueError("element end index outside the bodies")
        self.act_idx = np.ascontiguousarray(self.act_idx, dtype=np.int64)
        self.act_scale = np.array(np.broadcast_to(self.act_scale, self.act_idx.shape), dtype=float)
        # unsigned copies for the kernel (no negative-index wrap-around in compiled code)
        self._ea = self.ea.astype(np.uint32)
        self._eb = self.eb.astype(np.uint32)
        self.w0 = float(self.w0)
        self._grid = None if self.grid is None else self._grid_families()
        self._acc_prev = np.zeros((n, 3))
        self._vel_pred = np.zeros((n, 3))
        self._left = None  # (h, pos, vel) as the last advance left them

    def _grid_families(self):
        """Per-family element constants of the grid fast path and the remaining elements."""
        g0, n_side = (int(v) for v in self.grid)
        n_grid = n_side * n_side
        if n_side < 2 or g0 < 0 or g0 + n_grid > self.n_bodies:
            raise ValueError(f"grid {self.grid} does not fit the {self.n_bodies} bodies")
        if np.any((self.act_idx >= g0) & (self.act_idx < g0 + n_grid)):
            raise ValueError("actuated bodies must lie off the grid")
        # padding elements (row wraps) have k = c = 0 and exert nothing; l0 1 keeps them finite
        fam = {1: [np.ones(n_grid - 1), np.zeros(n_grid - 1), np.zeros(n_grid - 1)],
               n_side: [np.ones(n_grid - n_side), np.zeros(n_grid - n_side), np.zeros(n_grid - n_side)]}
        taken = {1: np.zeros(n_grid - 1, dtype=bool), n_side: np.zeros(n_grid - n_side, dtype=bool)}
        rest = []
        for e in range(self.ea.shape[0]):
            a, b = sorted((int(self.ea[e]) - g0, int(self.eb[e]) - g0))
            stride = b - a
            on_grid = 0 <= a and b < n_grid and (stride == n_side or (stride == 1 and b % n_side != 0))
            if on_grid and not taken[stride][a]:
                taken[stride][a] = True
                fam[stride][0][a], fam[stride][1][a], fam[stride][2][a] = self.l0[e], self.k[e], self.c[e]
            else:
                rest.append(e)
        rest = np.array(rest, dtype=np.int64)
        grid_bodies = np.zeros(self.n_bodies, dtype=bool)
        grid_bodies[g0:g0 + n_grid] = True
        off_grid = np.flatnonzero(~grid_bodies)
        if len(set(self.act_idx.tolist())) != self.act_idx.size:
            raise ValueError("actuated bodies must be distinct")
        # actuated bodies first, in their order, then the other bodies off the grid
        extra = np.concatenate([self.act_idx, np.setdiff1d(off_grid, self.act_idx)])
        pinned = np.flatnonzero(self.inv_mass[g0:g0 + n_grid] == 0.0)
        return (g0, n_side, *fam[1], *fam[n_side], self._ea[rest].copy(), self._eb[rest].copy(),
                self.l0[rest].copy(), self.k[rest].copy(), self.c[rest].copy(),
                extra.astype(np.uint32), pinned.astype(np.uint32))

    @property
    def n_bodies(self) -> int:
        return self.pos.shape[0]

    def advance(self, t0: float, h: float, nsub: int, ext: np.ndarray | None = None, disturbance=None,
                generic: bool = False):
        """Integrate ``nsub`` sub-steps of ``h`` [s] from ``t0`` with ``ext`` held.

        Parameters
        ----------
        t0 : float
            Start time [s] (the continuous disturbance depends on it).
        h : float
            Sub-step [s]; not checked here, see :meth:`stability_limit`.
        nsub : int
            Number of sub-steps.
        ext : ndarray, shape (n_act, 3), optional
            Held acceleration of each actuated body (input plus held disturbance) [m/s^2].
        disturbance : tsnr_cli.model.disturbances.Disturbance, optional
            Supplies the continuous part, evaluated on the actuated bodies at every sub-step.
        generic : bool
            Use the generic kernel even when the system has a ``grid`` fast path.

        Returns
        -------
        f_act_avg : ndarray, shape (n_act, 3)
            Element force on each actuated body [N], averaged over the call.
        cont_avg : ndarray, shape (n_act, 3)
            Continuous disturbance acceleration of each actuated body [m/s^2], averaged.
        """
        n_act = self.act_idx.shape[0]
        ext = np.zeros((n_act, 3)) if ext is None else np.ascontiguousarray(ext, dtype=float).reshape(n_act, 3)
        has_cont = disturbance is not None and disturbance.has_continuous
        terms = disturbance.terms if has_cont else _EMPTY_TERMS
        comps = disturbance.comps if has_cont else _EMPTY_COMPS
        f_avg = np.zeros((n_act, 3))
        c_avg = np.zeros((n_act, 3))
        left = self._left
        restart = not (left is not None and left[0] == h and np.array_equal(left[1], self.pos)
                       and np.array_equal(left[2], self.vel))
        if self._grid is not None and not generic:
            net_kernel.advance_grid(float(t0), float(h), int(nsub), self.pos, self.vel, self.inv_mass,
                                    *self._grid, self.w0, self.act_scale, ext, has_cont, terms, comps,
                                    self._acc_prev, self._vel_pred, restart, f_avg, c_avg)
        else:
            net_kernel.advance(float(t0), float(h), int(nsub), self.pos, self.vel, self.inv_mass, self._free,
                               self._ea, self._eb,
                               self.l0, self.k, self.c, self.w0, self.act_idx, self.act_scale, ext, has_cont,
                               terms, comps, self._acc_prev, self._vel_pred, restart, f_avg, c_avg)
        self._left = (h, self.pos.copy(), self.vel.copy())
        return f_avg, c_avg

    def element_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Tension [N] and strain energy [J] of every element in the current state."""
        n_el = self.ea.shape[0]
        tension = np.empty(n_el)
        energy = np.empty(n_el)
        net_kernel.element_state(self.pos, self.vel, self.ea, self.eb, self.l0, self.k, self.c, tension, energy)
        return tension, energy

    def kinetic_energy(self, bodies: np.ndarray | slice = slice(None)) -> float:
        """Kinetic energy [J] of the free bodies selected (relative to the Hill frame)."""
        m, v = self.mass[bodies], self.vel[bodies]
        free = np.isfinite(m)
        if not free.all():  # pinned bodies (infinite mass) do not count
            m, v = m[free], v[free]
        sq = v * v
        # each body's three squares added in the order np.sum(axis=1) adds them (the same
        # bits), without its per-row cost: 1 % of a net run
        return 0.5 * float(np.sum(m * (sq[:, 0] + sq[:, 1] + sq[:, 2])))

    def momentum(self) -> np.ndarray:
        """Total linear momentum of the free bodies [kg m/s]."""
        free = np.isfinite(self.mass)
        return np.sum(self.mass[free, None] * self.vel[free], axis=0)

    def stability_limit(self) -> tuple[float, float, float]:
        """Largest stable sub-step by the element-by-element bound.

        Each body's mass is split among the elements that meet at it (in proportion to
        ``element_mass``); element e with end shares ``mu_a``, ``mu_b`` then has the
        frequency ``omega_e = sqrt(k_e (1/mu_a + 1/mu_b))`` and damping ratio
        ``xi_e = c_e / (2 sqrt(k_e mu_e))``, ``mu_e`` the reduced mass of the shares. The
        largest frequency of the assembled undamped system never exceeds ``max omega_e``
        (element eigenvalue theorem, Hughes, *The Finite Element Method*, 2000, sec. 9.3),
        whatever the mesh and, because the tangent stiffness of a taut element has norm
        ``k_e`` at any stretch, whatever the deformation; with damping the usual
        element-wise criterion of explicit dynamics follows,
        ``h <= min_e critical_hw(xi_e) / omega_e``. Stiffness-proportional damping is
        heavier in the fastest mode than ``xi`` suggests (``xi_e = 2 xi`` inside the paper's
        net), which :func:`net_kernel.critical_hw` accounts for. The Hill terms (``w0 h``
        about 1e-8) do not matter at this scale.

        The bound cannot be raised for the paper's net without watching its shape: the
        exact largest frequency of the flat taut net is 0.80 of it, but a folded net whose
        taut elements all lie on one line (a towed net bunches up) reaches 0.997 of it
        (``tests/unit/test_net_plant.py`` computes both from the tangent stiffness), so any
        fixed sub-step above the element bound would be unstable in a reachable state.

        Returns
        -------
        h_limit : float
            Stability limit [s] (``inf`` without elements).
        omega_max : float
            Largest element frequency [rad/s].
        xi_at_limit : float
            Damping ratio of the element that sets the limit.
        """
        n_el = self.ea.shape[0]
        if n_el == 0:
            return math.inf, 0.0, 0.0
        wgt = np.ones(n_el) if self.element_mass is None else np.asarray(self.element_mass, dtype=float)
        if np.any(wgt <= 0.0):
            raise ValueError("element_mass must be positive")
        total = np.zeros(self.n_bodies)
        np.add.at(total, self.ea, wgt)
        np.add.at(total, self.eb, wgt)
        with np.errstate(invalid="ignore"):
            mu_a = self.mass[self.ea] * wgt / total[self.ea]
            mu_b = self.mass[self.eb] * wgt / total[self.eb]
        mu = reduced_mass(mu_a, mu_b)
        if np.any(np.isinf(mu)):
            raise ValueError("an element joins two pinned bodies")
        omega = np.sqrt(self.k / mu)
        xi = self.c / (2.0 * np.sqrt(self.k * mu))
        h = np.array([net_kernel.critical_hw(x) for x in xi]) / omega
        i = int(np.argmin(h))
        return float(h[i]), float(omega.max()), float(xi[i])


def kelvin_voigt(mass: np.ndarray, ea, eb, l0, youngs_modulus: float, area: float, damping_ratio: float):
    """Stiffness ``k = E A / l0`` and damping ``c = 2 xi sqrt(m_ij k)`` of each element (SPEC 9).

    ``m_ij`` is the reduced mass of the element's two end bodies.
    """
    l0 = np.asarray(l0, dtype=float)
    k = youngs_modulus * area / l0
    m_ij = reduced_mass(mass[np.asarray(ea)], mass[np.asarray(eb)])
    c = 2.0 * damping_ratio * np.sqrt(m_ij * k)
    return k, c


# ---------------------------------------------------------------------------------------
# the paper's net


@dataclass
class NetLayout:
    """The net of SPEC 9 as a :class:`LumpedSystem` plus the bookkeeping to record it.

    Bodies are ordered: the M spacecraft (in agent order), the grid nodes (row-major,
    ``grid_shape``), then the inner nodes of the towing cables. *Node* indices count from
    the first grid node, i.e. body index minus M.
    """

    system: LumpedSystem
    n_spacecraft: int
    grid_shape: tuple[int, int]
    cable_nodes: np.ndarray        # (n_cables, segments) node indices, corner first
    cable_spacecraft: np.ndarray   # (n_cables,) agent index each cable is tied to
    cable_element: np.ndarray      # (n_cables,) element attached to the spacecraft
    share_on_spacecraft: np.ndarray  # (M,) cable mass lumped on each spacecraft [kg]
    spacecraft_mass: float
    normal: np.ndarray             # unit normal of the formation plane


def _formation_plane(sc_pos: np.ndarray):
    """Centroid, in-plane basis (e1, e2) and normal of the best-fit plane of the spacecraft."""
    centre = sc_pos.mean(axis=0)
    _, sv, vt = np.linalg.svd(sc_pos - centre)
    if sv[0] == 0.0 or sv[1] <= 1e-9 * sv[0]:
        raise ConfigError(
            f"net plant: the initial spacecraft positions {np.round(sc_pos, 6).tolist()} are collinear or "
            "coincident, so the plane of the formation (where the net starts) is undefined; valid example: "
            "initial_positions_m: [[0, -6, 5], [0, -5, -5.5], [0, 6, -5], [0.5, 5, 5]] (the paper's)",
            "formation.initial_positions_m")
    e1, e2 = vt[0], vt[1]
    normal = np.cross(e1, e2)
    return centre, e1, e2, normal / np.linalg.norm(normal)


def build_net(cfg, sc_pos: np.ndarray, w0: float) -> NetLayout:
    """The spacecraft-and-net system of SPEC 9, flat, unstretched and at rest.

    The net lies in the best-fit plane of the spacecraft, centred on their centroid, and is
    turned in that plane so that its corners point at the spacecraft as closely as
    possible (least squares on the four-fold angle); each spacecraft is then tied to the
    corner assigned to it by a one-to-one nearest-corner assignment. A towing cable of
    ``cable_segments`` segments starts as a straight line from its corner to its
    spacecraft.

    Parameters
    ----------
    cfg : net configuration
        Attributes as listed in :class:`NetPlant`.
    sc_pos : ndarray, shape (4, 3)
        Initial spacecraft positions [m].
    w0 : float
        Mean motion [1/s].

    Raises
    ------
    ConfigError
        When there are not 4 spacecraft, the formation has no plane, or a spacecraft is
        farther from its corner than the cable is long (the cable could not start
        unstretched): the rules only the net's geometry decides. Field ranges (positive
        sizes, side a multiple of the mesh) are the schema's (:class:`NetConfig`).
    """
    sc_pos = np.asarray(sc_pos, dtype=float)
    m_agents = sc_pos.shape[0]
    if sc_pos.shape != (4, 3):
        raise ConfigError(f"the net plant tows a square net with 4 spacecraft, got {m_agents}; use plant: continuous",
                          "simulation.plant")
    side, mesh, cable_len = float(cfg.side_m), float(cfg.mesh_m), float(cfg.cable_length_m)
    segments = int(cfg.cable_segments)
    rho, youngs, radius = float(cfg.density_kgpm3), float(cfg.youngs_modulus_pa), float(cfg.radius_m)
    m_sc, xi = float(cfg.spacecraft_mass_kg), float(cfg.damping_ratio)
    n_side = int(round(side / mesh)) + 1
    area = math.pi * radius**2

    centre, e1, e2, normal = _formation_plane(sc_pos)
    rel = sc_pos - centre
    phi = np.arctan2(rel @ e2, rel @ e1)
    # corners of the unrotated square sit at 45 + 90 j degrees; the four-fold circular mean
    # of the spacecraft angles' offsets from those gives the best in-plane rotation
    theta = 0.25 * np.angle(np.sum(np.exp(4j * (phi - math.pi / 4))))
    u1 = math.cos(theta) * e1 + math.sin(theta) * e2
    u2 = -math.sin(theta) * e1 + math.cos(theta) * e2
    coords = -0.5 * side + mesh * np.arange(n_side)
    grid = centre + coords[:, None, None] * u2 + coords[None, :, None] * u1  # [row, col]
    grid = grid.reshape(-1, 3)

    def node(r, q):
        return r * n_side + q

    grid_ea, grid_eb = [], []
    for r in range(n_side):
        for q in range(n_side):
            if q + 1 < n_side:
                grid_ea.append(node(r, q))
                grid_eb.append(node(r, q + 1))
            if r + 1 < n_side:
                grid_ea.append(node(r, q))
                grid_eb.append(node(r + 1, q))
    corners = np.array([node(0, 0), node(0, n_side - 1), node(n_side - 1, n_side - 1), node(n_side - 1, 0)])
    dist = np.linalg.norm(sc_pos[:, None, :] - grid[corners][None, :, :], axis=2)
    # the corner assignment of least total distance: 24 candidates, so all are tried
    # (scipy.optimize.linear_sum_assignment did the same at 0.3 s of import per run)
    best = min(itertools.permutations(range(4)), key=lambda perm: float(dist[range(4), perm].sum()))
    corner_of = corners[list(best)]
    gap = dist[range(4), best]
    for i in range(4):
        if gap[i] > cable_len * (1.0 + 1e-9):
            enough = math.ceil(float(gap.max()) * 100.0) / 100.0  # every cable slack at the start
            raise ConfigError(
                f"net plant: spacecraft {i + 1} starts {gap[i]:.4f} m from its net corner but "
                f"net.cable_length_m = {cable_len} m; the towing cable would start stretched "
                f"(SPEC 9 starts the net unstretched): use a longer cable or a smaller net; valid example: "
                f"cable_length_m: {enough:g}", "net.cable_length_m")

    n_grid = n_side * n_side
    n_inner = 4 * (segments - 1)
    n_bodies = m_agents + n_grid + n_inner
    pos = np.empty((n_bodies, 3))
    pos[:m_agents] = sc_pos
    pos[m_agents:m_agents + n_grid] = grid
    ea = [m_agents + a for a in grid_ea]
    eb = [m_agents + b for b in grid_eb]
    l0 = [mesh] * len(grid_ea)
    cable_nodes = np.empty((4, segments), dtype=np.int64)
    cable_element = np.empty(4, dtype=np.int64)
    seg_len = cable_len / segments
    for i in range(4):
        chain = [m_agents + corner_of[i]]
        start, end = grid[corner_of[i]], sc_pos[i]
        for s in range(1, segments):
            b = m_agents + n_grid + i * (segments - 1) + (s - 1)
            pos[b] = start + (end - start) * (s / segments)
            chain.append(b)
        chain.append(i)
        for a, b in zip(chain[:-1], chain[1:]):
            ea.append(a)
            eb.append(b)
            l0.append(seg_len)
        cable_element[i] = len(ea) - 1
        cable_nodes[i] = np.array(chain[:-1]) - m_agents
    ea = np.array(ea, dtype=np.int64)
    eb = np.array(eb, dtype=np.int64)
    l0 = np.array(l0)

    # each element's own mass goes half to each end (SPEC 9 node masses and cable split)
    element_mass = rho * area * l0
    mass = np.zeros(n_bodies)
    np.add.at(mass, ea, 0.5 * element_mass)
    np.add.at(mass, eb, 0.5 * element_mass)
    share = mass[:m_agents].copy()
    mass[:m_agents] += m_sc
    k, c = kelvin_voigt(mass, ea, eb, l0, youngs, area, float(xi))

    system = LumpedSystem(
        pos=pos, vel=np.zeros((n_bodies, 3)), mass=mass, ea=ea, eb=eb, l0=l0, k=k, c=c, w0=w0,
        act_idx=np.arange(m_agents), act_scale=m_sc / mass[:m_agents], element_mass=element_mass,
        grid=(m_agents, n_side),
    )
    return NetLayout(
        system=system, n_spacecraft=m_agents, grid_shape=(n_side, n_side), cable_nodes=cable_nodes,
        cable_spacecraft=np.arange(4), cable_element=cable_element, share_on_spacecraft=share,
        spacecraft_mass=m_sc, normal=normal,
    )


# Below this smallest element damping ratio the automatic sub-step is halved: without
# damping, snap loads (slack -> taut) pump energy into the fastest modes near the limit
# (measured on a spinning paper net: +16 % energy in 13 s at 0.9 x the limit, < 0.1 % at
# 0.45 x); xi = 0.01 already dissipates it at 0.9 x.
LIGHT_DAMPING = 0.01


def choose_substep(h_limit: float, dt: float, substep_s: float | None, safety: float,
                   min_damping_ratio: float = 1.0) -> tuple[float, int]:
    """Sub-step and sub-steps per control step for a stability limit ``h_limit``.

    Automatic (``substep_s`` None): the largest ``dt / n`` not above ``safety * h_limit``,
    or half that when ``min_damping_ratio`` is below :data:`LIGHT_DAMPING`.
    Requested: refused above ``h_limit``; otherwise shortened to the nearest ``dt / n`` so
    that the control steps fall on sub-step ends.

    Raises
    ------
    ConfigError
        For ``substep_s`` above the stability limit (the ranges of ``safety``,
        ``substep_s`` and ``dt`` are the schema's).
    """
    if substep_s is None:
        target = safety * h_limit * (0.5 if min_damping_ratio < LIGHT_DAMPING else 1.0)
    else:
        if substep_s > h_limit:
            raise ConfigError(
                f"net.substep_s = {substep_s:.4g} s exceeds the stability limit {h_limit:.4g} s of this "
                f"net (explicit integrator, fastest element); the run would blow up. Use at most "
                f"{h_limit:.4g} s, or null to let the plant choose {safety:g} x the limit", "net.substep_s")
        target = substep_s
    nsub = max(1, math.ceil(dt / target * (1.0 - 1e-12)))
    return dt / nsub, nsub


class NetPlant:
    """Spacecraft towing the lumped-mass net, advanced one control step at a time.

    Parameters
    ----------
    net_cfg : object
        Attributes ``side_m``, ``mesh_m``, ``cable_length_m``, ``cable_segments``,
        ``density_kgpm3``, ``youngs_modulus_pa``, ``radius_m``, ``damping_ratio``,
        ``spacecraft_mass_kg``, ``substep_s`` (None for automatic), ``substep_safety``,
        ``record_every``.
    w0 : float
        Mean motion [1/s].
    dt : float
        Control step [s].
    x0 : ndarray, shape (4, 6)
        Initial spacecraft states.
    disturbance : tsnr_cli.model.disturbances.Disturbance or None
        Its continuous part acts on the spacecraft at every sub-step.

    Raises
    ------
    ConfigError
        See :func:`build_net` and :func:`choose_substep`.
    """

    def __init__(self, net_cfg, w0: float, dt: float, x0: np.ndarray, disturbance):
        x0 = np.asarray(x0, dtype=float)
        self.layout = build_net(net_cfg, x0[:, :3], w0)
        self.system = self.layout.system
        self.system.vel[: x0.shape[0]] = x0[:, 3:]
        self.dt = float(dt)
        self.h_limit, self.omega_max, self.xi_limit = self.system.stability_limit()
        self.substep_s, self.nsub = choose_substep(self.h_limit, self.dt, net_cfg.substep_s,
                                                   net_cfg.substep_safety, float(net_cfg.damping_ratio))
        self.record_every = int(net_cfg.record_every)
        self.disturbance = disturbance
        self.m = self.layout.n_spacecraft
        self._last: dict[str, np.ndarray] = {}
        self._node_pos0 = self.system.pos[self.m:].copy()
        # True forces the generic kernel (benchmarks and the test that both kernels agree)
        self.generic_kernel = False

    def step(self, k: int, t: float, x: np.ndarray, u: np.ndarray, f_held: np.ndarray):
        """Advance from ``t`` to ``t + dt`` with ``u`` and ``f_held`` held.

        Parameters
        ----------
        k : int
            Control step index (decides which records carry node snapshots).
        t : float
            Start time [s].
        x : ndarray, shape (M, 6)
            Spacecraft states at ``t``; they replace the plant's own copy.
        u, f_held : ndarray, shape (M, 3)
            Control and held disturbance accelerations [m/s^2].

        Returns
        -------
        x_next : ndarray, shape (M, 6)
        f_applied : ndarray, shape (M, 3)
            Disturbance acceleration the spacecraft felt, averaged over the step:
            ``f_held`` + continuous environment + net force / ``m_sc``.

        Raises
        ------
        SimulationError
            When an input or the integrated state is non-finite; the plant then keeps the
            state at ``t``.
        """
        m = self.m
        sys_ = self.system
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float).reshape(m, 3)
        f_held = np.asarray(f_held, dtype=float).reshape(m, 3)
        if not (np.isfinite(x).all() and np.isfinite(u).all() and np.isfinite(f_held).all()):
            raise SimulationError(f"net plant, step {k} (t = {t:g} s): non-finite spacecraft state, input or disturbance")
        saved_pos, saved_vel = sys_.pos.copy(), sys_.vel.copy()
        sys_.pos[:m] = x[:, :3]
        sys_.vel[:m] = x[:, 3:]
        ext = u + f_held
        tension_avg, cont_avg = sys_.advance(t, self.substep_s, self.nsub, ext, self.disturbance,
                                             generic=self.generic_kernel)
        if not (np.isfinite(sys_.pos).all() and np.isfinite(sys_.vel).all()):
            sys_.pos[:], sys_.vel[:] = saved_pos, saved_vel
            raise SimulationError(
                f"net plant: the state became non-finite between t = {t:g} s and {t + self.dt:g} s "
                f"(step {k}, {self.nsub} sub-steps of {self.substep_s:.4g} s, stability limit "
                f"{self.h_limit:.4g} s); the integration diverged"
            )
        share = self.layout.share_on_spacecraft[:, None]
        scale = sys_.act_scale[:, None]
        # transmitted force at the attachment, see the module docstring
        force = scale * (tension_avg - share * (ext + cont_avg))
        f_applied = f_held + cont_avg + force / self.layout.spacecraft_mass
        x_next = np.concatenate((sys_.pos[:m], sys_.vel[:m]), axis=1)

        tension, strain = sys_.element_state()
        rec = {
            "net/cable_tension": tension[self.layout.cable_element],
            "net/force_on_spacecraft": force,
            "net/energy_kinetic": np.float64(sys_.kinetic_energy(slice(m, None))),
            "net/energy_elastic": np.float64(strain.sum()),
        }
        if (k + 1) % self.record_every == 0:
            rec["net/node_position"] = sys_.pos[m:].copy()
            rec["net/node_velocity"] = sys_.vel[m:].copy()
            rec["net/node_time"] = np.float64(t + self.dt)
        self._last = rec
        return x_next, f_applied

    def records(self) -> dict[str, np.ndarray]:
        """Datasets of the step just taken (keys are HDF5 paths under ``net/``).

        ``cable_tension`` (4,) [N] of the segment at each spacecraft, at the step end;
        ``force_on_spacecraft`` (M, 3) [N], step average; ``energy_kinetic`` (the net's
        nodes) and ``energy_elastic`` (all elements) [J] at the step end; every
        ``record_every``-th step also ``node_position``, ``node_velocity`` (n_nodes, 3) and
        ``node_time`` [s] at the step end.
        """
        return dict(self._last)

    def static(self) -> dict[str, np.ndarray | float]:
        """Datasets written once: geometry, masses, element data and the sub-step used."""
        lay = self.layout
        sys_ = self.system
        m = self.m
        to_spacecraft = np.zeros(sys_.ea.shape[0], dtype=bool)
        to_spacecraft[lay.cable_element] = True
        node_el = ~to_spacecraft
        return {
            "net/substep_s": float(self.substep_s),
            "net/substeps_per_step": int(self.nsub),
            "net/stability_limit_s": float(self.h_limit),
            "net/omega_max_radps": float(self.omega_max),
            "net/elements": np.stack([sys_.ea[node_el] - m, sys_.eb[node_el] - m], axis=1),
            "net/element_rest_length_m": sys_.l0[node_el].copy(),
            "net/node_mass": sys_.mass[m:].copy(),
            "net/spacecraft_body_mass": sys_.mass[:m].copy(),
            "net/grid_shape": np.array(lay.grid_shape),
            "net/cable_nodes": lay.cable_nodes.copy(),
            "net/cable_spacecraft": lay.cable_spacecraft.copy(),
            "net/cable_stiffness_npm": sys_.k[lay.cable_element].copy(),
            "net/node_position0": self._node_pos0.copy(),
            "net/node_velocity0": np.zeros_like(self._node_pos0),
        }
