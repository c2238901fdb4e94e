"""Report figures and tables are computed from the stored data (tsnr_cli.report).

Synthetic in-memory results with random data: every check compares what a figure or
table holds with the value computed independently from the arrays (or by
tsnr_cli.analysis.metrics), so a figure that plotted the wrong dataset, axis or run would fail.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tsnr_cli.analysis import metrics
from tsnr_cli.errors import ResultFileError
from tsnr_cli.report import figures as F
from tsnr_cli.report.runs import ReportError, config_differences, resolve_baseline, run_labels
from tsnr_cli.report.tables import metric_tables
from tsnr_cli.io.results import Result

M, K, DT = 4, 60, 0.1
PAIRS = [(1, 2), (2, 3), (3, 4)]
OFFSETS = np.array([[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6]], dtype=float)


def _config(**over) -> dict:
    cfg = {
        "name": "synthetic", "description": "unit test",
        "simulation": {"dt_s": DT, "duration_s": K * DT, "seed": 0, "plant": "discrete"},
        "disturbance": {"kind": "f2"},
        "observer": {"a_psi": 0.5, "b_psi": 0.1},
        "controller": {"variant": "dlmpc", "u_max_mps2": 0.02},
        "safety": {"r_min_m": 10.0, "r_max_m": 15.0},
        "communication": {"delay_steps": 0},
        "output": {"path": None},
    }
    for dotted, value in over.items():
        node = cfg
        *head, leaf = dotted.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[leaf] = value
    return cfg


def make_result(rng, name="run", paths=None, net=False, **config) -> Result:
    """A result with random but shape-correct data; ``paths`` sets solver/path."""
    t = np.arange(K + 1) * DT
    ref = np.zeros((K + 1, M, 6))
    ref[..., :3] = OFFSETS[None] + np.stack([0.004 * t**2, 4 * np.cos(0.04 * t), 3.5 * np.sin(0.05 * t)], -1)[:, None]
    state = ref + np.concatenate([rng.normal(0, 0.5, (K + 1, M, 3)), rng.normal(0, 0.01, (K + 1, M, 3))], -1)
    p = np.array(PAIRS) - 1
    dist = np.linalg.norm(state[:, p[:, 0], :3] - state[:, p[:, 1], :3], axis=-1)
    b = np.vstack([0.5 * DT**2 * np.eye(3), DT * np.eye(3)])
    f = rng.uniform(-0.005, 0.005, (K, M, 3))
    if paths is None:
        paths = np.full((K, M), "optimal", dtype=object)
    data = {
        "time": t, "state": state, "reference": ref, "distance": dist, "distance_pairs": np.array(PAIRS),
        "offsets": OFFSETS, "input": rng.uniform(-0.02, 0.02, (K, M, 3)), "disturbance": f,
        "observer/x_e": rng.lognormal(-9, 1, (K + 1, M, 6)), "observer/zeta": -np.einsum("ij,kmj->kmi", b, f),
        "model/B": b, "lyapunov": rng.lognormal(0, 1, (K, M)), "solver/f_l": -rng.lognormal(-10, 1, (K, M)),
        "solver/path": paths, "solver/wall_time_s": rng.lognormal(-7, 0.5, (K, M)),
        "solver/violation": np.zeros((K, M)),
    }
    if net:
        n_side = 3
        grid = np.array([[0.0, y, z] for y in range(n_side) for z in range(n_side)])
        elems = [(a, a + 1) for a in range(9) if a % 3 != 2] + [(a, a + 3) for a in range(6)]
        data.update({
            "net/elements": np.array(elems), "net/node_position0": grid,
            "net/node_position": grid[None] + rng.normal(0, 0.1, (3, 9, 3)), "net/node_time": np.array([2.0, 4.0, 6.0]),
            "net/cable_nodes": np.array([[0], [2], [8], [6]]), "net/cable_spacecraft": np.arange(4),
            "net/cable_tension": rng.uniform(0, 5, (K, 4)), "net/force_on_spacecraft": rng.normal(0, 2, (K, M, 3)),
        })
    attrs = {"name": name, "config_resolved": yaml.safe_dump(_config(**config)), "complete": True, "status": "complete"}
    return Result(f"/tmp/{name}.h5", attrs, data)


@pytest.fixture
def runs(rng):
    a = make_result(rng, "a")
    b = make_result(rng, "b", **{"controller.variant": "dmpc"})
    return [a, b]


def _lines(ax):
    return [ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")]


def test_centre_error_lines_are_metrics_centre_error(rng):
    res = make_result(rng)
    fig = F.centre_error_figure(res)
    e = metrics.centre_error(res)
    for a in range(3):
        (line,) = [ln for ln in fig.axes[a].get_lines() if ln.get_label().endswith("component")]
        np.testing.assert_allclose(line.get_ydata(), e[:, a])
        np.testing.assert_allclose(line.get_xdata(), res["time"])
    np.testing.assert_allclose(fig.axes[3].get_lines()[0].get_ydata(), np.linalg.norm(e, axis=1))
    assert fig.axes[3].get_yscale() == "log"


def test_comparison_overlays_one_line_per_run_labelled_by_the_config_diff(runs):
    fig = F.tracking_error_figure(runs)
    labels = run_labels(runs)
    assert labels == ["variant=dlmpc", "variant=dmpc"]
    for i in range(M):
        lines = _lines(fig.axes[i])
        assert [ln.get_label() for ln in lines] == labels
        for ln, res in zip(lines, runs):
            np.testing.assert_allclose(ln.get_ydata(), np.linalg.norm(metrics.tracking_errors(res)[:, i], axis=-1))


def test_formation_error_panels_follow_the_neighbour_pairs(rng, runs):
    res = runs[0]
    fe = metrics.formation_errors(res)
    fig = F.formation_error_figure(res)
    for n in range(len(PAIRS)):
        comp = [ln for ln in fig.axes[2 * n].get_lines() if ln.get_label().endswith("component")]
        for a, ln in enumerate(comp):
            np.testing.assert_allclose(ln.get_ydata(), fe[:, n, a])
    fig = F.formation_error_figure(runs)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["S1–S2", "S2–S3", "S3–S4"]
    np.testing.assert_allclose(_lines(fig.axes[1])[1].get_ydata(),
                               np.linalg.norm(metrics.formation_errors(runs[1])[:, 1], axis=-1))


def test_estimation_error_is_the_norm_of_x_e(rng):
    res = make_result(rng)
    fig = F.estimation_error_figure(res)
    xe = res["observer/x_e"]
    for i in range(M):
        np.testing.assert_allclose(fig.axes[2 * i].get_lines()[0].get_ydata(), np.linalg.norm(xe[:, i, :3], axis=-1))
        np.testing.assert_allclose(fig.axes[2 * i + 1].get_lines()[0].get_ydata(), np.linalg.norm(xe[:, i, 3:], axis=-1))


def test_disturbance_estimate_is_aligned_one_step_behind(rng):
    # observer/zeta(k) = -B f(k) in the synthetic data, so pinv(B)(-zeta(k)) = f(k): the
    # figure compares it with f(k-1) and must be off by exactly one step
    res = make_result(rng)
    t, f, f_hat = F.disturbance_estimates(res)
    np.testing.assert_allclose(f_hat, res["disturbance"][1:])
    np.testing.assert_allclose(f, res["disturbance"][:-1])
    np.testing.assert_allclose(t, res["time"][1:K])
    # the legend names every line colour it shows: one entry per axis, as drawn
    fig = F.disturbance_estimate_figure(res)
    (legend,) = fig.legends
    drawn = {ln.get_label(): ln.get_color() for ax in fig.axes for ln in ax.get_lines()}
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        assert handle.get_color() == drawn[text.get_text()]
    assert sorted(t.get_text() for t in legend.get_texts())[:3] == ["applied f_x(k−1)", "applied f_y(k−1)", "applied f_z(k−1)"]


def test_gamma_sensitivity_is_ordered_by_gamma(rng):
    rs = [make_result(rng, f"g{g}", **{"observer.a_psi": g}) for g in (1.0, 0.1, 0.5)]
    assert F.differ_in_gamma(rs)
    fig = F.gamma_sensitivity_figure(rs)
    assert [ln.get_label() for ln in _lines(fig.axes[0])] == ["γ = 0.1", "γ = 0.5", "γ = 1"]
    np.testing.assert_allclose(_lines(fig.axes[2])[0].get_ydata(), np.linalg.norm(rs[1]["observer/x_e"][:, 2, :3], axis=-1))


def test_safety_marks_band_violations_and_closest_approach(rng):
    # the neighbours sit 12 m apart with 0.5 m noise: a band of [11.5, 12.5] m is left often
    res = make_result(rng, **{"safety.r_min_m": 11.5, "safety.r_max_m": 12.5})
    d = res["distance"]
    fig = F.safety_figure(res)
    ax = fig.axes[0]
    d_min, t_min, n_min = F.closest_approach(res)
    assert d_min == d.min()
    (star,) = [c for c in ax.collections if c.get_gid() == "closest"]
    np.testing.assert_allclose(star.get_offsets(), [[t_min, d_min]])
    outside = (d < 11.5) | (d > 12.5)
    assert outside.any() and not outside.all()
    highlights = [ln for ln in ax.get_lines() if ln.get_gid() == "violations"]
    pairs_with = [n for n in range(len(PAIRS)) if outside[:, n].any()]
    assert len(highlights) == len(pairs_with)
    for ln, n in zip(highlights, pairs_with):
        np.testing.assert_array_equal(np.isfinite(ln.get_ydata()), outside[:, n])
    (patch,) = [p for p in ax.patches if p.get_label().startswith("safe band")]
    ys = (patch.get_transform() - ax.transData).transform(patch.get_path().vertices)[:, 1]
    np.testing.assert_allclose([ys.min(), ys.max()], [11.5, 12.5])


def test_inputs_against_u_max_of_the_config(rng):
    res = make_result(rng, **{"controller.u_max_mps2": 0.015})
    fig = F.inputs_figure(res)
    for a in range(3):
        bounds = sorted(ln.get_ydata()[0] for ln in fig.axes[a].get_lines() if ln.get_label().startswith("±u_max"))
        assert bounds == [-0.015, 0.015]
        spacecraft = [ln for ln in fig.axes[a].get_lines() if ln.get_label() == "S2"]
        np.testing.assert_allclose(spacecraft[0].get_ydata()[:K], res["input"][:, 1, a])


def test_lyapunov_and_contraction_values(rng):
    res = make_result(rng)
    fig = F.lyapunov_figure(res)
    np.testing.assert_allclose(_lines(fig.axes[0])[3].get_ydata(), res["lyapunov"][:, 3])
    assert fig.axes[1].get_yscale() == "symlog"
    np.testing.assert_allclose(_lines(fig.axes[1])[0].get_ydata(), res["solver/f_l"][:, 0])


def test_solver_fallback_markers_sit_on_the_fallback_steps(rng):
    paths = np.full((K, M), "optimal", dtype=object)
    paths[[3, 10, 11], 1] = "relaxed"
    paths[[20, 40], 3] = "auxiliary"
    res = make_result(rng, paths=paths)
    fig = F.solver_figure(res)
    marks = {c.get_gid(): c.get_offsets() for c in fig.axes[1].collections if (c.get_gid() or "").startswith("fallback")}
    assert set(marks) == {"fallback-0-1-relaxed", "fallback-0-3-auxiliary"}
    np.testing.assert_allclose(marks["fallback-0-1-relaxed"][:, 0], res["time"][[3, 10, 11]])
    np.testing.assert_allclose(marks["fallback-0-3-auxiliary"][:, 0], res["time"][[20, 40]])
    aux = make_result(rng, **{"controller.variant": "auxiliary"})
    assert len(F.solver_figure(aux).axes) == 1  # uhat by design: no fallback panel


def test_solver_fallback_legend_names_each_path_once_and_covers_no_marker(rng):
    # every spacecraft falling back over the whole run, as under f3: the legend listed
    # "auxiliary path" once per spacecraft, drawn over the first spacecraft's markers
    paths = np.full((K, M), "auxiliary", dtype=object)
    paths[: K // 2, 0] = "relaxed"
    fig = F.solver_figure(make_result(rng, paths=paths))
    ax = fig.axes[1]
    legend = ax.get_legend()
    assert sorted(t.get_text() for t in legend.get_texts()) == ["auxiliary path", "relaxed path"]
    fig.canvas.draw()
    box = legend.get_window_extent()
    for c in ax.collections:
        for x, y in ax.transData.transform(c.get_offsets()):
            assert not box.contains(x, y), f"legend covers a marker of {c.get_gid()}"


def test_net_snapshot_mesh_is_drawn_from_the_stored_nodes(rng):
    res = make_result(rng, net=True)
    fig = F.net_snapshots(res, n_snapshots=2)
    first, last = fig.axes[0], fig.axes[1]
    np.testing.assert_allclose(first.collections[0]._segments3d, res["net/node_position0"][res["net/elements"]])
    np.testing.assert_allclose(last.collections[0]._segments3d, res["net/node_position"][-1][res["net/elements"]])
    assert [ax.get_title() for ax in fig.axes] == ["t = 0.0 s", "t = 6.0 s"]
    with pytest.raises(ResultFileError, match="no net data"):
        F.net_snapshots(make_result(rng))


def test_cable_panels_draw_the_step_mean_force_on_each_cables_spacecraft_and_the_sampled_tension(rng):
    """A snap shorter than a step falls between the step-end samples of the tension; the
    step mean of the transmitted force keeps it, so each cable's panel draws both, the
    force of the spacecraft that cable pulls (cables need not be numbered as spacecraft)."""
    res = make_result(rng, net=True)
    res.data["net/cable_spacecraft"] = np.array([2, 0, 3, 1])
    fig = F.net_tension_figure(res)
    force = np.linalg.norm(res["net/force_on_spacecraft"], axis=-1)
    for n, sc in enumerate([2, 0, 3, 1]):
        ax = fig.axes[n]
        assert ax.get_title() == f"cable {n + 1} (to S{sc + 1})"
        solid, dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() in ("-", "--")]
        assert solid.get_linestyle() == "-" and dashed.get_linestyle() == "--"
        np.testing.assert_array_equal(solid.get_ydata(), force[:, sc])
        np.testing.assert_array_equal(dashed.get_ydata(), res["net/cable_tension"][:, n])
        np.testing.assert_allclose(solid.get_xdata(), res["time"][1:])
    # an energy that is zero throughout has no line on the log axis: its legend says so
    res.data["net/energy_kinetic"] = np.ones(K)
    res.data["net/energy_elastic"] = np.zeros(K)
    labels = [t.get_text() for t in F.net_tension_figure(res).axes[-1].get_legend().get_texts()]
    assert labels == ["kinetic", "elastic (0 throughout)"]


def test_labels_from_config_differences(rng):
    a = make_result(rng, "a", **{"disturbance.kind": "f1"})
    b = make_result(rng, "b", **{"disturbance.kind": "f3", "communication.delay_steps": 2})
    assert config_differences([a.config_dict, b.config_dict]) == ["disturbance.kind", "communication.delay_steps"]
    assert run_labels([a, b]) == ["disturbance=f1, delay=0", "disturbance=f3, delay=2"]
    # identical configs: run names; free text (name, description) never makes a difference
    assert run_labels([make_result(rng, "x"), make_result(rng, "y")]) == ["x", "y"]
    many = make_result(rng, "m", **{"disturbance.kind": "f3", "communication.delay_steps": 2,
                                    "simulation.seed": 4, "safety.r_min_m": 9.0})
    assert run_labels([a, many])[1] == "disturbance=f3, delay=2, seed=4 (+1)"


def test_best_marks_and_ratios_to_the_baseline(rng):
    rs = [make_result(rng, f"r{k}", **{"simulation.seed": k}) for k in range(3)]
    labels = run_labels(rs)
    tables = metric_tables(rs, labels, window=0.3, baseline=1)
    acc = {t.key: t for t in tables}["accuracy"]
    centre = [metrics.summary(r)["centre_rms_m"] for r in rs]
    assert acc.best_rows("centre_rms_m") == [int(np.argmin(centre))]
    j = [c.key for c in acc.columns].index("centre_rms_m")
    for i in range(3):
        assert acc.rows[i][j].ratio == pytest.approx(centre[i] / centre[1])
    safety = {t.key: t for t in tables}["safety"]
    mins = [metrics.summary(r)["min_distance_m"] for r in rs]
    assert safety.best_rows("min_distance_m") == [int(np.argmax(mins))]  # larger min distance is better
    single = metric_tables(rs[:1], labels[:1])
    assert all(not c.best and c.ratio is None for t in single for row in t.rows for c in row)


def test_the_auxiliary_law_gets_no_solve_time_mark(rng):
    """It solves nothing: the time of its closed-form input took the best solve-time mark."""
    aux = make_result(rng, "aux", **{"controller.variant": "auxiliary"})
    aux.data["solver/wall_time_s"] = np.full_like(aux.data["solver/wall_time_s"], 1e-6)
    rs = [aux, make_result(rng, "a"), make_result(rng, "b", **{"simulation.seed": 3})]
    effort = {t.key: t for t in metric_tables(rs, run_labels(rs), window=0.3, baseline=1)}["effort"]
    j = [c.key for c in effort.columns].index("solve_ms_median")
    assert effort.rows[0][j].text == "n/a (no solver)" and not effort.rows[0][j].best
    medians = [metrics.summary(r)["solve_ms_median"] for r in rs[1:]]
    assert effort.best_rows("solve_ms_median") == [1 + int(np.argmin(medians))]


def test_best_marks_leave_out_an_interrupted_run(rng):
    """An interrupted run's metrics cover the steps it stored: it got the best tracking error
    of a comparison for having stopped early. Best marks compare complete runs only, and say so."""
    rs = [make_result(rng, f"r{k}", **{"simulation.seed": k}) for k in range(3)]
    centre = [metrics.summary(r)["centre_rms_m"] for r in rs]
    stopped = int(np.argmin(centre))
    rs[stopped].attrs.update(complete=False, status="interrupted")
    acc = {t.key: t for t in metric_tables(rs, run_labels(rs), window=0.3, baseline=0)}["accuracy"]
    others = [k for k in range(3) if k != stopped]
    assert acc.best_rows("centre_rms_m") == [min(others, key=lambda k: centre[k])]
    assert any("compare only the complete runs" in n and "interrupted" in n for n in acc.notes)
    # nor a ratio to the baseline: it printed (×0.176) for the stopped run
    j = [c.key for c in acc.columns].index("centre_rms_m")
    assert [acc.rows[k][j].ratio is None for k in range(3)] == [k == stopped for k in range(3)]
    rs[0].attrs.update(complete=False, status="interrupted")  # a baseline cut short: no ratios at all
    acc = {t.key: t for t in metric_tables(rs, run_labels(rs), window=0.3, baseline=0)}["accuracy"]
    assert all(row[j].ratio is None for row in acc.rows)


def test_runs_that_differ_in_one_item_of_a_list_are_labelled_by_it(rng):
    # a Monte Carlo draw of one initial coordinate spelt out all twelve, crowding the legends
    base = [[0.0, -6.0, 5.0], [0.0, -2.0, 5.0], [0.0, 2.0, 5.0], [0.0, 6.0, 5.0]]
    moved = [row[:] for row in base]
    moved[3][0] = 0.25
    rs = [make_result(rng, "a", **{"formation.initial_positions_m": base}),
          make_result(rng, "b", **{"formation.initial_positions_m": moved})]
    assert run_labels(rs) == ["initial_positions_m.3.0=0", "initial_positions_m.3.0=0.25"]
    # many items apart: the whole value, as before
    shifted = [[x + 1.0 for x in row] for row in base]
    many = [rs[0], make_result(rng, "c", **{"formation.initial_positions_m": shifted})]
    assert run_labels(many)[1].startswith("initial_positions_m=[[1.0,-5.0,6.0]")


def test_baseline_is_found_by_label_or_file_name(rng, runs):
    labels = run_labels(runs)
    assert resolve_baseline(None, runs, labels) == 0
    assert resolve_baseline("variant=dmpc", runs, labels) == 1
    assert resolve_baseline("b.h5", runs, labels) == 1
    with pytest.raises(ReportError, match="variant=dlmpc"):
        resolve_baseline("nope", runs, labels)
    # a run name the runs share picked the first of them without a word
    twins = [make_result(rng, "f3"), make_result(rng, "f3", **{"controller.horizon": 8})]
    with pytest.raises(ReportError, match="baseline 'f3' names 2 of the runs; give a label or file name that names one"):
        resolve_baseline("f3", twins, run_labels(twins))
    assert resolve_baseline("horizon=8", twins, run_labels(twins)) == 1


def test_pdf_table_headers_break_dotted_names_at_their_dots():
    from tsnr_cli.report.document import _Pdf

    assert _Pdf._wrap_header("disturbance.f1.amplitude_mps2", 14) == "disturbance.\nf1.\namplitude_mps2"
    assert _Pdf._wrap_header("disturbance.f1.amplitude_mps2", 13) == "disturbance.\nf1.\namplitude_mps\n2"
    assert _Pdf._wrap_header("formation.initial_positions_m.3.0", 20) == "formation.\ninitial_positions_m.\n3.0"
    assert _Pdf._wrap_header("centre rms [m]", 10) == "centre rms\n[m]"


def test_panels_of_one_quantity_share_one_log_scale(rng):
    """Per-spacecraft and per-pair panels of one quantity have one y scale, so that their
    tick labels agree (a panel spanning under two decades got 2x10^-1 ... 6x10^0 minor
    labels beside decade-only neighbours) and the panels compare at a glance."""
    res = make_result(rng)
    res.data["state"][:, 2, :3] += 50.0  # S3 far off: its panel alone would span other decades
    figs = {"tracking": (F.tracking_error_figure(res), slice(None)),
            "estimation, position": (F.estimation_error_figure(res), slice(0, None, 2)),
            "formation norm": (F.formation_error_figure(res), slice(1, None, 2))}
    for name, (fig, panels) in figs.items():
        limits = {tuple(np.round(np.log10(ax.get_ylim()), 9)) for ax in fig.axes[panels] if ax.get_visible()}
        assert len(limits) == 1, (name, limits)


def test_pdf_title_and_provenance_pages_keep_their_text_apart(rng, tmp_path):
    """A long title wraps inside the page and the provenance pages hold only the blocks that
    fit: three runs with wrapped paths ran into the note at the foot, a long title off the page."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tsnr_cli.report.document import _Pdf
    from tsnr_cli.report.runs import provenance

    pages = []
    doc = _Pdf(tmp_path / "x.pdf", "a title " * 40)
    doc.save = lambda fig: pages.append(fig)
    runs = [make_result(rng, f"run-{k}") for k in range(7)]
    for k, res in enumerate(runs):
        res.path = "/a/very/long/directory/of/results/" * (k % 3 + 1) + f"run-{k}.h5"
        res.attrs["versions"] = json.dumps({name: "10.11.12" for name in (
            "python", "tsnr", "numpy", "scipy", "casadi", "clarabel", "daqp", "numba", "h5py", "pydantic", "jinja2")})
    doc.title_page("Fig 10: estimation errors for A_psi = gamma I, gamma in {0.1, 0.5, 1} " * 3,
                   [(f"run {k}", r) for k, r in enumerate(runs)], "now", ["Figure 1"])
    doc.provenance_pages([provenance(r, f"run {k}") for k, r in enumerate(runs)])
    assert len(pages) >= 4
    for fig in pages:
        FigureCanvasAgg(fig).draw()
        page = fig.bbox
        boxes = [t.get_window_extent() for t in fig.texts if t.get_text().strip()]
        for n, box in enumerate(boxes):
            assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1
            for other in boxes[n + 1:]:
                assert not box.overlaps(other), (fig.texts[n].get_text()[:40], box, other)
    shown = [t.get_text() for fig in pages[1:] for t in fig.texts]
    assert all(f"run {k}" in shown for k in range(7))


def test_the_steady_state_band_survives_the_html_png(rng):
    """The HTML's figures are quantised to 256 colours: the grey window band at alpha 0.12
    was merged with the white ground (every pixel across it 252,252,252), so no HTML report
    showed the window its tables refer to."""
    import base64
    import io
    from collections import Counter

    from PIL import Image

    from tsnr_cli.report.document import _encode_png, _raster

    fig = F.centre_error_figure(make_result(rng))
    png = Image.open(io.BytesIO(base64.b64decode(_encode_png(_raster(fig))[0]))).convert("RGB")
    img = np.asarray(png)
    ax = fig.axes[0]
    t = make_result(rng)["time"]

    def modal_colour(t_at):  # the commonest colour of a pixel column through the panel at time t_at
        x, _ = ax.transData.transform((t_at, 0.0))
        y0, y1 = ax.transAxes.transform((0, 0))[1], ax.transAxes.transform((0, 1))[1]
        col = img[img.shape[0] - int(y1):img.shape[0] - int(y0), int(x)]
        return np.array(Counter(map(tuple, col)).most_common(1)[0][0], dtype=float)

    inside, outside = modal_colour(t[-1] - 0.1 * (t[-1] - t[0])), modal_colour(t[0] + 0.3 * (t[-1] - t[0]))
    assert np.abs(inside - outside).max() >= 10, (inside, outside)


def test_sweep_log_axes_label_their_ticks_without_mathtext():
    """The sweep report's log axes took matplotlib's default tick labels, mathtext ($10^{-1}$),
    which needs the STIX and Computer Modern fonts: with a font cache that lacks them every
    sweep report printed some twenty findfont warnings."""
    from tsnr_cli.report.sweep import SweepRun, axis_figure, solver_time_figure

    def labels(fig):
        fig.canvas.draw()
        return [t.get_text() for ax in fig.axes for t in [*ax.get_xticklabels(), *ax.get_yticklabels(),
                                                          *ax.get_xticklabels(minor=True), *ax.get_yticklabels(minor=True)]]

    runs = [SweepRun({"run": f"r{i}"}, {"a": i}, {"centre_rms_m": 10.0 ** -i, "formation_rms_m": 10.0 ** i,
                                                  "min_distance_m": 1.0, "fallback_share": 0.0}, Path("x"), True)
            for i in range(3)]
    texts = labels(axis_figure(runs, "a")) + labels(solver_time_figure(np.logspace(-2, 1, 200)))
    assert any("10" in t for t in texts) and not any("$" in t for t in texts), texts
