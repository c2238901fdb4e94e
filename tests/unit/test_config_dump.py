"""The stored config text does not depend on which YAML emitter wrote it: runs stored before
dump_config used libyaml's emitter must still be recognised as the same config (reuse)."""

import pytest
import yaml

from tsnr_cli.config.loading import dump_config, load_study


@pytest.mark.skipif(not hasattr(yaml, "CSafeDumper"), reason="PyYAML without libyaml: only one emitter")
def test_libyaml_and_python_emitters_write_the_same_config_text(configs_dir):
    files = sorted(configs_dir.rglob("*.yaml"))
    assert len(files) >= 10
    for path in files:
        for spec in load_study(path):
            data = spec.config.model_dump(mode="json")
            assert dump_config(spec.config) == yaml.safe_dump(data, sort_keys=False, width=120), spec.name
