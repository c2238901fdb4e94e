"""The dlmpc-certified variant from the command line: `tsnr check` and `tsnr reproduce --variant`."""

import json
from pathlib import Path

import pytest

from tsnr_cli.experiments import reproduce as rp


def test_check_of_the_certified_variant_prints_rho_bands_and_the_level_set(cli, configs_dir):
    code, out, err = cli("check", configs_dir / "f3.yaml", "--set", "controller.variant=dlmpc-certified", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["theorem1_holds"] and all(a["rho"] > 0 for a in doc["agents"])
    assert doc["pairs"] and all(p["nonempty"] and p["lo"] < p["hi"] for p in doc["pairs"])
    sat = doc["saturation"]
    assert sat["level"] > 0 and len(sat["initial"]) == 4 and sat["initial_inside"] == [False] * 4
    code, out, _ = cli("check", configs_dir / "f3.yaml", "--set", "controller.variant=dlmpc-certified")
    assert "Theorem 1 conditions HOLD for every agent." in out and "Auxiliary law unsaturated on V <=" in out
    code, out, _ = cli("check", configs_dir / "f3.yaml")
    assert "DO NOT HOLD" in out


def test_reproduce_with_a_variant_replaces_only_the_proposed_method(configs_dir, tmp_path):
    studies = rp.load_studies(configs_dir / "paper", ["fig08_embedding.yaml", "fig13_variants.yaml"], tmp_path, True)
    swapped = rp.with_variant(studies, "dlmpc-certified")
    before = {s.name: s.config.controller for st in studies for s in st.specs}
    after = {s.name: s.config.controller for st in swapped for s in st.specs}
    assert after.keys() == before.keys()
    for name, c in after.items():
        if before[name].variant == "dlmpc":
            assert c.variant == "dlmpc-certified"
        else:
            assert c.variant == before[name].variant and c == before[name]
    # fig 8's "embedding on" is the variant's own embedding, "off" stays off
    assert after["fig08-embedding-on"].embedding_mode() == "horizon"
    assert after["fig08-embedding-off"].embedding_mode() == "off"
    assert after["fig08-embedding-on"].design("terminal_cost") == "dare"
    # what each run records it was asked for loads it again: the embedding it was given
    # included (the file said embedding true and variant certified, which loads as 'first')
    from tsnr_cli.config.loading import dump_config, load_study

    for st in swapped:
        for spec in st.specs:
            again = load_study(st.config, spec.overrides, axes_overridable=True, label=spec.label)
            assert dump_config(again[0].config) == dump_config(spec.config), spec.name


def test_reproduce_with_the_variant_judges_every_claim(cli, configs_dir, tmp_path):
    """The whole command: claim 4 looked up fig 8's embedding-on run as True, while under the
    variant it records 'horizon', and the command ended in a KeyError traceback."""
    code, out, err = cli("reproduce", "--variant", "dlmpc-certified", "--quick", "--no-report", "--configs",
                         configs_dir / "paper", "--out", tmp_path / "rv")
    assert code == 0, err
    rows = [line.split()[0] for line in out.splitlines() if line[:5].strip().isdigit()]
    assert rows == [str(n) for n in range(1, 10)], out
    assert "variant: tracking RMS" in out and "with, " in out     # claim 4's measured line, the variant's


def test_an_audit_of_a_variant_judges_the_runs_reproduce_variant_makes(configs_dir, tmp_path):
    """set: {controller.variant: X} in an audit is X as the proposed method, as tsnr reproduce
    --variant X makes it: fig 8's embedding-on run was X with 'first' (the literal override)
    in the audit and X with its own embedding in reproduce, so claim 4 was judged on other runs."""
    from tsnr_cli.config.loading import dump_config
    from tsnr_cli.experiments.audit import Audit, load_audit

    audit_file = tmp_path / "a.yaml"
    audit_file.write_text("claims: [4, 8]\nset: {controller.variant: dlmpc-certified}\n"
                          "axes:\n  controller.horizon: {values: [6, 8], provenance: paper}\n")
    a = Audit(load_audit(audit_file), configs_dir / "paper", tmp_path / "out", True, None, None, log=lambda *_: None)
    studies = rp.with_variant(rp.load_studies(configs_dir / "paper", ["fig08_embedding.yaml", "fig13_variants.yaml"],
                                              tmp_path, True), "dlmpc-certified")
    want = {s.name: dump_config(s.config) for st in studies for s in st.specs}
    got = {s.name: dump_config(s.config) for n in (4, 8) for s in a.base_specs[n]}
    assert got == want


def test_reproduce_refuses_an_unknown_variant_in_one_line(cli):
    code, out, err = cli("reproduce", "--variant", "mpc", "--quick", "--no-report")
    assert code == 2 and "--variant mpc" in err and "dlmpc-certified" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("reproduce", "--variant", "dlmpc-certifed", "--quick", "--no-report")
    assert code == 2 and err.strip() == "tsnr: error: --variant dlmpc-certifed: unknown variant; did you mean 'dlmpc-certified'?"
    code, _, err = cli("reproduce", "--variant", "dlmpc", "--quick", "--no-report")
    assert code == 2 and "--variant dlmpc: the paper's method, which tsnr reproduce judges without --variant" in err


@pytest.mark.parametrize("variant", ["dlmpc-nominal", "dmpc", "auxiliary"])
def test_reproduce_refuses_a_compared_method_as_the_proposed_one(variant, cli):
    # claim 8 compares the proposed method with these three: in its place it crashed claim 8
    # (StopIteration) after every run had been computed
    code, _, err = cli("reproduce", "--variant", variant, "--quick", "--no-report")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"--variant {variant}: one of the methods fig 13 compares the proposed one with" in err
    assert "valid example: --variant dlmpc-certified" in err


def test_summary_shows_both_methods_claim_by_claim():
    from tsnr_cli.analysis.claims import Verdict
    from tsnr_cli.report.reproduce import _summary_html

    def v(n, ok, measured):
        return Verdict(n, f"claim {n}", measured, "threshold", ok, 0.0, [])

    variant = [v(1, True, "variant-one"), v(2, True, "variant-two")]
    paper = [v(1, False, "paper-one"), v(2, True, "paper-two")]
    html = _summary_html([], [], variant, [], [], "quick", {}, Path("reports/paper"), ("dlmpc-certified", paper))
    assert "dlmpc-certified as the proposed method" in html and 'data-table="beside"' in html
    table = html[html.index('data-table="beside"'):]
    row = table[table.index('data-claim="1"'):table.index('data-claim="2"')]
    assert row.index("fails") < row.index("paper-one") < row.index("holds") < row.index("variant-one")
    assert 'data-table="beside"' not in _summary_html([], [], variant, [], [], "quick", {}, Path("reports/paper"))


def test_a_run_records_what_the_preset_resolved_to(configs_dir, tmp_path):
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute
    from tsnr_cli.io.results import load_result

    sets = ["controller.variant=dlmpc-certified", "simulation.plant=discrete", "simulation.duration_s=0.5"]
    res = load_result(execute(load_study(configs_dir / "f3.yaml", sets)[0], tmp_path / "c.h5"))
    a = res.attrs
    assert (a["embedding_mode"], a["terminal_cost"], a["input_cost"], a["lyapunov_weights"], a["aux_compensation"],
            a["input_weight"]) == ("horizon", "dare", "deviation", "theorem1", "estimate", "bandwidth")
    assert abs(res["model/K"][0, 0] - 0.01) < 1e-15 and abs(res["model/K"][0, 3] - 0.2) < 1e-15
