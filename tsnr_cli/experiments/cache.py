"""When two runs are the same, and reusing a stored one.

One rule for every command: two runs are the same when their :func:`physics_key` is
equal (the resolved config without names and output path). A stored file is reused only
when it is complete and holds exactly this spec's resolved config (:func:`is_current`);
a run whose same-physics twin is stored is written as a copy of it (:func:`copy_run`),
recorded as such in ``computed_as``.
"""

from __future__ import annotations

import json
from pathlib import Path

from tsnr_cli.config.loading import RunSpec, dump_config
from tsnr_cli.config.schema import DESIGN_FIELDS


def physics_key(spec: RunSpec) -> str:
    """What decides every number a run stores: its resolved config without the name,
    description and output path, the controller flags resolved from the variant preset (so
    that ``embedding: true`` on ``dlmpc`` equals the preset). Runs with equal keys compute
    the same data."""
    d = spec.config.model_dump(mode="json")
    for k in ("name", "description"):
        d.pop(k, None)
    d["output"].pop("path", None)
    c = spec.config.controller
    d["controller"].update(zip(("embedding", "contraction", "aux_state"), c.resolved_flags()))
    if c.embedding_mode() == "horizon":
        d["controller"]["embedding"] = "horizon"
    d["controller"].update({k: c.design(k) for k in DESIGN_FIELDS})
    return json.dumps(d, sort_keys=True)


def is_current(path: Path, spec: RunSpec) -> bool:
    """True when ``path`` holds a complete run of exactly this resolved config."""
    from tsnr_cli.errors import ResultFileError
    from tsnr_cli.store import read_attrs

    if not Path(path).exists():
        return False
    try:
        attrs = read_attrs(path)
    except ResultFileError:
        return False
    return bool(attrs.get("complete")) and attrs.get("config_resolved") == dump_config(spec.config)


def copy_run(source: Path, spec: RunSpec, path: Path) -> None:
    """Store the run of ``spec`` at ``path`` as a copy of ``source``, a complete run with the
    same :func:`physics_key`: same data, this spec's names and config, and ``computed_as``
    naming the file that was computed."""
    import shutil

    import h5py

    from tsnr_cli.runner import spec_attrs
    from tsnr_cli.store import ResultLock

    tmp = path.with_name(path.name + ".part")
    with ResultLock(path):  # the one-writer rule holds for copies too
        shutil.copyfile(source, tmp)
        with h5py.File(tmp, "r+") as f:
            for key, value in spec_attrs(spec).items():
                f.attrs[key] = value
            f.attrs["computed_as"] = str(f.attrs.get("computed_as", source.name))
        tmp.replace(path)
