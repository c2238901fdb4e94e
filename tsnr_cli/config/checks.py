"""Whole-scenario checks run before the first step (they need more than one field)."""

from __future__ import annotations

import numpy as np

from tsnr_cli.model.communication import neighbour_pairs
from tsnr_cli.model.design import auxiliary_gain
from tsnr_cli.config.schema import PAPER_DAMPING, PAPER_GAIN, ExperimentConfig, as_matrix
from tsnr_cli.model.disturbances import axis_bound
from tsnr_cli.model.observer import observer_matrices
from tsnr_cli.model.theory import theorem1_results


def check_scenario(cfg: ExperimentConfig) -> tuple[str, str] | None:
    """The first problem found as (dotted field, message), or None when the scenario is sound."""
    from tsnr_cli.model.dynamics import discretise

    m = cfg.n_agents
    adj = cfg.topology.adjacency
    if m < 1:
        return "formation.offsets_m", "needs at least one agent; valid example: offsets_m: [[0, -6, 6], [0, 6, 6]]"
    # the leader-fed chain 0 -> 1 -> ... -> m, for m agents
    chain = "[" + ",".join("[" + ",".join("1" if j == i - 1 else "0" for j in range(m + 1)) + "]"
                           for i in range(m + 1)) + "]"
    example = f"valid example: adjacency: {chain} (a chain of {m} agents fed by the leader)"
    if len(adj) != m + 1:
        return "topology.adjacency", (f"must be {m + 1}x{m + 1} (leader + {m} agents from formation.offsets_m), "
                                      f"got {len(adj)} rows; {example}")
    for i, row in enumerate(adj):
        if len(row) != m + 1:
            return f"topology.adjacency.{i}", (f"row {i} has {len(row)} entries, needs {m + 1} (leader + {m} agents "
                                               f"from formation.offsets_m); {example}")
    a = np.asarray(adj)
    for i in range(m + 1):
        if a[i, i]:
            return f"topology.adjacency.{i}", f"a_{i}{i} = 1 but the diagonal must be 0 (no self-loops); {example}"
    if a[0].any():
        return "topology.adjacency.0", f"the leader (row 0) receives from nobody: row 0 must be all zeros; {example}"
    # information flows j -> i when a_ij = 1; every agent must hear the leader eventually
    reached, frontier = {0}, [0]
    while frontier:
        j = frontier.pop()
        for i in range(1, m + 1):
            if a[i, j] and i not in reached:
                reached.add(i)
                frontier.append(i)
    lost = sorted(set(range(1, m + 1)) - reached)
    if lost:
        return "topology.adjacency", (f"agent {lost[0]} cannot be reached from the leader (node 0); "
                                      f"give some agent a_i0 = 1 and connect the rest; {example}")
    f = cfg.formation
    # one entry per agent: the offsets are an example of as many entries as there are agents
    per_agent = "[" + ", ".join(f"[{', '.join(f'{v:g}' for v in row)}]" for row in f.offsets_m) + "]"
    if len(f.initial_positions_m) != m:
        return "formation.initial_positions_m", (f"has {len(f.initial_positions_m)} entries but there are {m} agents "
                                                 f"(offsets_m); valid example: initial_positions_m: {per_agent}")
    zeros = "[" + ", ".join(["[0, 0, 0]"] * m) + "]"
    if f.initial_velocities_mps is not None and len(f.initial_velocities_mps) != m:
        return "formation.initial_velocities_mps", (f"has {len(f.initial_velocities_mps)} entries but there are {m} "
                                                    f"agents; valid example: initial_velocities_mps: {zeros}")
    const = cfg.disturbance.constant.value_mps2
    if const and isinstance(const[0], list) and len(const) != m:
        return "disturbance.constant.value_mps2", (f"has {len(const)} vectors but there are {m} agents (or give one "
                                                   f"3-vector); valid example: value_mps2: [0.001, 0, 0]")
    if cfg.disturbance.kind == "sum" and not cfg.disturbance.components:
        return "disturbance.components", "kind sum needs components; valid example: components: [f2, constant]"
    r = cfg.reference
    if r.name != "custom" and (r.x or r.y or r.z):
        return "reference.name", f"is {r.name!r} but custom terms are given; valid example: name: custom (to use them)"
    sim = cfg.simulation
    steps = sim.duration_s / sim.dt_s
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        return "simulation.duration_s", (f"{sim.duration_s:g} s is not a multiple of dt_s = {sim.dt_s:g} s; "
                                         f"valid example: duration_s: {max(1, round(steps)) * sim.dt_s:g}")
    s = cfg.safety
    if s.r_min_m >= s.r_max_m:
        return "safety.r_min_m", f"R_min = {s.r_min_m:g} m must be below R_max = {s.r_max_m:g} m; valid example: r_min_m: 10.0"
    p0 = np.asarray(f.initial_positions_m, dtype=float)

    def outside(points):  # the first neighbour pair outside the band: (i, j, distance) or None
        return next(((i, j, d) for i, j, d in pair_distances(a, points) if not s.r_min_m <= d <= s.r_max_m), None)

    bad = outside(p0)
    if bad:
        i, j, dist = bad
        on_formation = outside(np.asarray(f.offsets_m, dtype=float)) is None  # the formation itself, as a start
        return "formation.initial_positions_m", (
            f"neighbours {i + 1} and {j + 1} start {dist:.3f} m apart, outside "
            f"[R_min, R_max] = [{s.r_min_m:g}, {s.r_max_m:g}] m; valid example: every neighbour pair between "
            f"{s.r_min_m:g} and {s.r_max_m:g} m apart" + (f", e.g. on the formation, initial_positions_m: {per_agent}"
                                                       if on_formation else ""))
    c = cfg.controller
    given = c.explicit_gain_fields()
    for key in ("aux_bandwidth_radps", "aux_damping"):
        if getattr(c, key) is not None and given:
            return f"controller.{key}", (f"gives the auxiliary law a second time ({', '.join(given)} also given); "
                                         f"give one of them, e.g. aux_bandwidth_radps: 3.066 alone (the paper's K)")
    paper_only = [k for k, v in (("embedding", c.embedding_mode() == "horizon"),
                                 ("terminal_cost", c.design("terminal_cost") != "none"),
                                 ("input_cost", c.design("input_cost") != "absolute")) if v]
    if paper_only and c.variant != "auxiliary":
        from tsnr_cli.control.dlmpc_backends import backend_class

        if backend_class(c.solver).paper_problem_only:
            return "controller.solver", (f"{c.solver} is the reference of the paper's problem only, not of this "
                                         f"variant's {', '.join(paper_only)}; valid example: solver: ipm (or clarabel)")
    # dlmpc-certified without gains of its own takes its preset bandwidth (model.design)
    preset_bandwidth = c.variant == "dlmpc-certified" and not c.explicit_gain_fields()
    if c.aux_damping is not None and c.aux_bandwidth_radps is None and not preset_bandwidth:
        return "controller.aux_damping", "needs aux_bandwidth_radps as well; valid example: aux_bandwidth_radps: 0.1"
    for key, n in (("Q", 6), ("R", 3), ("P", 6), ("Q_e", 6), ("Q_chi", 12)):
        mat = as_matrix(getattr(c, key), n)
        if not np.allclose(mat, mat.T, atol=1e-12 * max(1.0, np.abs(mat).max())):
            return f"controller.{key}", f"is not symmetric; valid example: {key}: 5.0 (= 5 I)"
        lam = float(np.linalg.eigvalsh(0.5 * (mat + mat.T)).min())
        if lam <= 0:
            return f"controller.{key}", f"is not positive definite (smallest eigenvalue {lam:.3g}); valid example: {key}: 1.0"
    from tsnr_cli.model.theory import auxiliary_error_matrices, observer_error_matrices, spectral_radius

    a_d, b_d = discretise(sim.orbit_rate_radps, sim.dt_s)
    rad = spectral_radius(observer_error_matrices(a_d, b_d, *observer_matrices(cfg, a_d))[0])
    if rad >= 1.0:
        return "observer.a_psi", (f"the observer error matrix A_chi is not Schur (spectral radius {rad:.6g} >= 1); "
                                  "valid example: a_psi: 0.5 with c_psi: -0.75 and d_psi: '-A'")
    rad = spectral_radius(auxiliary_error_matrices(a_d, b_d, auxiliary_gain(c))[0])
    if rad >= 1.0:
        # name the field that set K, or dt_s when none did (the preset K fails at this
        # period); the example holds at this dt_s: the paper's K where it does, else the
        # widest bandwidth design (K_p = w^2, K_v = 2 zeta w) of a few that does
        def schur(k_gain, dt=sim.dt_s):
            return spectral_radius(auxiliary_error_matrices(*discretise(sim.orbit_rate_radps, dt), k_gain)[0]) < 1

        def gain(kp, kv):
            return np.hstack([kp * np.eye(3), kv * np.eye(3)])

        written = given or [k for k in ("aux_bandwidth_radps", "aux_damping") if getattr(c, k) is not None]
        damping = PAPER_DAMPING if c.aux_damping is None else c.aux_damping
        fits = [w for w in (3.066, 2.0, 1.5, 1.0, 0.5, 0.2, 0.1) if schur(gain(w * w, 2.0 * damping * w))]
        design = f"aux_bandwidth_radps: {fits[0]:g}" if fits else None
        if given and schur(gain(*PAPER_GAIN)):
            example = f"gain_position: {PAPER_GAIN[0]:g}, gain_velocity: {PAPER_GAIN[1]:g}"
        elif written:  # a bandwidth design that holds, in place of what was written
            example = design or "a smaller dt_s"
            if design and given:
                example += f" without {', '.join(given)}"
        else:  # the same K at a shorter period, or a design that holds at this one
            shorter = [dt for dt in (0.1, 0.05, 0.02, 0.01) if dt < sim.dt_s and schur(auxiliary_gain(c), dt)]
            example = f"dt_s: {shorter[0]:g}" if shorter else None
            if design:
                example = f"{example} (or controller.{design})" if example else f"controller.{design}"
            example = example or "a smaller dt_s"
        field = f"controller.{written[0]}" if written else "simulation.dt_s"
        return field, (f"the auxiliary error matrix A_e = A - B K is not Schur at dt_s = {sim.dt_s:g} s (spectral "
                       f"radius {rad:.6g} >= 1); valid example: {example}")
    if sim.plant == "net":
        # the rules only the net's geometry decides (4 spacecraft, a formation plane, cables
        # that start unstretched, a requested sub-step below the stability limit), checked
        # by building it, as the run will
        from tsnr_cli.errors import ConfigError
        from tsnr_cli.plants.net import NetPlant

        x0 = np.hstack([p0, np.zeros_like(p0)])
        try:
            NetPlant(cfg.net, sim.orbit_rate_radps, sim.dt_s, x0, None)
        except ConfigError as exc:
            return exc.field or "net", str(exc)
    if s.tightening == "theorem1":
        res = theorem1_results(cfg)[0]
        if not res.feasible:
            margin = start_margin(cfg)[0]
            example = f", e.g. {_round_down(margin)}, at most {margin:.3g} m here for the start" if margin > 0 else ""
            return "safety.tightening", (f"theorem1 needs Theorem 1's conditions, which fail here: {res.reason}; "
                                         f"valid example: tightening: none (or a margin in metres{example})")
        for i, j in neighbour_pairs(a):
            lo, hi = s.r_min_m + 2 * res.rho, s.r_max_m - 2 * res.rho
            if lo >= hi:
                return "safety.tightening", (f"theorem1 gives rho_ij = {2 * res.rho:.3f} m, which empties the safe "
                                             f"set [{lo:.3f}, {hi:.3f}] m of pair {i + 1}-{j + 1} (or leaves one "
                                             "distance, which no plan can keep); use a number or none")
    # a band of one distance counts as empty here as in the controller (AgentProblem), which
    # would otherwise refuse the config only when the run is built
    elif s.tightening != "none" and s.r_min_m + float(s.tightening) >= s.r_max_m - float(s.tightening):
        return "safety.tightening", (f"rho_ij = {float(s.tightening):g} m empties the safe set "
                                     f"[R_min + rho_ij, R_max - rho_ij] (or leaves one distance, which no plan can "
                                     f"keep); valid example: tightening: {_round_down(start_margin(cfg)[0])}")
    return None


def pair_distances(adjacency, points) -> list[tuple[int, int, float]]:
    """(i, j, distance) of every neighbour pair (0-based agents) at ``points`` (M x 3)."""
    p = np.asarray(points, dtype=float)
    return [(i, j, float(np.linalg.norm(p[i] - p[j]))) for i, j in neighbour_pairs(adjacency)]


def start_margin(cfg: ExperimentConfig) -> tuple[float, tuple[int, int, float] | None]:
    """The largest tightening rho_ij that the initial positions meet (every neighbour pair
    within [R_min + rho_ij, R_max - rho_ij]) and the pair that sets it, (i, j, distance)."""
    s = cfg.safety
    rooms = [(min(d - s.r_min_m, s.r_max_m - d), (i, j, d))
             for i, j, d in pair_distances(cfg.topology.adjacency, cfg.formation.initial_positions_m)]
    return min(rooms, key=lambda r: r[0], default=(float("inf"), None))


def _round_down(margin: float) -> str:
    """A tightening within ``margin``, as an example: rounded down to one significant digit
    (0.0623 -> 0.06), or none when there is no room."""
    if not margin > 0:
        return "none"
    e = 10.0 ** np.floor(np.log10(margin))
    return f"{np.floor(margin / e) * e:.1g}"


def scenario_warnings(cfg: ExperimentConfig) -> list[tuple[str, str]]:
    """Valid but doubtful choices as (dotted fields, message): the run goes on. A choice of
    several fields names them all, comma-separated; the warning points at the one the user
    set nearest (a --set, then the file itself, then what it extends)."""
    out = []
    # per axis: the input box bounds each component, so that is what a disturbance must fit
    bound = axis_bound(cfg.disturbance, cfg.n_agents)
    u_max = cfg.controller.u_max_mps2
    if bound > u_max:
        out.append(("controller.u_max_mps2,disturbance", f"the disturbance's own bound per axis |f| <= {bound:.4g} m/s^2 exceeds the "
                    f"input bound controller.u_max_mps2 = {u_max:g} m/s^2: the controller may be unable to reject it "
                    "(the run goes on)"))
    s = cfg.safety
    if s.tightening not in ("none", "theorem1"):
        margin, pair = start_margin(cfg)
        if pair is not None and float(s.tightening) > margin:
            i, j, dist = pair
            lo, hi = s.r_min_m + float(s.tightening), s.r_max_m - float(s.tightening)
            fits = f"tightening: {_round_down(margin)}"
            out.append(("safety.tightening", f"neighbours {i + 1} and {j + 1} start {dist:.3f} m apart, outside the "
                        f"tightened band [{lo:g}, {hi:g}] m: their first plans cannot meet the distance constraints "
                        f"and fall back to the auxiliary law (the run goes on); a margin the start meets: {fits}"))
    return out
