"""Runs with the same physics are computed once and stored as copies under their own names."""

import h5py
import numpy as np

from tsnr_cli.config.loading import load_study
from tsnr_cli.experiments.cache import computed_file, is_current, physics_key
from tsnr_cli.experiments.launcher import Launcher, launch, plan
from tsnr_cli.io.results import load_result

STUDY = """\
extends: {base}
name: reuse
simulation: {{plant: discrete, duration_s: 1.0}}
disturbance: {{kind: f2}}
runs:
  - name: preset
    set: {{}}
  - name: explicit-flags
    set: {{controller.embedding: true, controller.contraction: worst_case}}
  - name: other
    set: {{controller.embedding: false}}
"""


def test_same_physics_is_computed_once_and_copied(tmp_path, configs_dir):
    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = load_study(cfg, [])
    assert len({physics_key(s) for s in specs}) == 2       # the explicit flags equal the dlmpc preset
    paths = [tmp_path / f"{s.name}.h5" for s in specs]
    with Launcher(1) as launcher:
        results = launch(specs, paths, launcher)
    assert [(r.status, r.error, r.copy_of) for r in results] == [("complete", None, None),
                                                                  ("complete", None, paths[0]),
                                                                  ("complete", None, None)]
    with h5py.File(paths[0]) as a, h5py.File(paths[1]) as b, h5py.File(paths[2]) as c:
        assert "computed_as" not in a.attrs and "computed_as" not in c.attrs
        assert b.attrs["computed_as"] == str(paths[0].resolve())
        assert b.attrs["name"] == specs[1].name and a.attrs["name"] == specs[0].name
        assert "controller.embedding" in b.attrs["overrides"]
    first, copy, other = (load_result(p) for p in paths)
    assert np.array_equal(first.data["state"], copy.data["state"])
    assert not np.array_equal(first.data["state"], other.data["state"])
    assert all(is_current(p, s) for p, s in zip(paths, specs))
    assert not list(tmp_path.glob("*.part"))


def test_the_computed_file_of_a_run_and_of_its_copies_is_the_same(tmp_path):
    """A copy names the computed file by its absolute path; files written before that hold
    the bare name of a file beside them, which still resolves to the same file."""
    own = tmp_path / "d" / "copy.h5"
    assert computed_file({}, own) == own.resolve()
    assert computed_file({"computed_as": str(tmp_path / "e" / "run.h5")}, own) == (tmp_path / "e" / "run.h5")
    assert computed_file({"computed_as": "run.h5"}, own) == (tmp_path / "d" / "run.h5").resolve()


def test_reproduce_copies_a_missing_run_from_its_stored_twin(tmp_path, configs_dir):
    # an interrupted study: the computed run is there, its copy under another name is not
    from tsnr_cli.experiments.reproduce import Study, run_studies

    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = load_study(cfg, [])[:2]
    paths = [tmp_path / f"{s.name}.h5" for s in specs]
    with Launcher(1) as launcher:
        launch(specs[:1], paths[:1], launcher)
        lines = []
        outcomes = run_studies([Study(cfg, specs, paths)], launcher, False, lines.append)
    assert [o.status for o in outcomes] == ["reused", "complete"] and outcomes[1].copy_of == paths[0]
    assert any("copies of stored runs" in line for line in lines), lines
    assert not any("running" in line for line in lines), lines
    with h5py.File(paths[1]) as b:
        assert b.attrs["computed_as"] == str(paths[0].resolve())
    assert is_current(paths[1], specs[1])


def test_the_plan_reuses_only_complete_files_of_the_same_config(tmp_path, configs_dir):
    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = load_study(cfg, [])
    paths = [tmp_path / f"{s.name}.h5" for s in specs]
    p = plan(specs, paths, reuse=True)
    assert p.reused == [] and p.copied == {} and p.computed == [0, 2] and p.twins == {0: [1]}
    with Launcher(1) as launcher:
        launch(specs, paths, launcher)
    with h5py.File(paths[2], "r+") as f:       # an interrupted run is computed again
        f.attrs["complete"] = False
    p = plan(specs, paths, reuse=True)
    assert p.reused == [0, 1] and p.computed == [2]
    assert plan(specs, paths, reuse=False).computed == [0, 2]


def test_pool_workers_run_many_experiments_with_the_in_process_results(tmp_path, configs_dir):
    """A local pool's (warm) workers each run several experiments, and the results are the
    in-process results bit for bit."""
    import os

    from tsnr_cli.experiments.launcher import run_to_file

    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = [s for s in load_study(cfg, []) if s.label != "explicit-flags"]
    here = [tmp_path / f"here-{s.name}.h5" for s in specs]
    there = [tmp_path / f"pool-{s.name}.h5" for s in specs]
    with Launcher(1) as launcher:
        launch(specs, here, launcher)
    with Launcher(2) as launcher:
        pids = {launcher.submit(os.getpid).result() for _ in range(4)}
        futures = [launcher.submit(run_to_file, (s, p, True)) for s, p in zip(specs, there)]
        assert [f.result()[1] for f in launcher.as_completed(futures)] == [None, None]
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    for a, b in zip(here, there):
        assert np.array_equal(load_result(a)["input"], load_result(b)["input"])


def test_a_pool_starts_all_its_workers_when_it_opens():
    # so that they warm up while the caller loads its study (tsnr sweep opens the pool first)
    with Launcher(2) as launcher:
        assert len(launcher._pool._processes) == 2


def test_the_run_store_shares_runs_between_commands_by_their_physics(tmp_path, configs_dir):
    # what one command computed (a sweep, say), another (an audit) copies, under its own name
    import h5py

    from tsnr_cli.experiments.cache import RunStore

    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = load_study(cfg, [])
    store = RunStore(tmp_path / "store")
    first = tmp_path / "first" / "preset.h5"
    first.parent.mkdir()
    with Launcher(1) as launcher:
        assert launch(specs[:1], [first], launcher, store=store)[0].copy_of is None
        entry = store.find(specs[1])            # the explicit flags are the preset's physics
        assert entry == store.path(specs[0]) and store.find(specs[2]) is None
        later = tmp_path / "later" / "explicit.h5"       # into a directory not made yet
        p = plan(specs[1:], [later, tmp_path / "later" / "other.h5"], reuse=True, store=store)
        assert p.copied == {0: entry} and p.computed == [1]
        p.run(launcher)
    with h5py.File(later) as f:
        assert f.attrs["computed_as"] == str(first.resolve()) and f.attrs["name"] == specs[1].name
    assert np.array_equal(load_result(first).data["state"], load_result(later).data["state"])
    assert store.find(specs[2]) is not None         # what the second plan computed was added
    # an entry that is not a complete run is never used
    with h5py.File(entry, "r+") as f:
        f.attrs["complete"] = False
    assert store.find(specs[0]) is None
    assert plan(specs[:1], [tmp_path / "x.h5"], reuse=True, store=store).computed == [0]


FORK_CHECK = """\
import sys, threading
from pathlib import Path


def main(tmp):
    import h5py, numpy as np
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.launcher import Launcher, launch, start_method
    from tsnr_cli.io.results import load_result

    specs = [s for s in load_study(tmp / "reuse.yaml", []) if s.label != "explicit-flags"]
    here, there = ([tmp / f"{where}-{s.name}.h5" for s in specs] for where in ("here", "pool"))
    with Launcher(1) as launcher:
        launch(specs, here, launcher)
    chosen = [start_method()]
    with Launcher(2) as launcher:
        launch(specs, there, launcher)
    same = all(np.array_equal(load_result(a)["input"], load_result(b)["input"]) for a, b in zip(here, there))
    with h5py.File(here[0]):
        chosen.append(start_method())
    stop = threading.Event()
    threading.Thread(target=stop.wait).start()
    chosen.append(start_method())
    stop.set()
    print(*chosen, same)


if __name__ == "__main__":  # a spawned worker imports this file again
    main(Path(sys.argv[1]))
"""


def test_pool_workers_are_forked_only_where_safe_with_the_same_results(tmp_path, configs_dir):
    """Forked workers start with this process's imports (faster); a process with another
    thread or an open HDF5 file spawns them instead. Forked or not, the results are the
    in-process ones bit for bit. In a fresh process with one BLAS thread, as the CLI sets
    it: this one may run threads of its own."""
    import os
    import subprocess
    import sys

    from tsnr_cli.cli import BLAS_THREAD_VARIABLES

    (tmp_path / "reuse.yaml").write_text(STUDY.format(base=configs_dir / "base.yaml"))
    script = tmp_path / "fork_check.py"
    script.write_text(FORK_CHECK)
    env = {**os.environ, **dict.fromkeys(BLAS_THREAD_VARIABLES, "1")}
    res = subprocess.run([sys.executable, script, tmp_path], capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    expected = "fork spawn spawn True" if sys.platform.startswith("linux") else "spawn spawn spawn True"
    assert res.stdout.split() == expected.split()
