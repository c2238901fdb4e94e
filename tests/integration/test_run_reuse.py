"""Runs with the same physics are computed once and stored as copies under their own names."""

import h5py
import numpy as np

from tsnr_cli.config.loading import load_study
from tsnr_cli.runner import execute_many, is_current, physics_key
from tsnr_cli.store import load_result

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
    results = execute_many(specs, paths, False, 1)
    assert [r[1] for r in results] == [None, None, None]
    with h5py.File(paths[0]) as a, h5py.File(paths[1]) as b, h5py.File(paths[2]) as c:
        assert "computed_as" not in a.attrs and "computed_as" not in c.attrs
        assert b.attrs["computed_as"] == paths[0].name
        assert b.attrs["name"] == specs[1].name and a.attrs["name"] == specs[0].name
        assert "controller.embedding" in b.attrs["overrides"]
    first, copy, other = (load_result(p) for p in paths)
    assert np.array_equal(first.data["state"], copy.data["state"])
    assert not np.array_equal(first.data["state"], other.data["state"])
    assert all(is_current(p, s) for p, s in zip(paths, specs))
    assert not list(tmp_path.glob("*.part"))


def test_reproduce_copies_a_missing_run_from_its_stored_twin(tmp_path, configs_dir):
    # an interrupted study: the computed run is there, its copy under another name is not
    from tsnr_cli.reproduce import Study, run_studies

    cfg = tmp_path / "reuse.yaml"
    cfg.write_text(STUDY.format(base=configs_dir / "base.yaml"))
    specs = load_study(cfg, [])[:2]
    paths = [tmp_path / f"{s.name}.h5" for s in specs]
    execute_many(specs[:1], paths[:1], False, 1)
    lines = []
    outcomes = run_studies([Study(cfg, specs, paths)], 1, False, lines.append)
    assert outcomes == [] and any("copies of stored runs" in line for line in lines), lines
    with h5py.File(paths[1]) as b:
        assert b.attrs["computed_as"] == paths[0].name
    assert is_current(paths[1], specs[1])
