"""The command line itself: fast start, schema, validate summaries."""

import json
import subprocess
import sys

import pytest


def test_help_imports_no_heavy_library():
    code = ("import sys; from typer.testing import CliRunner; from tsnr_cli.cli import app; "
            "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0, r.output; "
            "heavy = [m for m in ('casadi', 'matplotlib', 'h5py', 'numba', 'scipy') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"tsnr --help imported {out.stdout.strip()}"


def test_schema_is_json_schema_with_units(cli):
    code, out, _ = cli("schema")
    assert code == 0
    sch = json.loads(out)
    assert {"simulation", "controller", "net", "extends", "grid", "monte_carlo"} <= set(sch["properties"])
    ctl = sch["$defs"]["ControllerConfig"]["properties"]
    assert ctl["horizon"]["default"] == 6 and "[steps]" in ctl["horizon"]["description"]
    assert sch["$defs"]["ControllerConfig"]["additionalProperties"] is False


def test_validate_summarises_every_run_of_a_study(cli, configs_dir):
    code, out, _ = cli("validate", configs_dir / "compare.yaml", configs_dir / "paper" / "fig10_gamma.yaml")
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 4 + 3
    assert "compare-variant-dmpc" in out and "contraction off" in out and "fig10-a_psi-0.1" in out


def test_every_shipped_config_validates(cli, configs_dir):
    from tsnr_cli.experiments.audit import load_audit

    # the audit file is not an experiment: `tsnr audit` reads it
    files = sorted(f for f in configs_dir.rglob("*.yaml") if f.name != "audit.yaml")
    assert len(files) >= 17
    code, out, err = cli("validate", *files)
    assert code == 0, err
    assert len(load_audit(configs_dir / "paper" / "audit.yaml").axes) >= 13


@pytest.mark.parametrize("make, out, says", [
    (None, "study.txt", "named like a .txt file, but the runs of a config that declares several go into a directory"),
    ("file", "existing.txt", "a file; the runs of a config that declares several go into a directory"),
    ("file", "existing.txt/runs", "existing.txt is a file, not a directory"),
])
def test_a_study_refuses_an_out_that_is_no_directory_before_any_run(configs_dir, tmp_path, cli, monkeypatch,
                                                                     make, out, says):
    """-o study.txt made a directory study.txt; -o an existing file failed every run one by one."""
    monkeypatch.chdir(tmp_path)
    if make == "file":
        (tmp_path / "existing.txt").write_text("")
    code, stdout, err = cli("run", configs_dir / "compare.yaml", "-q", "-o", out)
    assert code == 2 and stdout == "" and says in err and "valid example: --out results/compare" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == (["existing.txt"] if make else [])


def test_a_sweep_refuses_an_out_named_like_a_file(configs_dir, tmp_path, cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("sweep", configs_dir / "sweeps" / "seeds_f1.yaml", "-q", "-o", "x.h5")
    assert code == 2 and "valid example: --out results/sweeps/seeds_f1" in err and not (tmp_path / "x.h5").exists()
