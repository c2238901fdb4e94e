"""The public Python API (tsnr_cli.load_config / load_study / run / open_result): the same
validation, messages and result files as the command line."""

import json
import warnings

import numpy as np
import pytest

import tsnr_cli
from tsnr_cli import ConfigWarning, load_config, load_study, open_result, run, with_changes
from tsnr_cli.config.schema import ExperimentConfig
from tsnr_cli.errors import ConfigError

SHORT = {"simulation.duration_s": 2.0, "simulation.plant": "discrete", "disturbance.kind": "f2"}


def test_api_run_equals_the_cli_run_and_records_what_was_asked(configs_dir, tmp_path, cli):
    cfg = load_config(configs_dir / "f3.yaml", SHORT)
    assert isinstance(cfg, ExperimentConfig) and cfg.simulation.duration_s == 2.0
    res = open_result(run(cfg, tmp_path / "api.h5"))
    code, _, err = cli("run", configs_dir / "f3.yaml", "-q", "-o", tmp_path / "cli.h5",
                       *[a for k, v in SHORT.items() for a in ("--set", f"{k}={v}")])
    assert code == 0, err
    ref = open_result(tmp_path / "cli.h5")
    assert res.complete and isinstance(res.config, ExperimentConfig)
    assert res.config.disturbance.kind == "f2" and res.n_steps == 20
    for key in ("state", "input", "disturbance", "observer/x_e", "solver/path"):
        assert np.array_equal(res[key], ref[key]), key
    # the file, its overrides and the resolved config are recorded as by the CLI
    assert res.overrides == SHORT and res.attrs["config_file"].endswith("f3.yaml")
    assert res.attrs["config_resolved"] == ref.attrs["config_resolved"]


def test_a_config_changed_in_python_records_its_resolved_config(configs_dir, tmp_path):
    cfg = load_config(configs_dir / "f3.yaml", SHORT)
    changed = cfg.model_copy(update={"name": "changed", "simulation": cfg.simulation.model_copy(update={"seed": 7})})
    res = open_result(run(changed, tmp_path / "changed.h5"))
    assert res.config.simulation.seed == 7 and res.attrs["config_file"] == "<python>" and res.overrides == {}
    with pytest.raises(Exception, match=r"changed\.h5 exists; pass force=True to overwrite it \(or another out_path\)$"):
        run(changed, tmp_path / "changed.h5")
    # model_copy does not validate: run() checks the changed config as it would a file
    bad = cfg.model_copy(update={"safety": cfg.safety.model_copy(update={"r_min_m": 20.0})})
    with pytest.raises(ConfigError, match=r"<python>: safety.r_min_m: R_min = 20 m must be below R_max"):
        run(bad, tmp_path / "bad.h5")
    assert not (tmp_path / "bad.h5").exists()


def test_a_run_about_to_compile_the_kernels_says_so(configs_dir, tmp_path, monkeypatch, capsys):
    import tsnr_cli.kernel_compile as kc

    cfg = load_config(configs_dir / "f3.yaml", SHORT)
    monkeypatch.setattr(kc, "cache_status", lambda: ([], 6, None))
    run(cfg, tmp_path / "cached.h5")
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(kc, "cache_status", lambda: (["net_kernel.advance_grid"], 6, None))
    run(cfg, tmp_path / "fresh.h5")
    assert capsys.readouterr().err == f"tsnr: {kc.first_compile_hint()}\n"


def test_api_errors_are_the_cli_messages(configs_dir):
    with pytest.raises(ConfigError, match=r"controller\.horizn: unknown key; did you mean 'horizon'\?"):
        load_config(configs_dir / "f3.yaml", {"controller.horizn": 3})
    assert tsnr_cli.ConfigError is ConfigError   # what the README's example says it raises


def test_api_errors_name_the_argument_a_value_came_in_not_the_command_lines_set(configs_dir, cli):
    # the message after where the value came from is the command line's, word for word
    code, _, err = cli("run", configs_dir / "f3.yaml", "--set", "controller.horizon=0")
    assert code == 2 and err.startswith("tsnr: error: --set controller.horizon=0: controller.horizon: ")
    cli_reason = err.strip().split(": ", 3)[3]
    with pytest.raises(ConfigError) as info:
        load_config(configs_dir / "f3.yaml", {"controller.horizon": 0})
    assert str(info.value) == f"overrides {{'controller.horizon': 0}}: {cli_reason}"
    cfg = load_config(configs_dir / "f3.yaml")
    with pytest.raises(ConfigError, match=r"^changes \{'controler\.horizon': 3\}: controler: unknown key; did you mean"):
        with_changes(cfg, {"controler.horizon": 3})
    with pytest.raises(ConfigError, match=r"^changes \{'grid\.x': \[1\]\}: grid declares several runs"):
        with_changes(cfg, {"grid.x": [1]})
    # a study's own axis: the valid example is in the caller's words too
    with pytest.raises(ConfigError, match=r"^overrides \{'controller\.variant': 'dmpc'\}: .* varies controller\.variant "
                       r".*valid example: overrides \{'grid\.controller\.variant': \[\.\.\.\]\}"):
        load_study(configs_dir / "compare.yaml", {"controller.variant": "dmpc"})
    code, _, err = cli("run", configs_dir / "compare.yaml", "--set", "controller.variant=dmpc")
    assert code == 2 and "valid example: --set 'grid.controller.variant=[...]'" in err
    # a value load_config was given stays named as load_config's, after a with_changes of another
    with pytest.warns(ConfigWarning):
        tight = load_config(configs_dir / "f1.yaml", {"controller.u_max_mps2": 0.001})
    with pytest.warns(ConfigWarning) as caught:
        with_changes(tight, {"controller.horizon": 3})
    assert len(caught) == 1 and str(caught[0].message).startswith("overrides {'controller.u_max_mps2': 0.001}: ")
    with pytest.raises(ConfigError, match="declares 4 runs; load_study"):
        load_config(configs_dir / "compare.yaml")
    specs = load_study(configs_dir / "compare.yaml", {"simulation.duration_s": 1.0})
    assert [s.config.controller.variant for s in specs] == ["dlmpc", "dlmpc-nominal", "dmpc", "auxiliary"]


def test_config_warnings_reach_python_as_the_cli_prints_them(configs_dir, cli):
    from tsnr_cli import ConfigWarning

    tight = {"controller.u_max_mps2": 0.001}   # below the disturbance's own bound: valid, doubtful
    with pytest.warns(ConfigWarning, match=r"controller\.u_max_mps2: the disturbance's own bound per axis .* exceeds "
                                           r"the input bound controller\.u_max_mps2 = 0\.001 m/s\^2") as caught:
        cfg = load_config(configs_dir / "f1.yaml", tight)
    assert cfg.controller.u_max_mps2 == 0.001 and issubclass(ConfigWarning, UserWarning)
    assert len(caught) == 1 and caught[0].filename == __file__   # attributed to the caller's line
    # the words tsnr prints after its prefix, from the same place, where the value came in
    # named as it came (the argument ``overrides`` here, ``--set`` there)
    code, _, err = cli("validate", configs_dir / "f1.yaml", "--set", "controller.u_max_mps2=0.001")
    text = str(caught[0].message)
    origin = "overrides {'controller.u_max_mps2': 0.001}: "
    assert text.startswith(origin)
    assert code == 0 and f"tsnr: warning: --set controller.u_max_mps2=0.001: {text[len(origin):]}\n" in err
    with pytest.warns(ConfigWarning, match="exceeds the input bound"):
        load_study(configs_dir / "f1.yaml", tight)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # a clean config warns nothing
        load_config(configs_dir / "f1.yaml")
        load_study(configs_dir / "compare.yaml", {"simulation.duration_s": 1.0})


def test_the_package_imports_the_api_lazily():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "import sys, tsnr_cli; print('tsnr_cli.api' in sys.modules, "
                          "'numpy' in sys.modules); names = dir(tsnr_cli); print('tsnr_cli.api' in sys.modules); "
                          "tsnr_cli.load_config; print('tsnr_cli.api' in sys.modules); print(*names)"],
                         capture_output=True, text=True, check=True)
    lines = out.stdout.splitlines()
    assert lines[:3] == ["False False", "False", "True"]   # dir() lists the API without importing it
    assert {"load_config", "load_study", "with_changes", "run", "open_result", "ConfigError", "ConfigWarning",
            "__version__"} <= set(lines[3].split())
    assert set(tsnr_cli.__all__) <= set(dir(tsnr_cli))
    with pytest.raises(AttributeError):
        tsnr_cli.no_such_function


def test_a_loaded_config_changed_in_place_is_validated_and_recorded_as_changed(configs_dir, tmp_path):
    """Changed in place, a loaded config is checked as a file is before any file is written,
    and its file says it was changed in Python rather than the overrides it was loaded with."""
    cfg = load_config(configs_dir / "f3.yaml", SHORT)
    bad = [("simulation", "duration_s", 0.55, r"simulation\.duration_s: 0\.55 s is not a multiple of dt_s = 0\.1 s; "
                                              r"valid example: duration_s: 0\.6"),
           ("controller", "horizon", 0, r"controller\.horizon: Input should be greater than or equal to 1 \(got 0\); "
                                        r"valid example: horizon: 6"),
           ("net", "spacecraft_mass_kg", -5.0, r"net\.spacecraft_mass_kg: Input should be greater than 0 \(got -5\.0\); "
                                               r"valid example: spacecraft_mass_kg: 20\.0"),
           ("controller", "u_max_mps2", float("nan"), r"controller\.u_max_mps2: Input should be a finite number "
                                                      r"\(got nan\); valid example: u_max_mps2: 0\.02")]
    for section, key, value, message in bad:
        before = getattr(getattr(cfg, section), key)
        setattr(getattr(cfg, section), key, value)
        with pytest.raises(ConfigError, match=f"^<python>: {message}$"):
            run(cfg, tmp_path / f"{key}.h5")
        assert not (tmp_path / f"{key}.h5").exists()
        setattr(getattr(cfg, section), key, before)
    # set back, it is the config as loaded: recorded with its file and overrides
    assert open_result(run(cfg, tmp_path / "as-loaded.h5")).overrides == SHORT
    cfg.simulation.duration_s = 1.0
    res = open_result(run(cfg, tmp_path / "changed.h5"))
    assert res.n_steps == 10 and res.config.simulation.duration_s == 1.0
    # no overrides that contradict the config it ran; the files it came from are kept
    assert res.attrs["config_file"] == "<python>" and res.overrides == {}
    assert any(name.endswith("f3.yaml") for name in json.loads(res.attrs["config_sources"]))
    # and warned of as a file would be
    from tsnr_cli import ConfigWarning

    cfg.controller.u_max_mps2 = 0.0001
    with pytest.warns(ConfigWarning, match=r"^<python>: controller\.u_max_mps2: the disturbance's own bound"):
        run(cfg, tmp_path / "doubtful.h5")


def test_a_misspelt_field_or_a_plain_section_is_refused_and_with_changes_is_validated(configs_dir, tmp_path, cli):
    from tsnr_cli import with_changes

    cfg = load_config(configs_dir / "f3.yaml", SHORT)
    # model_copy takes any name and any value: run() names what a file would be refused for
    misspelt = cfg.model_copy(update={"net": cfg.net.model_copy(update={"spacecraft_mas_kg": 60})})
    with pytest.raises(ConfigError, match=r"^<python>: net\.spacecraft_mas_kg: unknown key; did you mean "
                                          r"'spacecraft_mass_kg'\?$"):
        run(misspelt, tmp_path / "misspelt.h5")
    plain = cfg.model_copy(update={"simulation": {"duration_s": 1.0}})   # would reset plant, dt_s ... to defaults
    with pytest.raises(ConfigError, match=r"^<python>: simulation: a dict where the section SimulationConfig is "
                                          r"expected \(as a section it would reset the fields it leaves out to their "
                                          r"defaults\); valid example: with_changes\(cfg, \{'simulation\.duration_s': 1\.0\}\)$"):
        run(plain, tmp_path / "plain.h5")
    with pytest.raises(ConfigError, match=r"^<python>: a str where a config is expected; valid example: load_config"):
        run("configs/f3.yaml", tmp_path / "str.h5")
    assert not list(tmp_path.iterdir())
    # with_changes: load_config's overrides, messages and record; the config given is left as it is
    with pytest.raises(ConfigError, match=r"net\.spacecraft_mas_kg: unknown key; did you mean 'spacecraft_mass_kg'\?"):
        with_changes(cfg, {"net.spacecraft_mas_kg": 60})
    with pytest.raises(ConfigError, match=r"simulation\.duration_s: 0\.55 s is not a multiple of dt_s"):
        with_changes(cfg, {"simulation.duration_s": 0.55})
    with pytest.raises(ConfigError, match=r"grid declares several runs, and with_changes changes the fields of one"):
        with_changes(cfg, {"grid.simulation.seed": [1, 2]})
    longer = with_changes(cfg, {"simulation.duration_s": 1.0, "net.spacecraft_mass_kg": 60.0})
    assert cfg.simulation.duration_s == 2.0 and longer.simulation.duration_s == 1.0
    assert longer.simulation.plant == "discrete" and longer.net.spacecraft_mass_kg == 60.0
    res = open_result(run(longer, tmp_path / "longer.h5"))
    asked = {**SHORT, "simulation.duration_s": 1.0, "net.spacecraft_mass_kg": 60.0}
    assert res.attrs["config_file"].endswith("f3.yaml") and res.overrides == asked
    # what the file records is what tsnr run FILE --set ... runs
    code, _, err = cli("run", configs_dir / "f3.yaml", "-q", "-o", tmp_path / "cli.h5",
                       *[a for k, v in asked.items() for a in ("--set", f"{k}={v}")])
    assert code == 0, err
    assert res.attrs["config_resolved"] == open_result(tmp_path / "cli.h5").attrs["config_resolved"]
    # of a config changed in Python, the changes of its fields, recorded as made in Python
    plain_seed = with_changes(cfg.model_copy(update={"name": "renamed"}), {"simulation.seed": 3})
    assert plain_seed.name == "renamed" and plain_seed.simulation.seed == 3
    res = open_result(run(plain_seed, tmp_path / "seed.h5"))
    assert res.attrs["config_file"] == "<python>" and res.overrides == {}
    # a run of a study keeps its name and the study's own axes
    dmpc = next(s for s in load_study(configs_dir / "compare.yaml", {"simulation.duration_s": 1.0})
                if s.config.controller.variant == "dmpc")
    changed = with_changes(dmpc.config, {"simulation.seed": 4})
    assert changed.name == dmpc.name and changed.controller.variant == "dmpc" and changed.simulation.seed == 4
    with pytest.raises(ConfigError, match=r"varies controller\.variant between its runs"):
        with_changes(dmpc.config, {"controller.variant": "dlmpc"})


def test_out_path_follows_the_rule_of_tsnr_run_out(configs_dir, tmp_path, monkeypatch):
    """A directory gets the run's default file name; another suffix, a path under a file and
    an empty name are refused before any work, in the words of run()'s arguments."""
    cfg = load_config(configs_dir / "f3.yaml", {**SHORT, "simulation.duration_s": 1.0, "name": "short"})
    (tmp_path / "blocker").write_text("")
    for out, message in ((tmp_path / "x.txt", r"out_path='.*/x\.txt': not a \.h5 or \.hdf5 file"),
                         (tmp_path / "x.nc", r"out_path='.*/x\.nc': not a \.h5 or \.hdf5 file"),
                         (tmp_path / "blocker" / "x.h5", r"out_path='.*/blocker/x\.h5': .*/blocker is a file, not a directory"),
                         ("", r"out_path='': empty; give a file or a directory")):
        with pytest.raises(ConfigError, match=f"^{message} \\(valid example: out_path='results/short\\.h5'\\)$"):
            run(cfg, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]
    (tmp_path / "existing").mkdir()
    assert run(cfg, tmp_path / "existing") == tmp_path / "existing" / "short.h5"
    assert run(cfg, tmp_path / "new" / "dir") == tmp_path / "new" / "dir" / "short.h5"
    assert open_result(tmp_path / "existing" / "short.h5").complete
    with pytest.raises(Exception, match=r"short\.h5 exists; pass force=True to overwrite it \(or another out_path\)$"):
        run(cfg, tmp_path / "existing")
    assert run(cfg, tmp_path / "existing", force=True) == tmp_path / "existing" / "short.h5"


def test_a_result_names_its_datasets_and_shows_in_one_line(configs_dir, tmp_path):
    res = open_result(run(load_config(configs_dir / "f3.yaml", {**SHORT, "simulation.duration_s": 1.0}),
                          tmp_path / "short.h5"))
    with pytest.raises(KeyError, match=r"'State': no dataset of that name in .*short\.h5; did you mean 'state'\?"):
        res["State"]
    with pytest.raises(KeyError, match=r"'solver/pth': no dataset .*; did you mean 'solver/path'\?"):
        res["solver/pth"]
    with pytest.raises(KeyError, match=r"'zzz': no dataset .*; its datasets: adjacency, distance, .*, state, time"):
        res["zzz"]
    assert list(res) == list(res.keys()) == list(res.data) and "state" in res.keys() and len(res) == len(res.data)
    text = repr(res)
    assert text == f"<Result {str(tmp_path / 'short.h5')!r} 'f3': complete, 10 steps, 4 agents>", text


def test_open_result_reads_a_file_xarray_has_open(configs_dir, tmp_path):
    """HDF5 refuses other lock flags for a file this process already has open: open_result
    said the file might be damaged while xarray (h5netcdf, HDF5's default lock) held it."""
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    cfg = load_config(configs_dir / "f1.yaml", {"simulation.duration_s": 0.5, "controller.variant": "auxiliary",
                                                "simulation.plant": "discrete"})
    path = run(cfg, tmp_path / "r.h5")
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        res = open_result(path)
        assert res.complete and np.array_equal(ds["state"].values, res["state"])


def test_with_changes_takes_a_run_of_load_study(configs_dir):
    """It refused a spec of load_study while its message recommended one."""
    from tsnr_cli import with_changes

    spec = load_study(configs_dir / "f1.yaml")[0]
    assert with_changes(spec, {"controller.horizon": 4}).controller.horizon == 4
