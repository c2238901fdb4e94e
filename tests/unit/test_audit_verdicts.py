"""The audit's arithmetic: bisection of a flip, what it would take, what a verdict rests on,
and the audit file's checks (one line with file:line)."""

import math

import pytest

from tsnr_cli.errors import ConfigError
from tsnr_cli.experiments.audit import BISECT_RUNS, bisect, load_audit, rests_on, what_it_takes


def test_bisection_brackets_a_synthetic_monotone_flip_geometrically():
    calls = []

    def holds(v):
        calls.append(v)
        return v >= 0.37

    b = bisect(0.1, 1.0, holds, geometric=True)
    assert b.start == (0.1, 1.0) and b.runs == BISECT_RUNS          # 10 % of a decade takes more than 3
    assert b.lo < 0.37 <= b.hi and math.isclose(b.at, math.sqrt(b.lo * b.hi))
    # each point is the geometric mean of the bracket before it
    assert math.isclose(calls[2], math.sqrt(0.1 * 1.0))
    assert [v for v, _ in b.probes] == calls[2:]


def test_bisection_stops_at_ten_percent_of_the_bracket_and_at_neighbouring_integers():
    # linear: the bracket halves each time, so the three-run limit ends it at 1/8
    b = bisect(0.0, 1.0, lambda v: v > 0.3)
    assert b.runs == 3 and b.hi - b.lo == pytest.approx(0.125) and b.lo <= 0.3 < b.hi
    # an integer axis ends once the flip lies between two neighbouring integers
    b = bisect(2, 8, lambda n: n >= 5, integer=True)
    assert (b.lo, b.hi) == (4, 5) and b.at == 4.5 and b.runs == 2
    assert all(isinstance(v, int) for v, _ in b.probes)


def _scan(axis, values, holds, flips=()):
    return {"axis": axis, "values": values, "holds": holds, "flips": list(flips), "skipped": None}


def test_what_it_takes_lists_single_changes_nearest_first_then_cells_no_single_change_explains():
    base = {"u": 0.02, "m": 20, "plant": "net"}
    scans = [_scan("u", [0.005, 0.02, 0.2], [False, False, True],
                   [{"between": [0.02, 0.2], "at": 0.07, "probes": [[0.063, True], [0.036, False]]}]),
             _scan("m", [5, 20, 200], [False, False, False]),
             _scan("plant", ["net", "discrete"], [False, True])]
    maps = [{"axes": ["m", "u"], "values": [[5, 20, 200], [0.005, 0.02, 0.2]], "skipped": None,
             "holds": [[True, False, True], [False, False, True], [False, False, False]]}]
    takes = what_it_takes(scans, maps, base)
    sets = [t["set"] for t in takes]
    # a categorical change counts 1, u = 0.063 (a bisection point) ln 3.15 = 1.15, u = 0.2 ln 10
    assert sets[:3] == [{"plant": "discrete"}, {"u": 0.063}, {"u": 0.2}]
    assert [t["distance"] for t in takes[:3]] == sorted(t["distance"] for t in takes[:3])
    assert math.isclose(takes[1]["distance"], math.log(0.063 / 0.02))
    # the cell (m 5, u 0.005) holds though neither m = 5 nor u = 0.005 does alone; (5, 0.2)
    # is explained by u = 0.2 alone, and cells on the base row or column are scans
    assert sets[3:] == [{"m": 5, "u": 0.005}]
    assert math.isclose(takes[3]["distance"], math.log(4) + math.log(4))


def test_rests_on_names_the_axes_that_flip_with_the_nearest_flip_first():
    base = {"u": 0.02, "m": 20, "plant": "net"}
    scans = [_scan("u", [0.002, 0.02, 0.2], [False, True, False],
                   [{"between": [0.002, 0.02], "at": 0.004}, {"between": [0.02, 0.2], "at": 0.05}]),
             _scan("m", [5, 20, 200], [True, True, True]),
             _scan("plant", ["net", "discrete"], [True, False], [{"between": ["net", "discrete"], "at": None}])]
    assert rests_on(scans, base) == [{"axis": "u", "nearest_flip": 0.05}, {"axis": "plant", "nearest_flip": None}]


@pytest.mark.parametrize("text, where, message", [
    ("axes:\n  net.spacecraft_mass_kg: {values: [10, 20], provenance: guess}\n", ":2:", "provenance: must be one of"),
    ("claims: [1, 12]\naxes:\n  net.spacecraft_mass_kg: {values: [10, 20], provenance: ours}\n", ":1:", "claims"),
    ("axes:\n  net.spacecraft_mass_kg: {values: [10, 20], provenance: ours}\nmaps:\n  - [net.spacecraft_mass_kg, "
     "controller.horizon]\n", ":4:", "controller.horizon is not declared under axes"),
    ("axis:\n  net.spacecraft_mass_kg: {values: [10], provenance: ours}\n", ":1:", "did you mean 'axes'"),
    ("axes:\n  net.spacecraft_mass_kg: {values: [10], provenance: ours}\n", ":2:", "at least two distinct values"),
    # a misspelt key of an axis read as the generic shape message
    ("axes:\n  net.spacecraft_mass_kg:\n    vals: [10, 20]\n    provenance: ours\n", ":3:",
     "axes.net.spacecraft_mass_kg.vals: unknown key; did you mean 'values'?"),
    ("axes:\n  net.spacecraft_mass_kg: {values: [10, 20], provenance: ours, bse: 10}\n", ":2:",
     "axes.net.spacecraft_mass_kg.bse: unknown key; did you mean 'base'?"),
    # it said "empty config (no settings); to run the defaults, write `extends: base.yaml`"
    ("# nothing yet\n", ": empty audit file", "an audit scans at least one axis"),
])
def test_the_audit_file_is_checked_with_file_and_line(tmp_path, text, where, message):
    path = tmp_path / "audit.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_audit(path)
    assert str(err.value).startswith(f"{path}{where}") and message in str(err.value), str(err.value)


def test_an_experiment_config_given_as_the_audit_file_is_named_as_such(configs_dir):
    with pytest.raises(ConfigError) as err:
        load_audit(configs_dir / "f3.yaml")
    assert str(err.value) == (f"{configs_dir / 'f3.yaml'}: an experiment config, not an audit file; `tsnr run "
                              f"{configs_dir / 'f3.yaml'}` runs it, and `tsnr audit` takes a file of claims, set, axes, "
                              "maps (example: tsnr audit configs/paper/audit.yaml)")


def _summary_doc(fragile):
    rests = [{"axis": f"axis{i}", "nearest_flip": 0.1 * i} for i in range(1, 7)]
    takes = [{"set": {"controller.u_max_mps2": 0.005946}, "distance": 0.5}]
    return {"runs": 3, "computed": 0, "wall_time_s": 1.0, "claims": [
        {"id": 3, "text": "claim three", "at_paper": {"holds": True, "fragile": fragile}, "rests_on": rests,
         "what_it_takes": []},
        {"id": 6, "text": "claim six", "at_paper": {"holds": False, "fragile": False}, "rests_on": [],
         "what_it_takes": takes}]}


def test_format_summary_flags_a_fragile_verdict_as_the_html_does():
    from tsnr_cli.experiments.audit import format_summary

    # it said "holds at the base point" where the HTML and audit.json said fragile
    assert "3  holds (fragile) at the base point  claim three" in format_summary(_summary_doc(True))
    assert "3  holds at the base point  claim three" in format_summary(_summary_doc(False))


def test_format_summary_says_how_many_entries_it_leaves_out():
    from tsnr_cli.experiments.audit import format_summary

    text = format_summary(_summary_doc(False), top=4)
    # the list was cut to three without a word: the HTML's other entries looked absent
    assert "rests on: axis1 (flips at 0.1); axis2 (flips at 0.2); axis3 (flips at 0.3); axis4 (flips at 0.4); " \
           "... and 2 more (see the HTML)" in text
    assert "would hold with: controller.u_max_mps2 = 0.005946\n" in text
    assert "more" not in format_summary(_summary_doc(False), top=6)


def test_claim_numbers_and_the_run_count_read_as_what_they_are():
    from tsnr_cli.report.audit import computed_text
    from tsnr_cli.report.tables import numbers_text

    # "(claims 1-5)" titled the verdicts of claims [1, 5]
    assert numbers_text([1, 5]) == "1, 5" and numbers_text([1, 2, 7]) == "1, 2, 7" and numbers_text([4]) == "4"
    assert numbers_text([1, 2, 3, 4, 5]) == "1-5"
    # "39 computed by this audit, the others reused" when none was reused
    assert computed_text({"runs": 39, "computed": 39}) == "all computed by this audit"
    assert computed_text({"runs": 39, "computed": 0}) == "all reused"
    assert computed_text({"runs": 39, "computed": 3}) == "3 computed by this audit, the others reused"
