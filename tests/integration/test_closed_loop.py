"""The auxiliary closed loop end to end: determinism, stored records, plants, interruption."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from tsnr_cli.config.loading import load_study
from tsnr_cli.experiments.run import execute
from tsnr_cli.io.results import load_result


def run(configs_dir, tmp_path, name, *sets):
    spec = load_study(configs_dir / "base.yaml", ["controller.variant=auxiliary", "simulation.duration_s=5", *sets])[0]
    return load_result(execute(spec, tmp_path / f"{name}.h5"))


def test_same_config_and_seed_give_identical_datasets(configs_dir, tmp_path):
    a = run(configs_dir, tmp_path, "a", "disturbance.kind=f1", "simulation.seed=3")
    b = run(configs_dir, tmp_path, "b", "disturbance.kind=f1", "simulation.seed=3")
    c = run(configs_dir, tmp_path, "c", "disturbance.kind=f1", "simulation.seed=4")
    for key in ("state", "input", "disturbance", "observer/x_e", "distance", "lyapunov"):
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["disturbance"], c["disturbance"])


def test_stored_f1_disturbance_is_the_spec_draw(configs_dir, tmp_path):
    res = run(configs_dir, tmp_path, "f1", "disturbance.kind=f1", "simulation.seed=11")
    rng = np.random.default_rng(11)
    expect = np.array([[rng.uniform(-0.005, 0.005, 3) for _ in range(4)] for _ in range(res.n_steps)])
    assert np.array_equal(res["disturbance"], expect)


def test_records_have_the_documented_shapes_and_provenance(configs_dir, tmp_path):
    res = run(configs_dir, tmp_path, "shapes")
    k, m = 50, 4
    assert res["time"].shape == (k + 1,)
    assert res["state"].shape == (k + 1, m, 6)
    assert res["input"].shape == (k, m, 3) and res["input_aux"].shape == (k, m, 3)
    assert res["reference"].shape == (k + 1, m, 6)
    assert res["disturbance"].shape == (k, m, 3)
    assert res["distance"].shape == (k + 1, 3) and res.pairs == [(1, 2), (2, 3), (3, 4)]
    assert res["lyapunov"].shape == (k, m)
    for key in ("observer/x_o", "observer/x_e", "observer/psi"):
        assert res[key].shape == (k + 1, m, 6)
    assert res.complete and res.attrs["status"] == "complete"
    for attr in ("config_resolved", "config_sources", "versions", "seed", "started", "finished", "wall_time_s", "schema_version"):
        assert attr in res.attrs
    assert res.config.controller.variant == "auxiliary" and res.is_auxiliary
    assert np.all(np.abs(res["input"]) <= 0.02 + 1e-15)
    # distance dataset is the neighbour distance of the stored states
    assert np.allclose(res["distance"][:, 0], np.linalg.norm(res["state"][:, 0, :3] - res["state"][:, 1, :3], axis=1))
    with h5py.File(res.path) as f:
        assert f["input"].attrs["units"] == "m/s^2"


def test_discrete_plant_is_the_zoh_model(configs_dir, tmp_path):
    res = run(configs_dir, tmp_path, "zoh", "disturbance.kind=f2")
    a, b = res["model/A"], res["model/B"]
    x, u, f = res["state"], res["input"], res["disturbance"]
    pred = x[:-1] @ a.T + (u + f) @ b.T
    assert np.allclose(pred, x[1:], atol=1e-13)


def test_continuous_plant_matches_discrete_under_held_disturbance(configs_dir, tmp_path):
    disc = run(configs_dir, tmp_path, "d", "disturbance.kind=f1")
    cont = run(configs_dir, tmp_path, "c", "disturbance.kind=f1", "simulation.plant=continuous")
    # ZOH is exact for the held f1: the RK4 plant must agree to integration accuracy
    assert np.max(np.abs(disc["state"] - cont["state"])) < 1e-9


def test_lyapunov_record_is_the_spec_value(configs_dir, tmp_path):
    res = run(configs_dir, tmp_path, "v")
    chi = np.concatenate([res["observer/x_e"][:-1], res["observer/psi"][:-1]], axis=-1)
    e = res["reference"][:-1] - res["state"][:-1]
    v = 0.5 * np.sum(chi**2, axis=-1) + 0.5 * np.sum(e**2, axis=-1)  # Q_chi = I, Q_e = I
    assert np.allclose(res["lyapunov"], v)


def test_existing_result_is_not_overwritten_without_force(configs_dir, tmp_path, cli):
    out = tmp_path / "r.h5"
    args = ("run", configs_dir / "base.yaml", "--set", "controller.variant=auxiliary", "--set", "simulation.duration_s=1", "-o", out, "-q")
    assert cli(*args)[0] == 0
    code, _, err = cli(*args)
    assert code == 2 and "exists; pass --force" in err
    assert cli(*args, "--force")[0] == 0


def test_show_reports_metrics_and_rejects_foreign_files(configs_dir, tmp_path, cli):
    res = run(configs_dir, tmp_path, "show")
    code, out, _ = cli("show", res.path)
    assert code == 0 and "complete" in out and "centre error" in out and "fuel" in out
    (tmp_path / "foreign.h5").write_bytes(b"not an hdf5 file")
    code, _, err = cli("show", tmp_path / "foreign.h5")
    assert code == 2 and "foreign.h5: not an HDF5 file" in err and "Traceback" not in err
    # a config where a result belongs gets the command that writes one
    code, _, err = cli("show", configs_dir / "f3.yaml")
    assert code == 2 and err.count("\n") == 1 and "f3.yaml: a config, not a result file; `tsnr run " in err
    code, _, err = cli("show", tmp_path)
    assert code == 2 and "a directory, not a result file" in err
    # empty files: a config by its name, else an empty result (h5py's "file signature not found" before)
    (tmp_path / "empty.yaml").write_text("")
    (tmp_path / "empty.h5").write_text("")
    assert "empty.yaml: a config, not a result file" in cli("show", tmp_path / "empty.yaml")[2]
    assert "empty.h5: an empty file, nothing to read yet" in cli("show", tmp_path / "empty.h5")[2]
    # damaged HDF5 (the signature kept, the rest cut off) says so
    damaged = tmp_path / "damaged.h5"
    damaged.write_bytes(Path(res.path).read_bytes()[:2048])
    code, _, err = cli("show", damaged)
    assert code == 2 and "cannot read the result file" in err and "damaged or still being written" in err
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    code, _, err = cli("show", tmp_path / "other.h5")
    assert code == 2 and "not a tsnr result file" in err


def test_show_of_a_topology_without_neighbour_pairs_says_so(configs_dir, tmp_path, cli):
    """Every agent hears only the leader: no pair, so no formation error or distance (it printed nan m)."""
    res = run(configs_dir, tmp_path, "star", "topology.adjacency=[[0,0,0,0,0],[1,0,0,0,0],[1,0,0,0,0],[1,0,0,0,0],[1,0,0,0,0]]")
    assert len(res.pairs) == 0
    code, out, _ = cli("show", res.path)
    assert code == 0 and "nan" not in out and "the topology has no neighbour pairs" in out and "centre error" in out


def test_show_json_is_strict_json(configs_dir, tmp_path, cli):
    # a 5 s run never settles: its settling time is undefined, and json.dumps wrote NaN,
    # which JavaScript's JSON.parse, Go and serde refuse
    res = run(configs_dir, tmp_path, "strict")
    code, out, _ = cli("show", res.path, "--json")

    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    entry = json.loads(out, parse_constant=refuse)[str(res.path)]
    assert code == 0 and entry["settling_time_s"] is None and entry["steps"] == res.n_steps
    # a window with no sample in it is refused, as by tsnr report (it printed NaN metrics)
    code, _, err = cli("show", res.path, "--window", "0")
    assert code == 2 and err.strip() == ("tsnr: error: window = 0.0: the steady-state window is a fraction of the run, "
                                         "0 < window <= 1 (e.g. 0.3)")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_a_readable_incomplete_file(configs_dir, tmp_path, sig):
    out = tmp_path / "interrupted.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tsnr_cli.cli", "run", str(configs_dir / "base.yaml"), "--set", "controller.variant=auxiliary",
         "--set", "simulation.duration_s=2000", "-o", str(out), "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline:  # wait until some steps are on disk
        time.sleep(0.3)
        if out.exists():
            try:
                with h5py.File(out, "r", locking=False) as f:
                    if f["steps_done"][()] >= 200:
                        break
            except (OSError, KeyError):
                pass
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "marked incomplete" in err and "Traceback" not in err
    res = load_result(out)
    assert not res.complete and res.attrs["status"] == "interrupted"
    assert 200 <= res.n_steps < 20000
    assert res["state"].shape[0] == res.n_steps + 1
    assert np.all(np.isfinite(res["state"]))
