"""Nothing lost, nothing leaked: SIGKILL, full disks, two writers, dead parents, absurd values.

Each test breaks a run the way it breaks on a cluster, then opens what is left and compares
it with the same run uninterrupted.
"""

import csv
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from tsnr_cli.config.loading import load_study
from tsnr_cli.errors import ResultWriteError
from tsnr_cli.experiments.run import execute
from tsnr_cli.io.results import load_result

AUX = ["controller.variant=auxiliary", "output.record_prediction=false", "simulation.plant=discrete"]
# net-plant runs store node states every 3 steps (node_sample datasets)
# (overrides, kill points as fractions of the run); -1: at sample 0. The runs last a few
# seconds, so that the kill lands before the end: a 60 s net run (0.85 s) once finished
# between the poll that saw its mid-run flush and the kill
CASES = {"discrete": (["simulation.duration_s=1200"], (-1, 0.2, 0.5)),
         "net": (["simulation.plant=net", "simulation.duration_s=240", "net.record_every=3"], (0.4,))}
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def tsnr(*args) -> list[str]:
    return [sys.executable, "-m", "tsnr_cli.cli", *map(str, args)]


def steps_on_disk(path: Path) -> int:
    """The writer's steps_done as a second process sees it (-1 before sample 0)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["steps_done"][()])
    except (OSError, KeyError):
        return -2


def wait_for_steps(path: Path, n: int, proc, timeout_s: float = 90.0) -> int:
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        done = steps_on_disk(path)
        if done >= n:
            return done
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {n} steps (process exit {proc.poll()})")


def assert_prefix_of(kept, full):
    """Every dataset of ``kept`` equals the start of the same dataset of ``full``, bit for bit."""
    assert set(kept.data) == set(full.data)
    for key, arr in kept.data.items():
        ref = full[key]
        if key.startswith("solver/") and key.endswith("time_s"):
            continue  # wall-clock measurements
        if arr.shape != ref.shape:
            ref = ref[: arr.shape[0]]
        assert arr.shape == ref.shape, key
        assert np.array_equal(arr, ref, equal_nan=arr.dtype.kind == "f"), f"{key} differs from the uninterrupted run"


@pytest.mark.parametrize("case", CASES)
def test_sigkill_keeps_every_flushed_step_bit_for_bit(case, configs_dir, tmp_path, cli):
    sets, points = CASES[case]
    sets = [*AUX, *sets]
    full = load_result(execute(load_study(configs_dir / "f2.yaml", sets)[0], tmp_path / "full.h5"))
    n = full.n_steps
    for i, target in enumerate(max(0, int(p * n)) for p in points):
        out = tmp_path / f"killed{i}.h5"
        proc = subprocess.Popen(tsnr("run", configs_dir / "f2.yaml", *[f"--set={s}" for s in sets], "-o", out, "-q"),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seen = wait_for_steps(out, target, proc)
        proc.send_signal(signal.SIGSTOP)  # freeze it where it is (the run is fast), then kill it there
        proc.kill()
        proc.wait(timeout=30)
        kept = load_result(out)
        assert not kept.complete and kept.attrs["status"] == "killed while running"
        assert seen <= kept.n_steps < n  # nothing that was on disk is lost
        assert_prefix_of(kept, full)
        code, text, err = cli("show", out)
        assert code == 0 and "[killed while running]" in text and f"{kept.n_steps} steps" in text, err
        # the wall time is written at close, which never came; no metric of no steps either
        assert "wall -," in text and "nan" not in text
        if kept.n_steps == 0:  # killed right after the initial sample
            assert "no control step stored, only the initial sample: nothing to measure" in text


def test_killed_before_the_first_sample_says_so(configs_dir, tmp_path, cli):
    out = tmp_path / "early.h5"
    # DLMPC loads its kernels after the file is laid out and before sample 0: a window to kill in
    proc = subprocess.Popen(tsnr("run", configs_dir / "base.yaml", "-o", out, "-q"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_steps(out, -1, proc)
    proc.send_signal(signal.SIGSTOP)
    proc.kill()
    proc.wait(timeout=30)
    with h5py.File(out, "r") as f:  # laid out in full, nothing counted yet
        assert f["state"].shape == (1001, 4, 6) and f["steps_done"][()] == -1
    code, _, err = cli("show", out)
    assert code == 2 and err.count("\n") == 1
    assert f"{out}: the run was stopped before its first sample was stored (status 'killed while running')" in err


def tmpfs(path: Path, size: str) -> bool:
    path.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def test_full_disk_is_found_before_the_loop(configs_dir, tmp_path):
    mnt = tmp_path / "small"
    if not tmpfs(mnt, "8m"):
        pytest.skip("mounting a tmpfs needs root; the simulated write failure below covers the rest")
    proc = None
    try:
        out = mnt / "run.h5"
        res = subprocess.run(tsnr("run", configs_dir / "f2.yaml", *[f"--set={s}" for s in AUX],
                                  "--set=simulation.duration_s=20000", "-o", out, "-q"),
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 3, res.stderr
        assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
        assert f"{out}: not enough space on the file system: the run needs about" in res.stderr
        assert not out.exists()  # refused before anything was written
        # a disk filled by someone else after the start: the space was claimed at creation
        slow = ["output.record_prediction=false", "simulation.plant=discrete", "simulation.duration_s=200"]  # DLMPC
        proc = subprocess.Popen(tsnr("run", configs_dir / "f2.yaml", *[f"--set={s}" for s in slow], "-o", out, "-q"),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wait_for_steps(out, 1, proc)
        with open(mnt / "filler", "wb", buffering=0) as fh:
            try:
                while True:
                    fh.write(b"\0" * 65536)
            except OSError:
                pass
        assert shutil.disk_usage(mnt).free < 65536
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert load_result(out).complete and load_result(out).n_steps == 2000
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_write_failure_mid_run_is_one_line_and_keeps_the_flushed_steps(configs_dir, tmp_path, monkeypatch):
    """A simulated I/O error at the h5py layer (as a full copy-on-write disk or a dying
    device gives), raised by the 40th HDF5 flush (the writer flushes after every record)."""
    spec = load_study(configs_dir / "f2.yaml", [*AUX, "simulation.duration_s=20"])[0]
    full = load_result(execute(spec, tmp_path / "full.h5"))
    import tsnr_cli.io.results as store

    calls = {"n": 0}
    real_flush = h5py.File.flush

    def failing_flush(self):
        calls["n"] += 1
        if calls["n"] == 40:
            raise RuntimeError("Unable to synchronously flush file (file write failed: errno = 5, "
                               "error message = 'Input/output error', buf = 0x0)")
        return real_flush(self)

    monkeypatch.setattr(h5py.File, "flush", failing_flush)
    out = tmp_path / "broken.h5"
    real_init = store.RunWriter.__init__

    def init(self, *args, **kwargs):  # flush after every record
        real_init(self, *args, **kwargs)
        self.flush_interval_s = 0.0

    monkeypatch.setattr(store.RunWriter, "__init__", init)
    with pytest.raises(ResultWriteError) as err:
        execute(spec, out)
    msg = str(err.value)
    assert msg.startswith(f"{out}: cannot write the result file (Input/output error); the ")
    assert "steps stored before it stay readable, marked incomplete" in msg
    monkeypatch.undo()
    kept = load_result(out)
    assert not kept.complete and kept.attrs["status"].startswith("failed: ")
    assert 0 < kept.n_steps < full.n_steps and f"the {kept.n_steps} steps" in msg
    assert_prefix_of(kept, full)


def test_output_directory_removed_mid_run(configs_dir, tmp_path):
    out_dir = tmp_path / "gone"
    out = out_dir / "run.h5"
    proc = subprocess.Popen(tsnr("run", configs_dir / "f2.yaml", *[f"--set={s}" for s in AUX],
                                 "--set=simulation.duration_s=5000", "-o", out, "-q"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for_steps(out, 100, proc)
    shutil.rmtree(out_dir)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3 and err.count("\n") == 1 and "Traceback" not in err
    assert f"{out}: the result file was removed while the run was writing it" in err


def test_second_writer_is_refused_and_a_killed_writers_lock_blocks_nobody(configs_dir, tmp_path):
    out = tmp_path / "same.h5"
    args = ("run", configs_dir / "f2.yaml", *[f"--set={s}" for s in AUX], "--set=simulation.duration_s=3000", "-o", out, "-q")
    first = subprocess.Popen(tsnr(*args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_steps(out, 10, first)
    second = subprocess.run(tsnr(*args, "--force"), capture_output=True, text=True, timeout=60)
    assert second.returncode == 3 and second.stderr.count("\n") == 1
    assert f"another tsnr is writing this file (pid {first.pid} on host {os.uname().nodename})" in second.stderr
    seen = steps_on_disk(out)
    assert load_result(out).attrs["status"] == "running"  # readable while written, its writer alive
    first.kill()
    first.wait(timeout=30)
    kept = load_result(out)  # the first writer's file, undamaged by the refused second
    assert kept.n_steps >= seen > 0 and kept.attrs["status"] == "killed while running"
    assert (tmp_path / "same.h5.lock").exists()  # left by the killed writer; its flock died with it
    third = subprocess.run(tsnr(*args, "--force", "--set=simulation.duration_s=20"), capture_output=True, text=True,
                           timeout=60)
    assert third.returncode == 0, third.stderr
    assert load_result(out).complete and not (tmp_path / "same.h5.lock").exists()


def wait_for_two_runs(out: Path, proc, timeout_s: float = 120.0) -> None:
    """Until two runs of a sweep into ``out`` have more than 10 steps on disk (both workers
    busy), the sweep ends, or the time is up; the callers assert what they need then."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and sum(steps_on_disk(p) > 10 for p in out.glob("*.h5")) < 2 and proc.poll() is None:
        time.sleep(0.05)


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent's reaping is left


# 2400 s on the discrete plant: some 6 s a run, so that the kill lands while the runs go on
# even when the test's own polling is starved of the two cores the workers use (with 800 s,
# 2 s a run, a CI run once saw both runs complete before its SIGINT arrived)
SWEEP = """\
extends: {base}
simulation:
  duration_s: 2400.0
controller:
  variant: auxiliary
output:
  record_prediction: false
grid:
  disturbance.kind: [f1, f2, f3]
"""


def index_rows(path: Path) -> list[dict]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:  # solver times are wall-clock measurements
        row.pop("solve_ms_median")
        row.pop("solve_ms_p95")
        row["status"] = row["status"].replace("reused", "complete")  # what this sweep did with a complete file
        row.pop("copy_of")  # likewise: whether it copied the run from the session's run store
    return rows


@pytest.fixture(scope="module")
def uninterrupted_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    cfg = d / "sweep.yaml"
    cfg.write_text(SWEEP.format(base=CONFIGS / "base.yaml"))
    res = subprocess.run(tsnr("sweep", cfg, "--jobs", "2", "-o", d / "full", "-q"), capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    return cfg, index_rows(d / "full" / "index.csv")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_sweep_parent_killed_leaves_no_worker_and_resumes(sig, uninterrupted_sweep, tmp_path):
    cfg, expected = uninterrupted_sweep
    out = tmp_path / "out"
    # a run store of its own: the session's already holds these runs, and copying them from
    # there would finish the sweep before there is anything to kill
    env = {**os.environ, "TSNR_STORE": str(tmp_path / "store")}
    proc = subprocess.Popen(tsnr("sweep", cfg, "--jobs", "2", "-o", out, "-q"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    wait_for_two_runs(out, proc)
    workers = children_of(proc.pid)
    assert len(workers) >= 2
    started = {p.name for p in out.glob("*.h5")}
    proc.send_signal(sig)
    proc.wait(timeout=60)
    deadline = time.time() + 10
    while time.time() < deadline and any(alive(p) for p in workers):
        time.sleep(0.1)
    assert not [p for p in workers if alive(p)], "workers outlived their parent"
    statuses = {load_result(p).attrs["status"] for p in out.glob("*.h5") if steps_on_disk(p) >= 0}
    # the workers closed their runs on the way out: none is left 'running' (a run can end
    # complete in the moments before its worker sees the signal)
    assert statuses and statuses <= {"complete", "interrupted"}, statuses
    # a worker whose run a signal stopped takes no more work: it went on with the run queued
    # for it, which ran to the end (SIGINT) or was killed mid-run by the watchdog (SIGKILL:
    # 'killed while running', seen in CI)
    assert {p.name for p in out.glob("*.h5")} <= started
    res = subprocess.run(tsnr("sweep", cfg, "--jobs", "2", "-o", out, "-q"), capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert index_rows(out / "index.csv") == expected


def test_a_killed_pool_worker_fails_its_runs_in_one_line_each_and_the_sweep_resumes(uninterrupted_sweep, tmp_path):
    """A worker killed from outside (the out-of-memory killer, say) breaks the local pool:
    the runs not finished are reported failed, the index is still written, no traceback."""
    cfg, expected = uninterrupted_sweep
    out = tmp_path / "out"
    env = {**os.environ, "TSNR_STORE": str(tmp_path / "store")}
    proc = subprocess.Popen(tsnr("sweep", cfg, "--jobs", "2", "-o", out, "-q"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    wait_for_two_runs(out, proc)
    workers = children_of(proc.pid)
    assert workers, "no worker to kill"
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr, stderr
    failed = [line for line in stderr.splitlines() if line.startswith("  failed: ")]
    assert failed and all(line.endswith("its worker process died before the run ended (BrokenProcessPool); "
                                        "rerun to compute it") for line in failed), stderr
    assert re.search(rf"3 runs: \d computed, 0 copied, 0 reused, {len(failed)} failed; index ", stdout), stdout
    assert (out / "index.csv").exists()
    res = subprocess.run(tsnr("sweep", cfg, "--jobs", "2", "-o", out, "-q"), capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert index_rows(out / "index.csv") == expected


def test_ctrl_c_of_a_dask_local_cluster_sweep_prints_tsnrs_line_only(uninterrupted_sweep, tmp_path):
    """Ctrl-C reaches the terminal's whole process group: the LocalCluster's workers each
    printed Dask's KeyboardInterrupt traceback, and the scheduler its warnings about the
    cancelled tasks, before tsnr's one line."""
    pytest.importorskip("distributed")
    cfg, _ = uninterrupted_sweep
    out = tmp_path / "out"
    env = {**os.environ, "TSNR_STORE": str(tmp_path / "store")}
    proc = subprocess.Popen(tsnr("sweep", cfg, "--cluster", "local", "--jobs", "2", "-o", out, "-q"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)   # a group of its own, as a terminal's job
    wait_for_two_runs(out, proc)
    assert proc.poll() is None, "the sweep ended before the signal"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["tsnr: error: interrupted; finished runs are kept, unfinished ones are "
                                        "marked incomplete"], err
    statuses = {load_result(p).attrs["status"] for p in out.glob("*.h5") if steps_on_disk(p) >= 0}
    assert statuses and statuses <= {"complete", "interrupted"}, statuses


def test_sweep_recomputes_truncated_and_corrupted_files(uninterrupted_sweep, tmp_path):
    cfg, expected = uninterrupted_sweep
    out = tmp_path / "out"
    shutil.copytree(Path(cfg).parent / "full", out)
    files = sorted(out.glob("*.h5"))
    truncated, corrupted = files[0], files[1]
    with open(truncated, "r+b") as fh:
        fh.truncate(truncated.stat().st_size // 2)
    with open(corrupted, "r+b") as fh:
        fh.seek(0)
        fh.write(os.urandom(4096))
    res = subprocess.run(tsnr("sweep", cfg, "--jobs", "2", "-o", out), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    # the intact file is kept; the other two are computed or copied from the run store
    assert re.search(r"3 runs: (\d) computed, (\d) copied, 1 reused, 0 failed", res.stdout), res.stdout
    assert sum(map(int, re.search(r"(\d) computed, (\d) copied", res.stdout).groups())) == 2
    assert index_rows(out / "index.csv") == expected
    assert load_result(truncated).complete and load_result(corrupted).complete


def test_absurd_disturbance_stops_with_one_line_and_keeps_the_steps_before(configs_dir, tmp_path, cli):
    out = tmp_path / "absurd.h5"
    sets = ["simulation.plant=discrete", "disturbance.kind=constant", "disturbance.constant.value_mps2=[1e200,0,0]"]
    # in-process: pytest turns any numpy warning into an error
    code, _, err = cli("run", configs_dir / "f3.yaml", *[f"--set={s}" for s in sets], "-o", out, "-q")
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 2 and "Traceback" not in err
    assert lines[0].startswith("tsnr: warning: --set 'disturbance.constant.value_mps2=[1e200,0,0]': "
                               "disturbance.constant.value_mps2: the disturbance's own bound per axis |f| <= 1e+200 "
                               "m/s^2 exceeds the input bound")
    assert lines[1] == ("tsnr: error: step 2 (t = 0.200 s): the Lyapunov value of spacecraft 1 is not finite; "
                        "the run stops with the 1 step before it stored, marked failed")
    res = load_result(out)
    assert not res.complete and res.attrs["status"].startswith("failed: step 2")
    assert res.n_steps == 1 and np.all(np.isfinite(res["state"])) and np.all(np.isfinite(res["lyapunov"]))
    assert res["state"][1, 0, 3] > 1e190  # the step kept is the absurd one, as computed
    code, text, err = cli("show", out)
    assert code == 0 and "the run failed; its 1 stored steps hold values too large for metrics" in text
    assert "inf" not in text


def test_a_generic_reader_of_an_incomplete_run_sees_nan_past_its_last_step(configs_dir, tmp_path):
    """Every float run-axis dataset is laid out with NaN as its fill value: h5py or netCDF,
    which do not know steps_done, read NaN past the stored steps rather than zeros that look
    like data (the time fell back to 0.0 after the last sample)."""
    from tsnr_cli.errors import SimulationError

    sets = ["simulation.plant=discrete", "disturbance.kind=constant", "disturbance.constant.value_mps2=[1e200,0,0]",
            "simulation.duration_s=2"]
    out = tmp_path / "failed.h5"
    with pytest.raises(SimulationError):
        execute(load_study(configs_dir / "f3.yaml", sets)[0], out)
    res = load_result(out)
    assert not res.complete and res.n_steps == 1
    with h5py.File(out) as f:
        assert f.attrs["steps_done"] == 1 and f["time"].shape == (21,)
        np.testing.assert_array_equal(f["time"][:2], res["time"])
        assert np.isnan(f["time"][2:]).all() and np.isnan(f["state"][2:]).all() and np.isnan(f["input"][1:]).all()
        assert np.isfinite(f["state"][:2]).all()
        assert (f["solver/iterations"][1:] == 0).all()   # no NaN in an integer: steps_done says
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(out, engine="h5netcdf") as nc:
        assert np.isnan(nc["time"].values[2:]).all() and np.isnan(nc["state"].values[2:]).all()


def test_a_file_laid_out_in_place_equals_one_written_from_the_layout_image(configs_dir, tmp_path, monkeypatch):
    # files above IMAGE_MAX_BYTES (long runs) are laid out in place; readers must not tell
    from tsnr_cli.io import results

    spec = load_study(configs_dir / "f2.yaml", ["simulation.duration_s=2"])[0]
    execute(spec, tmp_path / "image.h5")
    monkeypatch.setattr(results, "IMAGE_MAX_BYTES", 0)
    execute(spec, tmp_path / "in_place.h5")
    skip = {"started", "finished", "wall_time_s", "solver/solve_time_s", "solver/wall_time_s"}
    with h5py.File(tmp_path / "image.h5") as fa, h5py.File(tmp_path / "in_place.h5") as fb:
        assert {k: v for k, v in fa.attrs.items() if k not in skip}.keys() == fb.attrs.keys() - skip
        for key in fa.attrs.keys() - skip:
            assert np.array_equal(fa.attrs[key], fb.attrs[key]), key
        names = {}
        for f in (fa, fb):
            found = names.setdefault(f.filename, [])
            f.visititems(lambda k, o: found.append(k) if isinstance(o, h5py.Dataset) else None)
        image, in_place = names.values()
        assert image and sorted(image) == sorted(in_place)
        for key in image:
            a, b = fa[key], fb[key]
            assert dict(a.attrs).keys() == dict(b.attrs).keys(), key
            assert [d.label for d in a.dims] == [d.label for d in b.dims], key
            assert [len(d) for d in a.dims] == [len(d) for d in b.dims], key
            if key not in skip:
                assert a.dtype == b.dtype and np.array_equal(a[()], b[()]), key


def test_a_run_stopped_while_its_file_is_created_leaves_no_empty_file(configs_dir, tmp_path, monkeypatch):
    """The file's layout is written beside it and renamed into place: a kill within the first
    50 ms left a 0-byte result that the next run refused to overwrite."""
    from tsnr_cli.io import results

    def stopped(*args):
        raise KeyboardInterrupt  # what SIGINT or a kill does between creating the file and writing it

    monkeypatch.setattr(results, "_image", stopped)
    spec = load_study(configs_dir / "f1.yaml", AUX + ["simulation.duration_s=0.2"])[0]
    with pytest.raises(KeyboardInterrupt):
        execute(spec, tmp_path / "r.h5", force=True)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    execute(spec, tmp_path / "r.h5")  # nothing to refuse
    assert load_result(tmp_path / "r.h5").complete
