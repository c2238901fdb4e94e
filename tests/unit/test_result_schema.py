"""The result schema is the one declaration of every dataset: the writer lays files out
from it, the reader, the README's table and every dataset name the code reads come from it."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from tsnr_cli.io.schema import AXIS_SCALES, BY_PATH, COORDINATES, DATASETS, dimension_names, markdown_table

REPO = Path(__file__).resolve().parents[2]


def test_the_readme_table_is_the_schema():
    assert markdown_table() in (REPO / "README.md").read_text()


#: the schema's groups: a string literal "GROUP/word" anywhere in tsnr_cli names a dataset
GROUPS = sorted({p.split("/")[0] for p in BY_PATH if "/" in p})
GROUP_PATH = re.compile(rf"(?:{'|'.join(GROUPS)})/\w+")
#: the name every module gives a loaded result (``res``, ``res0``): a string key it is read
#: with names a dataset, so a misspelt root name (``res["stat"]``) is caught there too; under
#: other names a root name cannot be told from a plain word (``r`` is a result in
#: document.py's lambdas, a row of sensitivity indices in experiments/audit.py)
RESULT_NAME = re.compile(r"res\d*")


def _string(node) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _container(node) -> str | None:
    return node.id if isinstance(node, ast.Name) else None


def dataset_names_in(source: str) -> list[tuple[int, str]]:
    """(line, name) of every dataset name in a module's source: each string literal that is
    a path in one of the schema's groups (wherever it stands: a subscript, ``in``, a tuple,
    a dict key, a record the plant returns), and each string key a result (:data:`RESULT_NAME`)
    is read with: ``res[KEY]``, ``res.get(KEY)``, ``KEY in res`` / ``not in res``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if (name := _string(node)) is not None and GROUP_PATH.fullmatch(name):
            found.append((node.lineno, name))
        key = None
        if isinstance(node, ast.Subscript) and RESULT_NAME.fullmatch(_container(node.value) or ""):
            key = _string(node.slice)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
              and RESULT_NAME.fullmatch(_container(node.func.value) or "") and node.args):
            key = _string(node.args[0])
        elif (isinstance(node, ast.Compare) and len(node.ops) == 1 and isinstance(node.ops[0], (ast.In, ast.NotIn))
              and RESULT_NAME.fullmatch(_container(node.comparators[0]) or "")):
            key = _string(node.left)
        if key is not None and not GROUP_PATH.fullmatch(key):
            found.append((node.lineno, key))
    return found


def test_the_dataset_name_finder_sees_every_form():
    source = ("x = r['observer/x_e']\nok = 'net/node_time' in r or 'solver/pathh' not in res\n"
              "K = ('time', 'model/B')\nrec = {'plant/rk4_substeps': 1}\nf'{res[\"net/elements\"]}'\n"
              "a = res['stat']; b = res0.get('refrence'); c = 'lyapunov' in res\n"
              "d = cfg['state']; e = 'net/' + name; g = 'model/disturbances.py'\n")
    assert sorted(n for _, n in dataset_names_in(source)) == sorted(
        ["observer/x_e", "net/node_time", "solver/pathh", "model/B", "plant/rk4_substeps", "net/elements", "stat",
         "refrence", "lyapunov"])


def test_every_dataset_name_the_code_reads_is_declared():
    # every literal a misspelling would hide in: res["state"], res.get("net/node_time"),
    # "observer/x_e" in r (a figure's "is it stored?"), load_result(..., keys) tuples, the
    # plant's records; templates too (none names a dataset today)
    used, undeclared = set(), []
    for path in sorted((REPO / "tsnr_cli").rglob("*")):
        if path.suffix == ".py":
            names = dataset_names_in(path.read_text())
        elif path.suffix in (".j2", ".html", ".css"):
            text = path.read_text()
            names = [(text.count("\n", 0, m.start()) + 1, m.group(1))
                     for m in re.finditer(rf"""["']({GROUP_PATH.pattern})["']""", text)]
        else:
            continue
        for line, name in names:
            used.add(name)
            if name not in BY_PATH:
                undeclared.append(f"{path.relative_to(REPO)}:{line}: {name!r}")
    assert {"observer/x_e", "net/cable_tension", "solver/wall_time_s", "state", "time"} <= used
    assert len(used) > 45
    assert undeclared == [], "not declared in tsnr_cli/io/schema.py:\n" + "\n".join(undeclared)


def test_the_dataset_name_tuples_are_declared():
    from tsnr_cli.analysis.metrics import SUMMARY_KEYS
    from tsnr_cli.io.results import REQUIRED, SHAPE_CHECKED

    assert sorted((set(SUMMARY_KEYS) | set(REQUIRED) | set(SHAPE_CHECKED)) - set(BY_PATH)) == []


def test_coordinate_datasets_take_no_dataset_name():
    # each axis without a time scale gets a root dataset of its name (AXIS_SCALES)
    assert COORDINATES and not COORDINATES & set(BY_PATH)
    assert {"agent", "step", "component", "node"} <= COORDINATES and "time" not in COORDINATES


def test_axis_names_follow_the_shapes():
    for d in DATASETS:
        names = dimension_names(d)
        assert len(names) == len(d.shape) + (d.kind != "static"), d.path
        assert len(set(names)) == len(names), d.path
    assert dimension_names(BY_PATH["state"]) == ("time", "agent", "component")
    assert dimension_names(BY_PATH["solver/active_min"]) == ("step", "agent", "agent_2")
    assert dimension_names(BY_PATH["prediction"]) == ("step", "agent", "horizon", "component")


def test_files_carry_the_axis_labels_and_xarray_reads_them(configs_dir, tmp_path):
    import h5py

    from tsnr_cli import load_config, open_result, run

    xr = pytest.importorskip("xarray")
    cfg = load_config(configs_dir / "f3.yaml", {"simulation.duration_s": 0.5})   # the net plant: every kind
    path = run(cfg, tmp_path / "labels.h5")
    with h5py.File(path) as f:
        assert [d.label for d in f["state"].dims] == ["time", "agent", "component"]
        assert [d.label for d in f["net/node_position"].dims] == ["node_time", "node", "axis"]
        assert f["time"].is_scale and f["state"].dims[0][0] == f["time"]
        assert f["net/node_position"].dims[0][0] == f["net/node_time"]
        assert f["input"].attrs["units"] == "m/s^2"
        # a scale on every axis (netCDF readers refuse a dataset with scales on some axes only)
        for key, spec in BY_PATH.items():
            if key in f and key not in AXIS_SCALES.values():  # a scale has none on its own axis
                assert [[s.name for s in d.values()] for d in f[key].dims] == [
                    ["/" + AXIS_SCALES.get(n, n)] for n in dimension_names(spec)], key
        assert list(f["agent"][()]) == [1, 2, 3, 4] and list(f["step"][()]) == list(range(5))
        assert list(f["horizon"][()]) == list(range(1, 7)) and list(f["axis"][()]) == [0, 1, 2]
    res = open_result(path)
    ds = res.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["state"].dims == ("time", "agent", "component") and ds.sizes["time"] == 6 and ds.sizes["step"] == 5
    np.testing.assert_array_equal(ds["state"].values, res["state"])
    np.testing.assert_array_equal(ds["time"].values, res["time"])
    assert ds["input"].attrs["units"] == "m/s^2" and list(ds["agent"].values) == [1, 2, 3, 4]
    assert ds["solver/path"].values[0, 0] == res["solver/path"][0, 0]
    assert ds.attrs["complete"] is True or ds.attrs["complete"] == 1
    assert "agent" not in res and "step" not in res  # the coordinate datasets are not run data
    # a generic netCDF reader opens the file with every axis named, subgroups included
    pytest.importorskip("h5netcdf")
    nc = xr.open_dataset(path, engine="h5netcdf")
    assert nc["state"].dims == ("time", "agent", "component") and list(nc["agent"].values) == [1, 2, 3, 4]
    np.testing.assert_array_equal(nc["time"].values, res["time"])
    solver = xr.open_dataset(path, engine="h5netcdf", group="solver")
    assert solver["active_min"].dims == ("step", "agent", "agent_2")
    net = xr.open_dataset(path, engine="h5netcdf", group="net")
    # every axis has one name in every reader: the node records' too (netCDF names it after its scale)
    assert net["node_position"].dims == ds["net/node_position"].dims == ("node_time", "node", "axis")
    np.testing.assert_array_equal(net["node_position"].values, res["net/node_position"])


def test_to_xarray_names_every_axis_and_saves_with_both_netcdf_engines(configs_dir, tmp_path):
    """Every dimension has a coordinate (component and axis their names), and the Dataset
    saves with h5netcdf and netCDF4: netCDF has no boolean attribute, nor a / in a name."""
    from tsnr_cli import load_config, open_result, run

    xr = pytest.importorskip("xarray")
    cfg = load_config(configs_dir / "f3.yaml", {"simulation.duration_s": 0.5})   # the net plant: every axis
    res = open_result(run(cfg, tmp_path / "net.h5"))
    ds = res.to_xarray()
    assert set(ds.dims) <= set(ds.coords), set(ds.dims) - set(ds.coords)
    assert list(ds["component"].values) == list(ds["component_2"].values) == ["x", "y", "z", "xd", "yd", "zd"]
    assert list(ds["axis"].values) == ["x", "y", "z"] and list(ds["agent_2"].values) == [1, 2, 3, 4]
    assert list(ds["horizon"].values) == [1, 2, 3, 4, 5, 6] and list(ds["graph_node"].values) == [0, 1, 2, 3, 4]
    assert list(ds["pair"].values) == list(range(ds.sizes["pair"])) and list(ds["end"].values) == [0, 1]
    assert float(ds["state"].sel(time=0.2, method="nearest").sel(agent=2, component="yd")) == res["state"][2, 1, 4]
    assert float(ds["input"].sel(axis="z").isel(step=0, agent=0)) == res["input"][0, 0, 2]
    assert ds.attrs["complete"] == 1 and ds.attrs["complete"].dtype == np.int8 and ds.attrs["embedding"] == 1
    with pytest.raises(Exception, match=r"to_xarray\(separator=3\): not a string; valid example: to_xarray\('_'\)"):
        res.to_xarray(3)
    flat = res.to_xarray("_")
    assert "solver_path" in flat and "solver/path" not in flat
    pytest.importorskip("h5netcdf")   # in the [test] extra; netCDF4 where it is installed
    for engine in ["h5netcdf"] + (["netcdf4"] if _importable("netCDF4") else []):
        out = tmp_path / f"{engine}.nc"
        flat.to_netcdf(out, engine=engine)
        with xr.open_dataset(out, engine=engine) as back:
            assert list(back["component"].values) == ["x", "y", "z", "xd", "yd", "zd"], engine
            assert back.attrs["complete"] == 1 and back.attrs["config_resolved"] == res.attrs["config_resolved"]
            np.testing.assert_array_equal(back["state"].values, res["state"])
            np.testing.assert_array_equal(back["solver_fallback"].values, res["solver/fallback"])
            assert list(back["solver_path"].values[0]) == list(res["solver/path"][0])


def _importable(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def test_the_xarray_extra_installs_the_engine_the_readme_gives_xarray():
    import tomllib

    readme = (REPO / "README.md").read_text()
    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    engines = set(re.findall(r'engine="(\w+)"', readme))
    assert "h5netcdf" in engines and "pip install '.[xarray]'" in readme
    packages = {re.split(r"[<>=\[ ]", req)[0].lower() for req in extras["xarray"]}
    assert {"xarray", "h5netcdf"} <= packages, extras["xarray"]


def test_a_schema_1_file_is_cut_to_its_steps_in_every_run_axis_dataset(tmp_path):
    # a schema-1 file whose steps_done attribute counts fewer steps than its datasets hold (a
    # run stopped between writing its records and counting them): the reader takes every
    # dataset's kind from the schema, net/* included (a hand-written list once missed them)
    import shutil

    import h5py

    from tsnr_cli import open_result
    from tsnr_cli.io.schema import run_length

    golden = REPO / "tests" / "regression" / "golden" / "auxiliary_f2_net.h5"
    path = tmp_path / "cut.h5"
    shutil.copyfile(golden, path)
    with h5py.File(path, "r+") as f:
        assert f.attrs["schema_version"] == 1 and f.attrs["steps_done"] == 20
        f.attrs["steps_done"] = 10
    res, full = open_result(path), open_result(golden)
    assert res.n_steps == 10
    kinds = {}
    for key, arr in res.data.items():
        spec = BY_PATH[key]
        if spec.kind != "static":
            kinds.setdefault(spec.kind, set()).add(key)
            assert len(arr) == run_length(spec.kind, 10, 5), key   # the golden run recorded nodes every 5 steps
            np.testing.assert_array_equal(arr, full[key][: len(arr)], err_msg=key)
    assert {"net/cable_tension", "net/force_on_spacecraft", "net/energy_kinetic", "net/energy_elastic"} <= kinds["step"]
    assert {"time", "state", "observer/x_e"} <= kinds["sample"] and "net/node_time" in kinds["node_sample"]
    assert res["net/node_time"][-1] <= res["time"][-1]
    xr = pytest.importorskip("xarray")
    ds = res.to_xarray()
    assert isinstance(ds, xr.Dataset) and ds.sizes["step"] == 10 and ds.sizes["time"] == 11 and ds.sizes["node_time"] == 2
    assert ds["net/cable_tension"].dims == ("step", "agent")
