"""The command line itself: fast start, schema, validate summaries, show of several files."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """A short stored run (auxiliary variant on the discrete plant, 2 s)."""
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute

    (spec,) = load_study(REPO / "configs" / "f1.yaml", ["simulation.duration_s=2", "controller.variant=auxiliary",
                                                        "simulation.plant=discrete", "output.record_prediction=false"])
    return execute(spec, tmp_path_factory.mktemp("show") / "f1.h5")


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
    ("file", "existing.txt", "a file, not a directory; the runs of a config that declares several go into a"),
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


def test_show_of_several_files_shows_every_readable_one(result, cli, tmp_path):
    """An unreadable file stopped `tsnr show` at it: the files after it were not shown, and
    with --json nothing was printed at all."""
    again = tmp_path / "again.h5"
    shutil.copy(result, again)
    (tmp_path / "foreign.h5").write_bytes(b"not an hdf5 file")
    bad = [tmp_path / "missing.h5", tmp_path / "foreign.h5", REPO / "configs" / "f3.yaml"]
    lines = []
    for path in bad:  # each gives its one line alone
        code, out, err = cli("show", path)
        assert code == 2 and out == "" and err.count("\n") == 1 and err.startswith("tsnr: error: "), err
        lines.append(err)
    code, out, err = cli("show", bad[0], result, bad[1], again, bad[2])
    assert code == 2 and err == "".join(lines)
    assert out.count("[complete]") == 2 and f"{result}: " in out and f"{again}: " in out
    assert out.count("centre error") == 2
    code, out, err = cli("show", bad[0], result, bad[1], again, bad[2], "--json")
    assert code == 2 and err == "".join(lines)
    runs = json.loads(out)
    assert list(runs) == [str(result), str(again)] and runs[str(result)] == runs[str(again)]
    assert runs[str(result)]["status"] == "complete"
    # every file readable: exit status 0; none: the JSON of none
    code, out, _ = cli("show", result, again, "--json")
    assert code == 0 and list(json.loads(out)) == [str(result), str(again)]
    code, out, err = cli("show", bad[0], "--json")
    assert code == 2 and json.loads(out) == {} and err == lines[0]
    # a bad option is refused once, not once per file
    code, out, err = cli("show", result, again, "--window", "0")
    assert code == 2 and out == "" and err.count("\n") == 1 and "window = 0.0" in err


def test_show_config_prints_the_stored_config_to_run_again(result, cli, tmp_path):
    """The report's provenance says the resolved config is in the file, as `tsnr show`
    gives it, but `tsnr show` never printed it."""
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.io.results import load_result

    stored = load_result(result)
    code, out, err = cli("show", result, "--config")
    assert code == 0 and err == "" and out == stored.attrs["config_resolved"]
    # `tsnr show r.h5 --config > again.yaml && tsnr validate again.yaml`, through a real shell redirect
    again = tmp_path / "again.yaml"
    with again.open("w") as f:
        subprocess.run([sys.executable, "-m", "tsnr_cli.cli", "show", str(result), "--config"], stdout=f, check=True)
    assert again.read_text() == stored.attrs["config_resolved"]
    code, out, err = cli("validate", again)
    assert code == 0 and out.startswith(f"{again}: ok  {stored.attrs['name']}: "), err
    (spec,) = load_study(again)
    assert spec.config == stored.config
    # what it cannot do is refused in one line, before anything is printed
    for args, fragment in (((result, result, "--config"), "one result file"),
                           ((result, "--config", "--json"), "--json"),
                           ((result, "--config", "--window", "0.5"), "--window"),
                           ((tmp_path / "missing.h5", "--config"), "no such result file")):
        code, out, err = cli("show", *args)
        assert code == 2 and out == "" and err.count("\n") == 1 and fragment in err, (args, err)


def test_run_writes_only_the_result_path_to_stdout_and_its_bar_to_stderr(configs_dir, tmp_path):
    """`path=$(tsnr run ...)` got the progress bar's last line before the path, and a run
    refused before its file existed drew a 'loading kernels 0/?' bar above its error."""
    cmd = [sys.executable, "-m", "tsnr_cli.cli", "run", str(configs_dir / "f3.yaml"), "--set", "simulation.duration_s=1"]
    res = subprocess.run([*cmd, "-o", str(tmp_path / "r.h5")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and res.stdout == f"{tmp_path / 'r.h5'}\n", res.stdout
    assert "10/10" in res.stderr and "centre RMS" in res.stderr
    res = subprocess.run([*cmd, "-o", "/proc/x.h5"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 3 and res.stdout == ""
    assert res.stderr.strip().splitlines() == ["tsnr: error: /proc/x.h5: cannot create the lock file beside the result "
                                               "(No such file or directory)"], res.stderr


def test_validate_describes_the_auxiliary_law_without_a_horizon(configs_dir, cli):
    # it said "N=6, embedding first, contraction worst_case" of a law that optimises nothing
    code, out, _ = cli("validate", configs_dir / "compare.yaml")
    aux = [line for line in out.splitlines() if "compare-variant-auxiliary" in line]
    assert code == 0 and len(aux) == 1 and "controller auxiliary (the saturated feedback uhat alone, from observer)" in aux[0]
    assert "N=6" in [line for line in out.splitlines() if "compare-variant-dmpc" in line][0]
