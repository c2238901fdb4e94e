"""Figures of stored runs: each function takes Result(s) and returns a matplotlib Figure.

Nothing here simulates: every curve is read from the result file or computed from it by
:mod:`tsnr_cli.analysis.metrics`. A function given several runs overlays them (one colour per run,
labelled by :func:`tsnr_cli.report.runs.run_labels` unless labels are passed); given one
run it shows the per-spacecraft or per-axis detail instead. The paper figure each one
corresponds to is in :data:`PAPER_FIGURES` and in the document captions.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from tsnr_cli.errors import ResultFileError
from tsnr_cli.analysis.metrics import (
    at_input_bound, cable_loads, centre_error, closest_approach, disturbance_estimates, estimation_errors, formation_errors, gamma_of,
    reference_centre, steady_window, tracking_errors, violation_mask,
)
from tsnr_cli.report.runs import run_labels
from tsnr_cli.report.style import (
    AXIS_COLOURS, AXIS_NAMES, BOUND_COLOUR, SAFE_BAND_COLOUR, WINDOW_COLOUR, agent_colour, grid_shape,
    new_figure, positive, run_colour, set_log, width_in, with_style,
)
from tsnr_cli.io.results import Result

AXIS_LABELS_3D = ("x (radial) [m]", "y (along-track) [m]", "z (cross-track) [m]")
PATH_COLOURS = {"relaxed": "#E69F00", "auxiliary": BOUND_COLOUR}


# --------------------------------------------------------------------------- helpers


def _runs(results: Result | Sequence[Result], labels: Sequence[str] | None) -> tuple[list[Result], list[str]]:
    rs = [results] if isinstance(results, Result) else list(results)
    if not rs:
        raise ValueError("no runs given")
    labs = run_labels(rs) if labels is None else list(labels)
    if len(labs) != len(rs):
        raise ValueError(f"{len(labs)} labels for {len(rs)} runs")
    return rs, labs


def _step_time(res: Result, n: int) -> np.ndarray:
    """Start time of each of the first ``n`` steps [s]."""
    return np.asarray(res["time"], dtype=float)[:n]


def _pair_names(res: Result) -> list[str]:
    return [f"S{a}–S{b}" for a, b in res.pairs]


def _safety_band(res: Result) -> tuple[float, float]:
    return res.config.safety.r_min_m, res.config.safety.r_max_m


def _u_max(res: Result) -> float:
    return res.config.controller.u_max_mps2


def _shade_window(ax, results: Sequence[Result], window: float) -> None:
    """Shade the steady-state window of each distinct run length once."""
    seen = set()
    for res in results:
        t = np.asarray(res["time"], dtype=float)
        if t.size < 2:
            continue
        start = float(t[steady_window(res, window)][0])
        if (start, float(t[-1])) in seen:
            continue
        seen.add((start, float(t[-1])))
        ax.axvspan(start, float(t[-1]), color=WINDOW_COLOUR, alpha=0.2, lw=0, zorder=0)


def _log_or_linear(ax, *arrays) -> None:
    """Log y scale when some plotted value is positive (else matplotlib would warn)."""
    if any(np.any(np.asarray(a) > 0) for a in arrays):
        set_log(ax, "y")


def _first_column_ylabel(ax, text: str) -> None:
    """The y label of a panel grid that shares its y axis, on the first column only (the
    others have no tick labels either)."""
    if ax.get_subplotspec().is_first_col():
        ax.set_ylabel(text)


def _figure_legend(fig, axes, ncols: int | None = None, loc: str = "outside upper center") -> None:
    """One legend for the whole figure from the labelled artists of ``axes`` (deduplicated)."""
    handles, names = [], []
    for ax in np.ravel(axes):
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names and not n.startswith("_"):
                handles.append(h)
                names.append(n)
    if handles:
        # as many columns as the longest label lets fit across the figure (~0.062 in per character)
        entry = [0.062 * len(n) + 0.65 for n in names]
        if sum(entry) <= width_in(fig):
            cols = len(names)  # everything fits on one row
        else:
            cols = max(1, min(ncols or 4, len(names), int(width_in(fig) / max(entry))))
        rows = -(-len(names) // cols)
        # matplotlib fills legend columns first; reorder so that entries read row by row
        order = [i * cols + j for j in range(cols) for i in range(rows) if i * cols + j < len(names)]
        fig.legend([handles[i] for i in order], [names[i] for i in order], loc=loc, ncols=cols, frameon=False)


def _hide_unused(axes, used: int, xlabel: str = "t [s]") -> None:
    """Hide the grid panels past ``used``; the panel above each gets the x tick labels back."""
    axes = np.atleast_2d(axes)
    cols = axes.shape[1]
    flat = axes.ravel()
    for n in range(used, flat.size):
        flat[n].set_visible(False)
        if n - cols >= 0 and n - cols < used:
            flat[n - cols].xaxis.set_tick_params(labelbottom=True)
            flat[n - cols].set_xlabel(xlabel)


def _norm(e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(e, axis=-1)


# --------------------------------------------------------------------------- trajectories


@with_style
def trajectories_3d(results: Result | Sequence[Result], labels: Sequence[str] | None = None,
                    n_shapes: int = 3):
    """3D trajectories of the spacecraft and of the reference centre (paper figs 3, 14).

    Parameters
    ----------
    results : Result or sequence of Result
        One panel per run.
    labels : sequence of str, optional
        Panel titles; default :func:`~tsnr_cli.report.runs.run_labels`.
    n_shapes : int
        Instants (evenly spaced, first and last included) at which the neighbour links are
        drawn to show the formation's shape.

    Returns
    -------
    matplotlib.figure.Figure
        Lines: per spacecraft the actual path (solid, ``gid="S<i>"``) and its reference
        tau_i (dotted), and the reference centre r(t) (black dashed, ``gid="centre"``).
    """
    rs, labs = _runs(results, labels)
    rows, cols = grid_shape(len(rs), 2)
    fig = new_figure(6.4 if len(rs) == 1 else 4.8 * rows)
    for k, (res, lab) in enumerate(zip(rs, labs)):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        p = np.asarray(res["state"], dtype=float)[..., :3]
        ref = np.asarray(res["reference"], dtype=float)[..., :3]
        centre = reference_centre(res)
        (line,) = ax.plot(*centre.T, color="black", ls="--", lw=1.4, label="reference centre r(t)")
        line.set_gid("centre")
        for i in range(res.n_agents):
            c = agent_colour(i)
            (line,) = ax.plot(*p[:, i].T, color=c, lw=1.5, label=f"S{i + 1}")
            line.set_gid(f"S{i + 1}")
            ax.scatter(*p[0, i], color=c, marker="o", s=22, depthshade=False)
            ax.scatter(*p[-1, i], color=c, marker="s", s=22, depthshade=False)
        for i in range(res.n_agents):
            ax.plot(*ref[:, i].T, color=agent_colour(i), lw=0.9, ls=":", label="references τ_i (dotted)" if i == 0 else "_")
        for idx in np.unique(np.linspace(0, p.shape[0] - 1, max(n_shapes, 2)).round().astype(int)):
            for n, (a, b) in enumerate(res.pairs):
                seg = np.stack([p[idx, a - 1], p[idx, b - 1]])
                ax.plot(*seg.T, color="0.35", lw=0.8, label="neighbour links (formation shape)" if n == 0 and idx == 0 else "_")
        for setter, text in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), AXIS_LABELS_3D):
            setter(text, labelpad=6)
        ax.tick_params(labelsize=8, pad=1)
        # constrained layout does not see 3D axis labels: shrink the box so that they fit
        ax.set_box_aspect(None, zoom=0.86)
        ax.set_title(lab if len(rs) > 1 else f"{lab}: t = 0 … {float(res['time'][-1]):g} s (○ start, □ end)")
    _figure_legend(fig, fig.axes, ncols=min(res.n_agents + 3, 7))
    return fig


def _net_frames(res: Result) -> tuple[np.ndarray, np.ndarray]:
    """Times (S,) and node positions (S, n, 3) of the stored net, t = 0 included when stored."""
    if "net/node_position" not in res or "net/elements" not in res:
        raise ResultFileError(f"{res.path}: the run has no net data (plant = {res.attrs.get('plant', '?')}); "
                              "run it with --set simulation.plant=net")
    pos = np.asarray(res["net/node_position"], dtype=float)
    times = np.asarray(res.get("net/node_time", np.arange(pos.shape[0])), dtype=float)
    if "net/node_position0" in res:
        pos = np.concatenate([np.asarray(res["net/node_position0"], dtype=float)[None], pos])
        times = np.concatenate([[float(res["time"][0])], times])
    return times, pos


def _sample_index(res: Result, t: float) -> int:
    return int(np.argmin(np.abs(np.asarray(res["time"], dtype=float) - t)))


def draw_net(ax, res: Result, node_pos: np.ndarray, sc_pos: np.ndarray, legend: bool = False) -> list:
    """Draw the net mesh, its nodes, the towing cables and the spacecraft on a 3D axes.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
        Target axes.
    res : Result
        Run with the static ``net/elements`` and ``net/cable_nodes`` datasets.
    node_pos : ndarray, shape (n_nodes, 3)
        Net node positions [m].
    sc_pos : ndarray, shape (M, 3)
        Spacecraft positions [m].
    legend : bool
        Label the artists for a legend.

    Returns
    -------
    list
        The artists drawn (mesh collection first).
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    elements = np.asarray(res["net/elements"], dtype=int)
    mesh = Line3DCollection(node_pos[elements], colors="#4a6fa5", linewidths=0.7, label="net mesh" if legend else "_")
    mesh.set_gid("mesh")
    ax.add_collection3d(mesh)
    artists = [mesh, ax.scatter(*node_pos.T, s=3, color="#2c3e50", depthshade=False, label="net nodes" if legend else "_")]
    cable_nodes = np.asarray(res.get("net/cable_nodes", np.zeros((0, 1))), dtype=int).reshape(4 if "net/cable_nodes" in res else 0, -1)
    cable_sc = np.asarray(res.get("net/cable_spacecraft", np.arange(cable_nodes.shape[0])), dtype=int)
    for c, (chain, s) in enumerate(zip(cable_nodes, cable_sc)):
        pts = np.vstack([node_pos[chain], sc_pos[s]])
        artists += ax.plot(*pts.T, color="#8e44ad", lw=1.4, label="towing cables" if legend and c == 0 else "_")
    for i in range(sc_pos.shape[0]):
        artists.append(ax.scatter(*sc_pos[i], s=60, color=agent_colour(i), edgecolors="black", linewidths=0.6,
                                  depthshade=False, label=f"S{i + 1}" if legend else "_"))
    return artists


def net_view(ax, mid: np.ndarray, half: float, labelpad: float = 4) -> None:
    """Cube of half-side ``half`` [m] around ``mid``, equal aspect, looking at the net plane."""
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    # constrained layout does not see 3D axis labels: shrink the box so that the z label
    # of a right-hand panel stays on the page
    ax.set_box_aspect((1, 1, 1), zoom=0.88)
    # look at the net (initially in the y-z plane) from the +x side, a little above
    ax.view_init(elev=18, azim=-28)
    for setter, text in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), AXIS_LABELS_3D):
        setter(text, labelpad=labelpad, fontsize=8.5)
    ax.tick_params(labelsize=7.5, pad=0)


@with_style
def net_snapshots(res: Result, n_snapshots: int = 4):
    """Snapshots of the tethered net at evenly spaced stored times (paper fig 4).

    Parameters
    ----------
    res : Result
        A run of the ``net`` plant (``net/node_position``, ``net/elements`` stored).
    n_snapshots : int
        Number of snapshots, first and last stored times included.

    Returns
    -------
    matplotlib.figure.Figure
        One 3D panel per snapshot, titled with its time; ``ax.collections[0]`` is the mesh.

    Raises
    ------
    ResultFileError
        When the run has no net data.
    """
    times, pos = _net_frames(res)
    picks = np.unique(np.linspace(0, times.size - 1, max(1, min(n_snapshots, times.size))).round().astype(int))
    rows, cols = grid_shape(picks.size, 2)
    fig = new_figure(4.9 * rows)
    state = np.asarray(res["state"], dtype=float)
    for k, s in enumerate(picks):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        # net_view sets the limits below: autoscaling after every artist is wasted work
        ax.set_autoscale_on(False)
        sc = state[_sample_index(res, times[s]), :, :3]
        draw_net(ax, res, pos[s], sc, legend=k == 0)
        pts = np.vstack([pos[s], sc])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        net_view(ax, (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1.0) * 1.05, labelpad=4)
        ax.set_title(f"t = {times[s]:.1f} s", pad=2)
    _figure_legend(fig, fig.axes, ncols=8)
    return fig


# --------------------------------------------------------------------------- errors


@with_style
def centre_error_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None,
                        window: float = 0.3):
    """Tracking error of the geometric centre per axis and its norm (paper figs 5, 9).

    Parameters
    ----------
    results : Result or sequence of Result
        Runs to overlay.
    labels : sequence of str, optional
        Legend labels.
    window : float
        Steady-state window (shaded), the last fraction of each run.

    Returns
    -------
    matplotlib.figure.Figure
        Axes 0-2: the x, y, z components of :func:`~tsnr_cli.analysis.metrics.centre_error`
        against time, one line per run; axes 3: its norm on a log scale.
    """
    rs, labs = _runs(results, labels)
    fig = new_figure(8.0)
    axs = fig.subplots(4, 1, sharex=True)
    norms = []
    for r, (res, lab) in enumerate(zip(rs, labs)):
        t, e = res["time"], centre_error(res)
        for a in range(3):
            c = run_colour(r) if len(rs) > 1 else AXIS_COLOURS[a]
            axs[a].plot(t, e[:, a], color=c, label=lab if len(rs) > 1 else f"{AXIS_NAMES[a]} component")
        norms.append(_norm(e))
        axs[3].plot(t, positive(norms[-1]), color=run_colour(r) if len(rs) > 1 else "black", label=lab)
    for a in range(3):
        axs[a].set_ylabel(f"e_c,{AXIS_NAMES[a]} [m]")
        axs[a].axhline(0.0, color="0.3", lw=0.6)
    _log_or_linear(axs[3], *norms)
    axs[3].set_ylabel("‖e_c‖ [m]")
    axs[3].set_xlabel("t [s]")
    for ax in axs:
        _shade_window(ax, rs, window)
    if len(rs) > 1:
        _figure_legend(fig, axs[:1])
    else:
        axs[3].set_title("norm (log scale); grey: steady-state window", fontsize=9, loc="left")
    return fig


@with_style
def formation_error_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None,
                           window: float = 0.3):
    """Relative formation errors (p_i - p_j) - (d_i - d_j) of neighbour pairs (paper fig 6).

    Parameters
    ----------
    results : Result or sequence of Result
        Runs; one run shows, per pair, the x, y, z components (left) and the norm (right,
        log); several runs show the norm per pair, one line per run.
    labels : sequence of str, optional
        Legend labels.
    window : float
        Steady-state window (shaded).

    Returns
    -------
    matplotlib.figure.Figure
        The panel of pair ``n`` is titled ``"S<i>–S<j>"``.
    """
    rs, labs = _runs(results, labels)
    res0 = rs[0]
    names = _pair_names(res0)
    n_pairs = len(names)
    if n_pairs == 0:
        raise ValueError(f"{res0.path}: the run has no neighbour pairs")
    fig = new_figure(max(3.0, 2.3 * n_pairs) if len(rs) == 1 else 2.6 * grid_shape(n_pairs, 2)[0] + 0.6)
    if len(rs) == 1:
        axs = fig.subplots(n_pairs, 2, sharex=True, sharey="col", squeeze=False)  # pairs on one scale
        t, fe = res0["time"], formation_errors(res0)
        for n in range(n_pairs):
            for a in range(3):
                axs[n, 0].plot(t, fe[:, n, a], color=AXIS_COLOURS[a], label=f"{AXIS_NAMES[a]} component")
            axs[n, 0].axhline(0.0, color="0.3", lw=0.6)
            norm = _norm(fe[:, n])
            axs[n, 1].plot(t, positive(norm), color="black", label="norm")
            _log_or_linear(axs[n, 1], norm)
            axs[n, 0].set_ylabel(f"{names[n]} [m]")
            axs[n, 1].set_ylabel(f"‖{names[n]}‖ [m]")
            for ax in axs[n]:
                _shade_window(ax, rs, window)
        axs[0, 0].set_title("components", loc="left", fontsize=9)
        axs[0, 1].set_title("norm (log scale)", loc="left", fontsize=9)
        for ax in axs[-1]:
            ax.set_xlabel("t [s]")
        _figure_legend(fig, axs[:1, :1])
        return fig
    rows, cols = grid_shape(n_pairs, 2)
    axs = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)  # one scale: panels compare
    for n in range(n_pairs):
        ax = axs.flat[n]
        norms = []
        for r, (res, lab) in enumerate(zip(rs, labs)):
            if len(res.pairs) != n_pairs:
                continue
            norms.append(_norm(formation_errors(res)[:, n]))
            ax.plot(res["time"], positive(norms[-1]), color=run_colour(r), label=lab)
        _log_or_linear(ax, *norms)
        ax.set_title(names[n])
        _first_column_ylabel(ax, "‖formation error‖ [m]")
        _shade_window(ax, rs, window)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _hide_unused(axs, n_pairs)
    _figure_legend(fig, axs)
    return fig


@with_style
def tracking_error_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None,
                          window: float = 0.3):
    """Per-spacecraft tracking error norms ||tau_i - p_i||, runs overlaid (paper figs 8, 9, 12, 13).

    Returns
    -------
    matplotlib.figure.Figure
        One log-scale panel per spacecraft titled ``"S<i>"``; one line per run.
    """
    rs, labs = _runs(results, labels)
    m = rs[0].n_agents
    rows, cols = grid_shape(m, 2)
    fig = new_figure(2.6 * rows + 0.6)
    axs = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)  # one scale: spacecraft compare
    errs = [_norm(tracking_errors(res)) for res in rs]
    for i in range(m):
        ax = axs.flat[i]
        for r, (res, lab) in enumerate(zip(rs, labs)):
            if res.n_agents != m:
                continue
            ax.plot(res["time"], positive(errs[r][:, i]), color=run_colour(r) if len(rs) > 1 else agent_colour(i), label=lab)
        _log_or_linear(ax, *[e[:, i] for e, res in zip(errs, rs) if res.n_agents == m])
        ax.set_title(f"S{i + 1}")
        _first_column_ylabel(ax, "‖τ_i − p_i‖ [m]")
        _shade_window(ax, rs, window)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _hide_unused(axs, m)
    if len(rs) > 1:
        _figure_legend(fig, axs)
    return fig


@with_style
def estimation_error_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None,
                            colours: Sequence[str] | None = None):
    """Observer estimation errors per spacecraft, position and velocity (paper figs 7, 11).

    Parameters
    ----------
    results : Result or sequence of Result
        Runs to overlay.
    labels : sequence of str, optional
        Legend labels.
    colours : sequence of str, optional
        One colour per run (default: the run palette).

    Returns
    -------
    matplotlib.figure.Figure
        Rows: spacecraft S1..SM; columns: ||x_e position|| [m] and ||x_e velocity|| [m/s],
        log scale, one line per run.
    """
    rs, labs = _runs(results, labels)
    m = rs[0].n_agents
    fig = new_figure(1.9 * m + 0.8)
    axs = fig.subplots(m, 2, sharex=True, sharey="col", squeeze=False)  # one scale per quantity
    for r, (res, lab) in enumerate(zip(rs, labs)):
        if res.n_agents != m:
            continue
        xe = estimation_errors(res)
        c = colours[r] if colours is not None else (run_colour(r) if len(rs) > 1 else "black")
        for i in range(m):
            axs[i, 0].plot(res["time"], positive(_norm(xe[:, i, :3])), color=c, label=lab)
            axs[i, 1].plot(res["time"], positive(_norm(xe[:, i, 3:])), color=c, label=lab)
    for i in range(m):
        for j in range(2):
            _log_or_linear(axs[i, j], *[line.get_ydata() for line in axs[i, j].get_lines()])
        axs[i, 0].set_ylabel(f"S{i + 1}: ‖x_e,p‖ [m]")
        axs[i, 1].set_ylabel(f"S{i + 1}: ‖x_e,v‖ [m/s]")
    axs[0, 0].set_title("position estimation error", loc="left", fontsize=9)
    axs[0, 1].set_title("velocity estimation error", loc="left", fontsize=9)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    if len(rs) > 1:
        _figure_legend(fig, axs)
    return fig


def differ_in_gamma(results: Sequence[Result]) -> bool:
    """Whether the runs differ in observer.a_psi."""
    import json

    return len({json.dumps(r.config.observer.a_psi, default=str) for r in results}) > 1


@with_style
def gamma_sensitivity_figure(results: Sequence[Result], labels: Sequence[str] | None = None):
    """Observer estimation errors for different A_psi = gamma I (paper fig 10).

    Parameters
    ----------
    results : sequence of Result
        Runs that differ in ``observer.a_psi``; ordered by gamma in the legend.
    labels : sequence of str, optional
        Run labels, appended to the gamma value when given.

    Returns
    -------
    matplotlib.figure.Figure
        One log-scale panel per spacecraft with ||x_e position|| [m], one line per run
        coloured along viridis by increasing gamma; legend entries ``"γ = <value>"``.
    """
    from matplotlib import colormaps

    rs, labs = _runs(results, labels)
    gammas = [gamma_of(r) for r in rs]
    order = sorted(range(len(rs)), key=lambda k: (gammas[k] is None, gammas[k] if gammas[k] is not None else 0.0))
    cmap = colormaps["viridis"]
    colours = {k: cmap(0.85 * n / max(1, len(rs) - 1)) for n, k in enumerate(order)}
    m = rs[0].n_agents
    rows, cols = grid_shape(m, 2)
    fig = new_figure(2.6 * rows + 0.6)
    axs = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)  # one scale: spacecraft compare
    for k in order:
        res = rs[k]
        if res.n_agents != m:
            continue
        g = gammas[k]
        name = f"γ = {g:g}" if g is not None else "A_psi = " + str(res.config.observer.a_psi)
        other = ", ".join(p for p in labs[k].split(", ") if not p.startswith("a_psi="))
        xe = estimation_errors(res)
        for i in range(m):
            axs.flat[i].plot(res["time"], positive(_norm(xe[:, i, :3])), color=colours[k],
                             label=f"{name} ({other})" if other else name)
    for i in range(m):
        ax = axs.flat[i]
        _log_or_linear(ax, *[line.get_ydata() for line in ax.get_lines()])
        ax.set_title(f"S{i + 1}")
        _first_column_ylabel(ax, "‖x_e,p‖ [m]")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _hide_unused(axs, m)
    _figure_legend(fig, axs)
    return fig


@with_style
def disturbance_estimate_figure(res: Result):
    """Applied disturbance f_i and the observer's estimate pinv(B)(-zeta_i) per axis (SPEC 5).

    Returns
    -------
    matplotlib.figure.Figure
        Rows: spacecraft; columns: x, y, z; in each panel f (solid) and its estimate
        (dashed) [m/s^2].
    """
    t, f, f_hat = disturbance_estimates(res)
    m = f.shape[1]
    fig = new_figure(1.8 * m + 0.8)
    axs = fig.subplots(m, 3, sharex=True, squeeze=False)
    for i in range(m):
        for a in range(3):
            ax = axs[i, a]
            # one legend entry per axis colour (one entry in the first axis's colour stood for all three)
            ax.plot(t, f[:, i, a], color=AXIS_COLOURS[a], lw=1.0, label=f"applied f_{AXIS_NAMES[a]}(k−1)")
            ax.plot(t, f_hat[:, i, a], color="black", lw=1.0, ls="--", label="estimate pinv(B)(−ζ(k))")
            if i == 0:
                ax.set_title(f"{AXIS_NAMES[a]} axis")
            if a == 0:
                ax.set_ylabel(f"S{i + 1}: f [m/s²]")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _figure_legend(fig, axs[:1, :])
    return fig


# --------------------------------------------------------------------------- safety and effort


def _band(ax, res: Result) -> None:
    r_min, r_max = _safety_band(res)
    if np.isfinite(r_min) and np.isfinite(r_max):
        ax.axhspan(r_min, r_max, color=SAFE_BAND_COLOUR, alpha=0.12, lw=0, zorder=0,
                   label=f"safe band [{r_min:g}, {r_max:g}] m")
    for v in (r_min, r_max):
        if np.isfinite(v):
            ax.axhline(v, color=SAFE_BAND_COLOUR, lw=1.0, ls="--", zorder=1)


@with_style
def safety_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None):
    """Every neighbour distance against time with the [R_min, R_max] band (paper sec. 4.2.1).

    Samples outside the band are overdrawn by a wide translucent red line (``gid=
    "violations"``, nan elsewhere); the closest approach is a star (``gid="closest"``) and
    its distance, pair and time are in the legend.

    Returns
    -------
    matplotlib.figure.Figure
        One run: a single panel, one line per pair. Several runs: one panel per pair, one
        line per run.
    """
    rs, labs = _runs(results, labels)
    names = _pair_names(rs[0])
    if not names:
        raise ValueError(f"{rs[0].path}: the run has no neighbour pairs")
    single = len(rs) == 1
    n_panels = 1 if single else len(names)
    fig = new_figure(4.6 if single else 2.5 * n_panels + 0.6)
    axs = np.atleast_1d(fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0])
    for r, (res, lab) in enumerate(zip(rs, labs)):
        if len(res.pairs) != len(names):
            continue
        t, d, bad = res["time"], np.asarray(res["distance"], dtype=float), violation_mask(res)
        d_min, t_min, n_min = closest_approach(res)
        where = f"{names[n_min]}, t = {t_min:.1f} s"
        for n in range(len(names)):
            ax = axs[0] if single else axs[n]
            c = agent_colour(n) if single else run_colour(r)
            ax.plot(t, d[:, n], color=c, zorder=3,
                    label=names[n] if single else f"{lab} (closest {d_min:.3f} m, {where})")
            if bad[:, n].any():
                (hl,) = ax.plot(t, np.where(bad[:, n], d[:, n], np.nan), color=BOUND_COLOUR, lw=6.5, alpha=0.5,
                                solid_capstyle="butt", zorder=2, label="outside the band (violation)")
                hl.set_gid("violations")
            if n == n_min:
                st = ax.scatter([t_min], [d_min], marker="*", s=150, color=c, edgecolors="black", lw=0.7, zorder=5,
                                label=f"closest approach {d_min:.3f} m ({where})" if single else "_")
                st.set_gid("closest")
    for n, ax in enumerate(axs):
        _band(ax, rs[0])
        ax.set_ylabel("distance [m]" if single else f"{names[n]} [m]")
        lo, hi = ax.get_ylim()
        r_min, r_max = _safety_band(rs[0])
        if np.isfinite(r_min) and np.isfinite(r_max):
            pad = 0.1 * (r_max - r_min)
            ax.set_ylim(min(lo, r_min - pad), max(hi, r_max + pad))
    axs[-1].set_xlabel("t [s]")
    _figure_legend(fig, axs, ncols=min(len(names) + 3, 4) if single else 2)
    return fig


def _input_panels(axs, res: Result, per_axis_labels: bool) -> float:
    """Draw u_x, u_y, u_z of every spacecraft on three axes; return the share at the bound."""
    u = np.asarray(res["input"], dtype=float)
    t = _step_time(res, u.shape[0])
    u_max = _u_max(res)
    for a, ax in enumerate(axs):
        for i in range(res.n_agents):
            ax.step(t, u[:, i, a], where="post", color=agent_colour(i), lw=1.0, label=f"S{i + 1}")
        if np.isfinite(u_max):
            for sign in (-1, 1):
                ax.axhline(sign * u_max, color=BOUND_COLOUR, ls="--", lw=1.0, label=f"±u_max = {u_max:g} m/s²")
            ax.set_ylim(-1.2 * u_max, 1.2 * u_max)
        if per_axis_labels:
            ax.set_ylabel(f"u_{AXIS_NAMES[a]} [m/s²]")
        else:
            ax.set_title(f"u_{AXIS_NAMES[a]}", fontsize=9)
    if not (np.isfinite(u_max) and u.size):
        return float("nan")
    return float(np.mean(at_input_bound(res)))


@with_style
def inputs_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None):
    """Control inputs per axis against the box +-u_max (controller.u_max_mps2).

    Returns
    -------
    matplotlib.figure.Figure
        One run: axes u_x, u_y, u_z stacked. Several runs: one sub-figure per run (titled
        with its label) holding u_x, u_y, u_z side by side. One line per spacecraft,
        dashed red lines at +-u_max; titles give the share of input components at the
        bound.
    """
    rs, labs = _runs(results, labels)
    if len(rs) == 1:
        fig = new_figure(7.5)
        axs = fig.subplots(3, 1, sharex=True)
        share = _input_panels(axs, rs[0], True)
        axs[0].set_title(f"{labs[0]}: {share:.0%} of input components at ±u_max", loc="left", fontsize=9)
        axs[-1].set_xlabel("t [s]")
        _figure_legend(fig, axs, ncols=6)
        return fig
    fig = new_figure(2.5 * len(rs) + 0.5)
    subs = np.atleast_1d(fig.subfigures(len(rs), 1))
    t_end = max(float(r["time"][-1]) for r in rs)
    all_axes = []
    for sub, res, lab in zip(subs, rs, labs):
        axs = sub.subplots(1, 3, sharey=True)
        share = _input_panels(axs, res, False)
        axs[0].set_ylabel("u [m/s²]")
        for ax in axs:
            ax.set_xlim(-0.02 * t_end, 1.02 * t_end)
            ax.set_xlabel("t [s]")
        sub.suptitle(f"{lab}: {share:.0%} of input components at ±u_max", fontsize=9.5, x=0.01, ha="left")
        all_axes.extend(axs)
    _figure_legend(fig, all_axes, ncols=6)
    return fig


def _symlog_threshold(values: np.ndarray) -> float:
    """Linear range of a symlog axis: four decades below the largest magnitude.

    f_l sits at round-off level (~1e-15) whenever the contraction constraint is active;
    those values belong in the linear band around zero, not spread over ten decades.
    """
    v = np.abs(values[np.isfinite(values)])
    v = v[v > 0]
    if v.size == 0:
        return 1.0
    return float(10.0 ** np.floor(np.log10(v.max() * 1e-4)))


@with_style
def lyapunov_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None):
    """Lyapunov function V and contraction value f_l of the applied input (SPEC 7).

    Returns
    -------
    matplotlib.figure.Figure
        Axes 0: V per spacecraft (one run) or the sum over spacecraft (several runs), log
        scale. Axes 1, when some run stored finite f_l: f_l per spacecraft (one run) or its
        maximum over spacecraft (several runs), symmetric-log scale; f_l <= 0 is the
        contraction constraint.
    """
    rs, labs = _runs(results, labels)
    single = len(rs) == 1
    f_ls = [np.asarray(r.get("solver/f_l", np.zeros((0, r.n_agents))), dtype=float) for r in rs]
    has_fl = any(np.isfinite(f).any() for f in f_ls)
    fig = new_figure(6.4 if has_fl else 3.6)
    axs = fig.subplots(2 if has_fl else 1, 1, sharex=True, squeeze=False)[:, 0]
    vs = []
    for r, (res, lab) in enumerate(zip(rs, labs)):
        if "lyapunov" not in res:
            continue
        v = np.asarray(res["lyapunov"], dtype=float)
        t = _step_time(res, v.shape[0])
        if single:
            for i in range(v.shape[1]):
                axs[0].plot(t, positive(v[:, i]), color=agent_colour(i), label=f"S{i + 1}")
            vs.append(v)
        else:
            vs.append(v.sum(axis=1))
            axs[0].plot(t, positive(vs[-1]), color=run_colour(r), label=lab)
    _log_or_linear(axs[0], *vs)
    axs[0].set_ylabel("V [1]" if single else "Σ_i V_i [1]")
    if has_fl:
        ax = axs[1]
        for r, (res, lab, f) in enumerate(zip(rs, labs, f_ls)):
            if not np.isfinite(f).any():
                continue
            t = _step_time(res, f.shape[0])
            if single:
                for i in range(f.shape[1]):
                    ax.plot(t, f[:, i], color=agent_colour(i), lw=0.9, label=f"S{i + 1}")
            else:
                with np.errstate(invalid="ignore"):
                    fmax = np.where(np.isfinite(f).any(axis=1), np.nanmax(np.where(np.isfinite(f), f, -np.inf), axis=1), np.nan)
                ax.plot(t, fmax, color=run_colour(r), lw=0.9, label=lab)
        ax.axhline(0.0, color=BOUND_COLOUR, ls="--", lw=1.0, label="f_l = 0 (constraint bound)")
        set_log(ax, "y", symlog_threshold=_symlog_threshold(np.concatenate([f.ravel() for f in f_ls])))
        ax.set_ylabel("f_l [1]" if single else "max_i f_l,i [1]")
    axs[-1].set_xlabel("t [s]")
    _figure_legend(fig, axs, ncols=6)
    return fig


@with_style
def solver_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None):
    """Solver wall time histogram and the steps where an agent fell back (SPEC 7).

    Returns
    -------
    matplotlib.figure.Figure
        Axes 0: histogram of ``solver/wall_time_s`` [ms] per run (log bins, log counts).
        Axes 1 (absent when every run is of the ``auxiliary`` variant, which applies uhat
        by design): one row per run and spacecraft, a marker at each step whose
        ``solver/path`` is not ``optimal`` (orange: relaxed, red: auxiliary).
    """
    rs, labs = _runs(results, labels)
    rs_labs = [(r, lab, k) for k, (r, lab) in enumerate(zip(rs, labs)) if "solver/wall_time_s" in r]
    if not rs_labs:
        raise ResultFileError(f"{rs[0].path}: no solver datasets stored")
    optimising = [(r, lab, k) for r, lab, k in rs_labs if not r.is_auxiliary]
    n_rows = sum(r.n_agents for r, _, _ in optimising)
    if optimising:
        # one row more than the spacecraft: the free top row holds the legend, off the markers
        fig = new_figure(3.4 + 0.32 * (n_rows + 1) + 1.0)
        ax_h, ax_f = fig.subplots(2, 1, height_ratios=[3.4, 0.6 + 0.32 * (n_rows + 1)])
    else:
        fig = new_figure(3.6)
        ax_h, ax_f = fig.subplots(1, 1), None
    walls = [np.asarray(r["solver/wall_time_s"], dtype=float).ravel() * 1e3 for r, _, _ in rs_labs]
    pos = np.concatenate([w[w > 0] for w in walls]) if walls else np.zeros(0)
    if pos.size:
        lo, hi = float(pos.min()), float(pos.max())
        bins = np.geomspace(lo * 0.95, hi * 1.05 if hi > lo else lo * 1.5, 40)
        for (res, lab, k), w in zip(rs_labs, walls):
            if not w.size:  # a run stopped before its first step solved nothing
                continue
            ax_h.hist(w[w > 0], bins=bins, histtype="step", lw=1.4, color=run_colour(k) if len(rs) > 1 else "black",
                      label=(f"#{k + 1} " if len(rs) > 1 else "") + f"{lab} (median {np.median(w):.3g} ms)")
        set_log(ax_h, "x")
    ax_h.set_xlabel("solver wall time per agent and step [ms]")
    ax_h.set_ylabel("count [steps×agents]")
    if pos.size:
        set_log(ax_h, "y")
        ax_h.legend(loc="upper right")
    if ax_f is None:
        ax_h.set_title("auxiliary variant: the time is that of computing uhat; no optimisation, so no fallbacks",
                       loc="left", fontsize=9)
        return fig
    ticks, names, colours = [], [], []
    labelled = set()  # each path kind once in the legend, not once per spacecraft
    for res, lab, k in optimising:
        path = np.asarray(res["solver/path"]).astype(str)
        t = _step_time(res, path.shape[0])
        for i in range(res.n_agents):
            row = len(ticks)
            for kind, colour in PATH_COLOURS.items():
                hit = path[:, i] == kind
                if hit.any():
                    sc = ax_f.scatter(t[hit], np.full(hit.sum(), row), marker="|", s=60, color=colour, lw=1.0,
                                      label="_nolegend_" if kind in labelled else f"{kind} path")
                    sc.set_gid(f"fallback-{k}-{i}-{kind}")
                    labelled.add(kind)
            ticks.append(row)
            names.append(f"S{i + 1}" if len(rs) == 1 else f"#{k + 1} S{i + 1}")
            colours.append(run_colour(k) if len(rs) > 1 else "black")
    ax_f.set_yticks(ticks, names, fontsize=8)
    for tick, colour in zip(ax_f.get_yticklabels(), colours):
        tick.set_color(colour)
    ax_f.set_ylim(len(ticks) - 0.4, -1.6)
    ax_f.grid(axis="y", visible=False)
    ax_f.set_xlabel("t [s]")
    ax_f.set_title("steps where an agent did not apply the optimal solution"
                   + (" (rows: run # of the legend above, spacecraft)" if len(rs) > 1 else "")
                   + ("" if len(optimising) == len(rs_labs) else "; auxiliary-variant runs omitted"),
                   loc="left", fontsize=9)
    t_end = max(float(r["time"][-1]) for r, _, _ in optimising)
    if t_end > 0:  # a run stopped after its initial sample has no step to show
        ax_f.set_xlim(-0.02 * t_end, 1.02 * t_end)
    if labelled:
        ax_f.legend(loc="upper right", fontsize=8, ncols=2)
    else:
        ax_f.text(0.5, 0.5, "no fallbacks: every step applied the optimal solution", transform=ax_f.transAxes,
                  ha="center", va="center", fontsize=9, color="0.3")
    return fig


@with_style
def net_tension_figure(results: Result | Sequence[Result], labels: Sequence[str] | None = None):
    """Towing cable tensions and net energies of runs of the net plant.

    Returns
    -------
    matplotlib.figure.Figure
        Panels ``cable 1`` .. ``cable 4`` against time, one colour per run: the force the
        cable transmits to its spacecraft, mean over each step (solid), and the cable's
        tension at the step end (dashed) [N], see :func:`~tsnr_cli.analysis.metrics.cable_loads`;
        bottom panel: kinetic (solid) and elastic (dashed) energy of the net [J], log.
    """
    rs, labs = _runs(results, labels)
    pairs = [(r, lab, k) for k, (r, lab) in enumerate(zip(rs, labs)) if "net/cable_tension" in r]
    if not pairs:
        raise ResultFileError(f"{rs[0].path}: no net data (net/cable_tension) stored")
    n_cables = int(np.asarray(pairs[0][0]["net/cable_tension"]).shape[1])
    rows, cols = grid_shape(n_cables, 2)
    mosaic = [[f"c{r * cols + c}" if r * cols + c < n_cables else "." for c in range(cols)] for r in range(rows)]
    mosaic.append(["energy"] * cols)
    fig = new_figure(2.4 * rows + 3.0)
    axd = fig.subplot_mosaic(mosaic, sharex=True, height_ratios=[1.0] * rows + [1.15])
    sc_of = [None] * n_cables
    for res, lab, k in pairs:
        mean_force, tension = cable_loads(res)
        # the step mean is over [t_k, t_k + dt], drawn at its end like the step-end sample
        t = _step_time(res, tension.shape[0]) + res.config.simulation.dt_s
        sc = np.asarray(res.get("net/cable_spacecraft", np.arange(n_cables)), dtype=int)
        c = run_colour(k) if len(rs) > 1 else "black"
        for n in range(min(n_cables, tension.shape[1])):
            axd[f"c{n}"].plot(t, mean_force[:, n], color=c, lw=1.0, label=lab)
            axd[f"c{n}"].plot(t, tension[:, n], color=c, lw=0.7, ls="--", alpha=0.8)
            sc_of[n] = int(sc[n]) + 1
        energies = []
        for key, ls, name in (("net/energy_kinetic", "-", "kinetic"), ("net/energy_elastic", "--", "elastic")):
            if key in res:
                e = np.asarray(res[key], dtype=float)
                energies.append(e)
                # a log axis draws no zeros: say so rather than list a line that is not there
                none = " (0 throughout)" if e.size and not np.any(e) else ""
                # at the step end, as the forces above (a run stopped before its first step has none)
                axd["energy"].plot(_step_time(res, e.shape[0]) + res.config.simulation.dt_s, positive(e),
                                   color=c, ls=ls, lw=1.0, label=f"{name}{none}" + (f" ({lab})" if len(rs) > 1 else ""))
        _log_or_linear(axd["energy"], *energies)
    for n in range(n_cables):
        ax = axd[f"c{n}"]
        ax.set_title(f"cable {n + 1} (to S{sc_of[n]})" if sc_of[n] else f"cable {n + 1}")
        ax.set_ylabel("force [N]")
        # the half-width panels share t with the full-width one below: label their t too
        ax.xaxis.set_tick_params(labelbottom=True)
    from matplotlib.lines import Line2D

    axd["c0"].legend([Line2D([], [], color="black", lw=1.0), Line2D([], [], color="black", lw=0.7, ls="--")],
                     ["on the spacecraft, step mean", "tension at the step end"], loc="best")
    # room between a row's titles and the time labels of the row above
    if fig.get_layout_engine() is not None:
        fig.get_layout_engine().set(h_pad=0.08)
    axd["energy"].set_ylabel("net energy [J]")
    axd["energy"].set_xlabel("t [s]")
    if axd["energy"].get_lines():  # files without the energies (or of another writer) draw none
        axd["energy"].legend(loc="best", ncols=2 if len(rs) > 1 else 1)
    if len(rs) > 1:
        _figure_legend(fig, [axd[f"c{n}"] for n in range(n_cables)])
    return fig


#: The paper figure each function corresponds to (Wang et al. 2026).
PAPER_FIGURES = {
    "trajectories_3d": "figs 3, 14",
    "net_snapshots": "fig 4",
    "centre_error_figure": "figs 5, 9",
    "formation_error_figure": "fig 6",
    "estimation_error_figure": "figs 7, 11",
    "tracking_error_figure": "figs 8, 9, 12, 13",
    "gamma_sensitivity_figure": "fig 10",
    "disturbance_estimate_figure": "none (SPEC 5: −ζ estimates B f)",
    "safety_figure": "none (sec. 4.2.1 states the bounds hold)",
    "inputs_figure": "none (input constraint, sec. 4.1)",
    "lyapunov_figure": "none (Theorem 1, contraction constraint)",
    "solver_figure": "none",
    "net_tension_figure": "none (net model, table 1)",
}
