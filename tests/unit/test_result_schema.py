"""The result schema is the one declaration of every dataset: the writer lays files out
from it, the reader, the README's table and every dataset name the code reads come from it."""

import re
from pathlib import Path

import numpy as np
import pytest

from tsnr_cli.io.schema import AXIS_SCALES, BY_PATH, COORDINATES, DATASETS, dimension_names, markdown_table

REPO = Path(__file__).resolve().parents[2]


def test_the_readme_table_is_the_schema():
    assert markdown_table() in (REPO / "README.md").read_text()


def test_every_dataset_name_the_code_reads_is_declared():
    # res["state"], res.get("net/node_time"), "observer/x_e" in res, load_result(..., keys) tuples
    pattern = re.compile(r"""(?:\w+\[|\.get\(|in\s+\w*|KEYS = \(|,\s*)["']((?:observer|solver|net|model|plant)/[\w]+|"""
                         r"""time|state|reference|input|input_aux|disturbance|distance|distance_pairs|lyapunov|"""
                         r"""prediction|offsets|adjacency|fbar)["']""")
    used = set()
    for path in (REPO / "tsnr_cli").rglob("*.py"):
        used |= set(pattern.findall(path.read_text()))
    assert len(used) > 30
    assert sorted(used - set(BY_PATH)) == []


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
