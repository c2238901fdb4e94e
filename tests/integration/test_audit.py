"""`tsnr audit` end to end on a small audit (2 claims, 2 axes x 2 values, short net runs):
the JSON document against its schema, the runs shared through the run store, the HTML in
headless Chromium, and the link from `tsnr reproduce`'s summary."""

import json
import shutil
from pathlib import Path

import pytest

from tsnr_cli.experiments.audit import METRIC_NAMES, verdict_words

REPO = Path(__file__).resolve().parents[2]
SMALL = """\
claims: [2, 4]
set: {simulation.duration_s: 2.0, output.record_prediction: false}
axes:
  net.spacecraft_mass_kg: {values: [10, 60], provenance: ours}
  controller.u_max_mps2: {values: [0.01, 0.05], provenance: paper}
maps:
  - [controller.u_max_mps2, net.spacecraft_mass_kg]
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    from typer.testing import CliRunner

    from tsnr_cli.cli import app

    tmp = tmp_path_factory.mktemp("audit")
    audit = tmp / "small.yaml"
    audit.write_text(SMALL)
    args = ["audit", str(audit), "--configs", str(REPO / "configs" / "paper"), "--out", str(tmp / "out"),
            "--html", str(tmp / "audit.html"), "--json", "--jobs", "2"]
    res = CliRunner().invoke(app, args, catch_exceptions=False)
    assert res.exit_code == 0, res.stderr
    again = CliRunner().invoke(app, args + ["--pdf"], catch_exceptions=False)   # all stored: nothing computed
    return {"doc": json.loads(res.stdout), "again": json.loads(again.stdout), "tmp": tmp, "stderr": res.stderr}


def _is_metric(m):
    return isinstance(m, dict) and isinstance(m["name"], str) and (m["value"] is None or isinstance(m["value"], float))


def test_the_json_document_has_the_documented_schema(small):
    doc = small["doc"]
    assert doc["version"] == 1 and doc["quick"] is False
    assert doc["base_point"] == {"net.spacecraft_mass_kg": 20.0, "controller.u_max_mps2": 0.02}
    assert [c["id"] for c in doc["claims"]] == [2, 4]
    assert isinstance(doc["runs"], int) and doc["runs"] > 0 and isinstance(doc["wall_time_s"], float)
    for c in doc["claims"]:
        assert isinstance(c["text"], str)
        assert set(c["threshold"]) == {"comparison", "value"} and isinstance(c["threshold"]["value"], float)
        assert isinstance(c["at_paper"]["holds"], bool) and isinstance(c["at_paper"]["fragile"], bool)
        assert _is_metric(c["at_paper"]["metric"])
        assert [s["axis"] for s in c["scans"]] == ["net.spacecraft_mass_kg", "controller.u_max_mps2"]
        for s in c["scans"]:
            # the base point's value joins the scanned ones, in order
            assert s["values"] == sorted(s["values"]) and len(s["values"]) == 3 and s["skipped"] is None
            assert s["provenance"] in ("ours", "paper")
            assert len(s["holds"]) == len(s["fragile"]) == len(s["metric"]) == 3
            assert all(isinstance(h, bool) for h in s["holds"]) and all(_is_metric(m) for m in s["metric"])
            flips = [(a, b) for a, b, ha, hb in zip(s["values"], s["values"][1:], s["holds"], s["holds"][1:]) if ha != hb]
            assert [tuple(f["between"]) for f in s["flips"]] == flips
            for f in s["flips"]:
                assert min(f["between"]) < f["at"] < max(f["between"]) and len(f["probes"]) <= 3
            # the scan's value at the base point is the verdict at the base point
            i = s["values"].index(doc["base_point"][s["axis"]])
            assert s["holds"][i] == c["at_paper"]["holds"]
        (m,) = c["maps"]
        assert m["axes"] == ["controller.u_max_mps2", "net.spacecraft_mass_kg"]
        assert len(m["holds"]) == len(m["values"][0]) == 3 and all(len(r) == 3 for r in m["holds"])
        assert all(_is_metric(x) for row in m["metric"] for x in row)
        # map row i, column j: values[0][i] with values[1][j]; the scans are its base row and column
        mass = next(s for s in c["scans"] if s["axis"] == "net.spacecraft_mass_kg")
        assert m["holds"][1] == mass["holds"]
        for t in c["what_it_takes"]:
            assert isinstance(t["set"], dict) and isinstance(t["distance"], float)
        for r in c["rests_on"]:
            assert set(r) == {"axis", "nearest_flip"}
        assert (c["what_it_takes"] == []) or not c["at_paper"]["holds"]
        assert (c["rests_on"] == []) or c["at_paper"]["holds"]


def test_runs_are_shared_between_claims_and_reused_by_the_next_audit(small):
    import h5py

    doc, again = small["doc"], small["again"]
    # claim 4's run with embedding is claim 2's run: computed once, stored under both names
    (two,), (on, off) = (c["at_paper"]["files"] for c in doc["claims"])
    with h5py.File(two) as a, h5py.File(on) as b, h5py.File(off) as c:
        assert ("computed_as" in a.attrs) != ("computed_as" in b.attrs) and "computed_as" not in c.attrs
        assert (a["state"][...] == b["state"][...]).all()
    assert doc["computed"] > 0 and again["computed"] == 0
    strip = lambda d: [{k: v for k, v in c.items()} for c in d["claims"]]  # noqa: E731
    assert strip(again) == strip(doc)


def test_the_pdf_has_a_summary_page_then_every_scan_and_map(small):
    from pypdf import PdfReader

    pages = [" ".join(p.extract_text().split()) for p in PdfReader(small["tmp"] / "audit.pdf").pages]
    claims = small["doc"]["claims"]
    # what was audited and how to read the plots, the verdicts as a table, then a page per
    # claim (its 2 scans and 1 map); the first page was the terminal's summary in monospace
    first = pages[0]
    assert "what each verdict rests on" in first and f"{small['doc']['runs']} distinct runs" in first
    assert "dashed: flip points" in first and "base point" in first
    table = pages[1]
    for c in claims:
        assert f"{c['id']}. " in table and verdict_words(c["at_paper"]) in table
    assert len(pages) == 2 + len(claims)
    for page, c, raw in zip(pages[2:], claims, PdfReader(small["tmp"] / "audit.pdf").pages[2:]):
        assert f"Claim {c['id']}: {c['text']}" in page and "page" in page
        # the scans' axes and the map's two axes label the plots of that claim's page
        for axis in [s["axis"] for s in c["scans"]] + list(c["maps"][0]["axes"]):
            assert axis in page, (c["id"], axis)
        # how to read them, in the claim's own metric
        assert f"dotted: the claim's threshold on {METRIC_NAMES[c['id']]}" in page and "framed: the base point" in page
        assert abs(float(raw.mediabox.width) - 841.68) < 1   # A4 landscape, as the other documents


def test_an_axis_the_claims_figure_varies_is_skipped_with_its_reason(tmp_path, cli):
    audit = tmp_path / "a.yaml"
    audit.write_text("claims: [5]\nset: {simulation.duration_s: 1.0, simulation.plant: discrete}\naxes:\n"
                     "  communication.delay_steps: {values: [0, 1], provenance: paper}\n"
                     "  controller.u_max_mps2: {values: [0.02, 0.05], provenance: paper}\n")
    code, out, err = cli("audit", audit, "--configs", REPO / "configs" / "paper", "--out", tmp_path / "out",
                         "--html", tmp_path / "a.html", "--json")
    assert code == 0, err
    (c,) = json.loads(out)["claims"]
    delay, umax = c["scans"]
    assert "varies communication.delay_steps" in delay["skipped"] and delay["holds"] == []
    assert umax["skipped"] is None and len(umax["holds"]) == 2
    assert "varies communication.delay_steps" in (tmp_path / "a.html").read_text()


def test_reproduce_links_an_audit_of_the_same_code_and_configs_only(small, tmp_path):
    from tsnr_cli.experiments.audit import audit_link

    configs = tmp_path / "configs" / "paper"
    shutil.copytree(REPO / "configs", tmp_path / "configs")
    doc = dict(small["doc"])
    from tsnr_cli.experiments.audit import configs_fingerprint

    doc["configs_sha256"] = configs_fingerprint(configs, Path(doc["audit_file"]))
    doc["html"] = str(small["tmp"] / "audit.html")
    assert doc["set"] == {"simulation.duration_s": 2.0, "output.record_prediction": False}
    stored = tmp_path / "audit.json"
    summary_dir = tmp_path / "reports" / "paper"
    summary_dir.mkdir(parents=True)
    # its set shortens the runs: it is no audit of the runs reproduce judges
    stored.write_text(json.dumps(doc))
    assert audit_link(configs, summary_dir, False, [2, 4], stored) is None
    stored.write_text(json.dumps({**doc, "set": {}}))
    link = audit_link(configs, summary_dir, False, [2, 4], stored)
    assert link is not None and (summary_dir / link).resolve() == (small["tmp"] / "audit.html").resolve()
    assert audit_link(configs, summary_dir, True, [2, 4], stored) is None     # another mode
    assert audit_link(configs, summary_dir, False, [2, 3, 4], stored) is None  # a claim it did not audit
    (configs / "fig09_delay.yaml").write_text((configs / "fig09_delay.yaml").read_text() + "# changed\n")
    assert audit_link(configs, summary_dir, False, [2, 4], stored) is None
    assert audit_link(configs, summary_dir, False, [2, 4], tmp_path / "missing.json") is None


def test_the_audit_document_renders_in_headless_chromium(small, tmp_path, chromium):
    page, requests = chromium.open((small["tmp"] / "audit.html").as_uri())
    widths = page.evaluate("[...document.images].map(i => i.complete ? i.naturalWidth : 0)")
    scans = page.evaluate("[...document.querySelectorAll('figure[data-scan]')].map(f => f.dataset.scan)")
    cells = page.evaluate("[...document.querySelectorAll('table.heat td')].length")
    base = page.evaluate("[...document.querySelectorAll('table.heat td.base')].length")
    links = page.evaluate("[...document.querySelectorAll('table.heat td a')].map(a => a.href)")
    page.screenshot(path=str(tmp_path / "audit.png"), full_page=True)
    assert requests == []
    assert len(widths) == 4 and all(w > 0 for w in widths)   # a plot per scan, per claim
    assert scans == ["net.spacecraft_mass_kg", "controller.u_max_mps2"] * 2
    assert cells == 2 * 9 and base == 2
    assert len(links) == 18 and all(Path(l.removeprefix("file://")).is_file() for l in links)


def test_morris_screening_ranks_the_numeric_axes_by_their_effect(tmp_path, cli):
    pytest.importorskip("SALib", reason="--screen morris needs the audit extra (SALib)")
    audit = tmp_path / "m.yaml"
    audit.write_text("claims: [2]\nset: {simulation.duration_s: 1.0, simulation.plant: discrete}\naxes:\n"
                     "  controller.u_max_mps2: {values: [0.005, 0.2], provenance: paper}\n"
                     "  net.spacecraft_mass_kg: {values: [10, 60], provenance: ours}\n"
                     "  controller.variant: {values: [dlmpc, dmpc], provenance: ours}\n")
    code, out, err = cli("audit", audit, "--configs", REPO / "configs" / "paper", "--out", tmp_path / "out",
                         "--html", tmp_path / "m.html", "--json", "--screen", "morris", "--trajectories", "3")
    assert code == 0, err
    (c,) = json.loads(out)["claims"]
    ranked = c["screening"]
    # the numeric axes only; on the discrete plant the spacecraft mass changes nothing
    assert [r["axis"] for r in ranked] == ["controller.u_max_mps2", "net.spacecraft_mass_kg"]
    assert ranked[0]["mu_star"] > 0 and ranked[1]["mu_star"] == 0 and ranked[1]["sigma"] == 0
    assert "Morris screening" in err


def test_the_screening_without_salib_is_refused_before_any_run(tmp_path, cli, monkeypatch):
    # it said so after computing every scan (39 runs for a small audit, 19 min for the full one)
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "SALib" else find_spec(name, *a))
    code, _, err = cli("audit", "--quick", "--screen", "morris", "-o", tmp_path / "never")
    assert code == 2 and err.strip() == ("tsnr: error: --screen morris needs SALib: pip install '.[audit]' in tsnr's "
                                         "repository (or pip install SALib)")
    assert not (tmp_path / "never").exists()


def test_trajectories_without_the_screening_is_refused(tmp_path, cli):
    # it was accepted and ignored: the audit ran its scans without any screening
    code, _, err = cli("audit", "--quick", "--trajectories", "3", "-o", tmp_path / "never")
    assert code == 2 and err.strip() == ("tsnr: error: --trajectories 3: only the screening uses trajectories "
                                         "(example: --screen morris --trajectories 3)")
    assert not (tmp_path / "never").exists()


def test_the_overview_carries_the_fragile_flag_and_counts_what_it_leaves_out(tmp_path):
    from pypdf import PdfReader

    from tsnr_cli.report.audit import write_audit_document

    metric = {"name": "settling time [s]", "value": 4.2, "measured": "estimation error settles after 4.2 s"}
    doc = {"quick": True, "runs": 1, "computed": 0, "wall_time_s": 1.0, "audit_file": "a.yaml", "base_point": {},
           "code": {"git_commit": None}, "claims": [
               {"id": 3, "text": "claim three", "at_paper": {"holds": True, "fragile": True, "metric": metric,
                                                             "files": []},
                "scans": [], "maps": [], "what_it_takes": [],
                "rests_on": [{"axis": f"axis{i}", "nearest_flip": float(i)} for i in range(1, 7)]}]}
    html, pdf = write_audit_document(doc, tmp_path / "a.html", pdf=True)
    text = html.read_text()
    row = text[text.index('<tr data-claim="3">'):]
    row = row[:row.index("</tr>")]
    assert "holds (fragile)" in row and "axis4" in row and "axis5" not in row
    assert '... and 2 more (<a href="#claim3">all below</a>)' in row
    section = text[text.index('<section id="claim3"'):]
    assert "holds (fragile)</span>" in section and "<code>axis6</code>" in section
    # the PDF's verdicts said "holds at the base point" and cut the list unsaid
    table = " ".join(PdfReader(pdf).pages[1].extract_text().split())
    assert "3. claim three holds (fragile) rests on: axis1 (flips at 1)" in table
    assert "... and 2 more (see the HTML)" in table and "axis5" not in table


def _flat_scan():
    values = [0.09, 0.3, 0.9]
    return {"axis": "net.substep_safety", "values": values, "holds": [False] * 3, "fragile": [False] * 3,
            "flips": [], "metric": [{"name": "m", "value": v, "measured": ""} for v in (1.47325, 1.47340, 1.47355)]}


def test_scan_plots_tick_the_values_themselves_and_draw_the_threshold():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tsnr_cli.report.audit import scan_figure
    from tsnr_cli.report.style import styled

    with styled():
        fig = scan_figure(_flat_scan(), 0.9, "largest steady-state RMS [m]")
        FigureCanvasAgg(fig).draw()
        ax = fig.axes[0]
        # the ticks read 2.5 ... 4.0 under an offset of 1e-4+1.473
        assert ax.yaxis.get_offset_text().get_text() == ""
        assert all(t.get_text().startswith("1.473") for t in ax.get_yticklabels() if t.get_text())
        assert ax.yaxis.label.get_fontsize() >= 9 and ax.get_yticklabels()[0].get_fontsize() >= 9
        fig = scan_figure(_flat_scan(), 0.9, "largest steady-state RMS [m]", ("<", 0.1))
        FigureCanvasAgg(fig).draw()
        ax = fig.axes[0]
    # the claim's threshold, labelled, in view with the points
    (line,) = [ln for ln in ax.get_lines() if list(ln.get_ydata()) == [0.1, 0.1]]
    assert ax.get_ylim()[0] <= 0.1 and [t.get_text() for t in ax.texts] == ["holds below 0.1"]


def test_a_count_is_drawn_on_whole_numbers_from_zero_and_whole_values_are_ticked_as_they_are():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tsnr_cli.report.audit import scan_figure
    from tsnr_cli.report.style import styled

    scan = {"axis": "communication.delay_steps", "values": [0, 1, 2, 4], "holds": [True] * 4, "fragile": [False] * 4,
            "flips": [], "metric": [{"name": "violating samples", "value": 0.0, "measured": ""}] * 4}
    with styled():
        fig = scan_figure(scan, 0, "violating samples", ("=", 0.0), count=True)
        FigureCanvasAgg(fig).draw()
    ax = fig.axes[0]
    # every count 0 was drawn on an axis from -0.04 to 0.04, delay steps ticked at 0.5, 1.5 ...
    low, high = ax.get_ylim()
    assert low < 0 < 1 <= high and low > -0.1
    assert all(float(t).is_integer() for t in ax.get_yticks() if low <= t <= high)
    assert list(ax.get_xticks()) == [0, 1, 2, 4]


def test_the_drawn_thresholds_decide_the_verdicts_of_the_scans(small):
    import operator

    from tsnr_cli.experiments.audit import metric_threshold

    compare = {"<": operator.lt, "<=": operator.le, "=": operator.eq}
    for c in small["doc"]["claims"]:
        op, bound = c["threshold"]["comparison"], c["threshold"]["value"]
        assert (op, bound) == metric_threshold(c["id"])
        for s in c["scans"]:
            assert s["holds"] == [compare[op](m["value"], bound) for m in s["metric"]], (c["id"], s["axis"])


def test_the_document_draws_the_thresholds_the_audit_stored(small, tmp_path, monkeypatch):
    """An audit.json keeps what its verdicts were judged against: the plots draw that, not
    today's constants; a document from before thresholds were stored takes today's."""
    import copy

    from tsnr_cli.experiments.audit import metric_threshold
    from tsnr_cli.report import audit as report

    drawn = []
    real = report.scan_figure
    monkeypatch.setattr(report, "scan_figure", lambda *a: drawn.append(a[3]) or real(*a))
    doc = copy.deepcopy(small["doc"])
    for c in doc["claims"]:
        c["threshold"]["value"] = 0.123
    report.write_audit_document(doc, tmp_path / "a.html")
    assert drawn and set(drawn) == {(c["threshold"]["comparison"], 0.123) for c in doc["claims"]}
    drawn.clear()
    for c in doc["claims"]:
        del c["threshold"]
    report.write_audit_document(doc, tmp_path / "b.html")
    assert set(drawn) == {metric_threshold(c["id"]) for c in doc["claims"]}


def test_the_audit_says_what_every_run_was_set_to(small):
    """Its header said 'full runs' of 2-s runs, and neither it nor audit.json kept the set."""
    from tsnr_cli.experiments.audit import format_summary

    html = (small["tmp"] / "audit.html").read_text()
    assert "full runs" not in html and "every run with <code>set:" in html and "simulation.duration_s" in html
    assert format_summary(small["doc"]).splitlines()[0] == (
        "every run with set: simulation.duration_s=2.0, output.record_prediction=False")


def test_a_metric_next_to_its_threshold_shows_its_side():
    """A heatmap cell read '1' for a ratio of 0.99999994 that holds against '< 1'."""
    from tsnr_cli.report.audit import value_text

    assert value_text(0.99999994, ("<", 1.0)) == "0.9999999" and value_text(0.9731, ("<", 1.0)) == "0.9731"
    assert value_text(12.0, ("=", 0.0)) == "12" and value_text(3, ("=", 0.0)) == "3"


def test_a_bisection_point_the_schema_refuses_stops_its_bracket_not_the_audit(tmp_path, cli):
    """Between 3 s and the base's 100 s the geometric midpoint 17.3205 s is no multiple of
    dt: the audit failed after its first round, blaming a value nobody wrote."""
    audit = tmp_path / "a.yaml"
    audit.write_text("claims: [1]\naxes:\n  simulation.duration_s: {values: [2, 3], provenance: ours}\n")
    code, out, err = cli("audit", audit, "--configs", REPO / "configs" / "paper", "--out", tmp_path / "out",
                         "--html", tmp_path / "a.html", "--json", "--jobs", "2")
    assert code == 0, err
    (scan,) = json.loads(out)["claims"][0]["scans"]
    assert scan["values"] == [2, 3, 100.0] and len(scan["holds"]) == 3


def test_a_base_against_the_figure_configs_own_value_is_refused(tmp_path, cli):
    # the document labelled 0.03 the base point while the base point's runs ran the configs' 0.02
    audit = tmp_path / "a.yaml"
    audit.write_text("claims: [2]\naxes:\n  controller.u_max_mps2: {values: [0.01, 0.05], provenance: paper, base: 0.03}\n")
    code, _, err = cli("audit", audit, "--quick", "--configs", REPO / "configs" / "paper", "-o", tmp_path / "out")
    assert code == 2 and err.startswith(f"tsnr: error: {audit}:3: axes.controller.u_max_mps2.base: 0.03, but the "
                                        "figure configs set 0.02")
    assert not (tmp_path / "out").exists()


def test_an_audit_away_from_the_figure_configs_says_how_to_point_at_them(tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.yaml").write_text("claims: [2]\naxes:\n  controller.horizon: {values: [4, 8], provenance: paper}\n")
    code, _, err = cli("audit", "a.yaml", "--quick", "-o", tmp_path / "out")
    assert code == 2 and "figure config not found" in err and "--configs" in err


def test_a_missing_audit_file_says_where_it_was_looked_for(tmp_path, cli, monkeypatch):
    # outside the repository root the default file is not found: say so, as reproduce does
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("audit", "--quick")
    assert code == 2 and err.strip() == ("tsnr: error: configs/paper/audit.yaml: no such audit file; run from the "
                                         "repository root or name one (example: tsnr audit configs/paper/audit.yaml)")


def test_a_map_of_a_misspelt_axis_names_the_declared_spelling(tmp_path, cli):
    # it said only "not declared under axes", never naming the typo two lines above
    audit = tmp_path / "a.yaml"
    audit.write_text("claims: [1]\naxes:\n  net.spacecraft_mas_kg: {values: [20, 40], provenance: paper}\n"
                     "  controller.u_max_mps2: {values: [0.02, 0.05], provenance: paper}\n"
                     "maps:\n  - [net.spacecraft_mass_kg, controller.u_max_mps2]\n")
    code, _, err = cli("audit", audit, "--quick", "--configs", REPO / "configs" / "paper", "-o", tmp_path / "out")
    assert code == 2 and err.strip() == (f"tsnr: error: {audit}:6: maps.0: net.spacecraft_mass_kg is not declared under "
                                         f"axes; axes declares net.spacecraft_mas_kg ({audit}:3): is one of them misspelt?")


def test_a_variant_fig_13_compares_with_is_refused_as_the_proposed_method(tmp_path, cli):
    # `tsnr reproduce --variant dmpc` refused it and the audit ran it (38 runs), judging claim
    # 8 with dmpc compared with itself
    audit = tmp_path / "a.yaml"
    audit.write_text("claims: [4, 8]\nset: {controller.variant: dmpc}\n"
                     "axes:\n  controller.horizon: {values: [6, 8], provenance: paper}\n")
    code, _, err = cli("audit", audit, "--quick", "--configs", REPO / "configs" / "paper", "-o", tmp_path / "out")
    assert code == 2 and err.strip() == (
        f"tsnr: error: {audit}:2: set.controller.variant: dmpc: one of the methods fig 13 compares the proposed one "
        "with (dlmpc-nominal, dmpc, auxiliary), so it cannot take its place; valid example: set: {controller.variant: "
        "dlmpc-certified}")
    assert not (tmp_path / "out").exists()
