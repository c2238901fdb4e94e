"""The stored config text does not depend on which YAML emitter wrote it: runs stored before
dump_config used libyaml's emitter must still be recognised as the same config (reuse)."""

import pytest
import yaml

from tsnr_cli.config.loading import dump_config, load_study
from tsnr_cli.model.design import auxiliary_gain


@pytest.mark.skipif(not hasattr(yaml, "CSafeDumper"), reason="PyYAML without libyaml: only one emitter")
def test_libyaml_and_python_emitters_write_the_same_config_text(configs_dir):
    files = sorted(f for f in configs_dir.rglob("*.yaml") if f.name != "audit.yaml")  # not an experiment
    assert len(files) >= 10
    for path in files:
        for spec in load_study(path):
            data = spec.config.model_dump(mode="json")
            assert dump_config(spec.config) == yaml.safe_dump(data, sort_keys=False, width=120), spec.name


@pytest.mark.parametrize("sets", [[], ["controller.variant=dlmpc-certified"], ["controller.aux_bandwidth_radps=0.5"],
                                  ["controller.gain_position=5.0"],
                                  ["controller.aux_bandwidth_radps=0.2", "controller.aux_damping=0.8"]])
def test_a_resolved_config_validates_again_to_the_same_experiment(configs_dir, tmp_path, sets):
    """What a run stores (and `tsnr validate --full` prints) is a config: run again, it is the
    same experiment. A rule keyed on which fields a file wrote would break this."""
    from tsnr_cli.errors import ConfigError
    from tsnr_cli.experiments.cache import physics_key

    checked = 0
    for path in sorted(configs_dir.rglob("*.yaml")):
        try:
            specs = load_study(path, sets)
        except ConfigError:   # the override does not fit this file (its runs give the law as a bandwidth)
            continue
        for spec in specs:
            checked += 1
            again = tmp_path / "again.yaml"
            again.write_text(dump_config(spec.config))
            (twin,) = load_study(again)
            assert dump_config(twin.config) == dump_config(spec.config), spec.name
            assert physics_key(twin) == physics_key(spec), spec.name
            assert (auxiliary_gain(twin.config.controller) == auxiliary_gain(spec.config.controller)).all(), spec.name
    assert checked >= 40
