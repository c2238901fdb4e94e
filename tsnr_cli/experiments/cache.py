"""When two runs are the same, and reusing a stored one.

One rule for every command: two runs are the same when their :func:`physics_key` is
equal (the resolved config without names and output path). A stored file is reused only
when it is complete and holds exactly this spec's resolved config (:func:`is_current`);
a run whose same-physics twin is stored is written as a copy of it (:func:`copy_run`),
recorded as such in ``computed_as``. A :class:`RunStore` keeps complete runs by a hash of
their physics, so that audits, ``reproduce`` and sweeps reuse each other's runs.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from tsnr_cli.config.loading import RunSpec, dump_config
from tsnr_cli.config.schema import DESIGN_FIELDS


def physics_key(spec: RunSpec) -> str:
    """What decides every number a run stores: its resolved config without the name,
    description and output path, the controller flags resolved from the variant preset (so
    that ``embedding: true`` on ``dlmpc`` equals the preset, and a variant's design fields
    count as resolved). Runs with equal keys compute the same data."""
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
    from tsnr_cli.io.results import read_attrs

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

    from tsnr_cli.experiments.run import spec_attrs
    from tsnr_cli.io.results import ResultLock

    tmp = path.with_name(path.name + ".part")
    with ResultLock(path):  # the one-writer rule holds for copies too
        shutil.copyfile(source, tmp)
        with h5py.File(tmp, "r+") as f:
            for key, value in spec_attrs(spec).items():
                f.attrs[key] = value
            f.attrs["computed_as"] = str(f.attrs.get("computed_as", Path(source).resolve()))
        tmp.replace(path)


def computed_file(attrs: dict, path: str | Path) -> Path:
    """The file that was computed for the data of the run at ``path``: its ``computed_as``
    when it is a copy (an absolute path; older files hold a bare name, of a file beside it),
    else the file itself. Equal for a run and all its copies."""
    own = Path(path).resolve()
    name = attrs.get("computed_as")
    if not name:
        return own
    return own.parent / Path(str(name))  # an absolute path stays itself


#: where runs are shared between commands unless TSNR_STORE names another directory
DEFAULT_STORE = Path("results") / "store"


class RunStore:
    """A directory of complete runs, each named by a hash of its :func:`physics_key`
    (``<sha256[:20]>.h5``): what any command computed, another command with the same
    physics copies instead of running again. Entries are only ever added whole (a copy
    into ``.part``, then a rename), so an entry that exists is a complete run."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @classmethod
    def default(cls) -> RunStore:
        return cls(os.environ.get("TSNR_STORE") or DEFAULT_STORE)

    def path(self, spec: RunSpec) -> Path:
        return self.root / f"{hashlib.sha256(physics_key(spec).encode()).hexdigest()[:20]}.h5"

    def find(self, spec: RunSpec) -> Path | None:
        """The stored run of ``spec``'s physics: complete and of the same physics key, or None."""
        from tsnr_cli.errors import ResultFileError
        from tsnr_cli.io.results import read_attrs

        path = self.path(spec)
        if not path.exists():
            return None
        try:
            attrs = read_attrs(path)
        except ResultFileError:
            return None
        return path if attrs.get("complete") and attrs.get("physics_key") == physics_key(spec) else None

    def put(self, spec: RunSpec, computed: Path) -> None:
        """Add the complete run ``computed`` of ``spec`` (kept when its physics is stored already);
        the entry records the file that was computed in ``computed_as``."""
        import shutil

        import h5py

        target = self.path(spec)
        if self.find(spec) is not None:
            return
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f"{target.name}.{os.getpid()}.part")
        shutil.copyfile(computed, tmp)
        with h5py.File(tmp, "r+") as f:
            f.attrs["physics_key"] = physics_key(spec)
            f.attrs["computed_as"] = str(f.attrs.get("computed_as", Path(computed).resolve()))
        tmp.replace(target)
