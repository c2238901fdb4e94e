"""HDF5 result files: incremental writing that survives interruption, and reading back.

Layout (schema version 1): per-sample datasets of length K+1 (``time``, ``state``,
``reference``, ``distance``, ``observer/*``), per-step datasets of length K (``input``,
``input_aux``, ``disturbance``, ``lyapunov``, ``solver/*``, ``prediction``, ``net/*``), and
root attributes with the provenance. A run that stops early leaves ``complete = False``
and every step written so far; ``steps_done`` says how many.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tsnr_cli.errors import ResultFileError

if TYPE_CHECKING:
    from tsnr_cli.config.schema import ExperimentConfig

SCHEMA_VERSION = 1
FORMAT_NAME = "tsnr-result"

UNITS = {
    "time": "s",
    "state": "m, m/s (x y z xd yd zd, Hill frame)",
    "reference": "m, m/s",
    "input": "m/s^2",
    "input_aux": "m/s^2",
    "disturbance": "m/s^2 (mean over the step of what the plant applied)",
    "distance": "m",
    "lyapunov": "1 (V = 1/2 chi'Q_chi chi + 1/2 e'Q_e e)",
    "observer/x_o": "m, m/s",
    "observer/x_e": "m, m/s",
    "observer/psi": "1",
    "observer/zeta": "m, m/s (-zeta estimates B f)",
    "prediction": "m, m/s (x~(1..N|k))",
    "solver/solve_time_s": "s",
    "solver/wall_time_s": "s",
    "solver/f_l": "1 (contraction value)",
}


class RunWriter:
    """Append per-step records to an HDF5 file, flushing every ``flush_every`` appends or
    ``flush_interval_s`` of wall time, whichever comes first (so a killed process loses at
    most that much work; an interrupt or error closes the file with everything).

    Each key is a dataset path; its first value fixes the per-entry shape and the
    dataset grows along axis 0. Strings are stored as UTF-8 variable-length strings.
    """

    def __init__(self, path: str | Path, attrs: dict, flush_every: int = 1000, flush_interval_s: float = 2.0):
        import h5py

        self._h5py = h5py
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = h5py.File(self.path, "w")
        self.file.attrs["format"] = FORMAT_NAME
        self.file.attrs["schema_version"] = SCHEMA_VERSION
        self.file.attrs["complete"] = False
        self.file.attrs["steps_done"] = 0
        for key, value in attrs.items():
            self.file.attrs[key] = value
        self.flush_every = flush_every
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._datasets: dict = {}
        self._buffers: dict[str, list] = {}
        self._pending = 0
        self.steps_done = 0
        self._steps_buffered = 0

    def write_static(self, data: dict) -> None:
        for key, value in data.items():
            if isinstance(value, str):
                self.file.attrs[key] = value
            else:
                self.file.create_dataset(key, data=np.asarray(value))

    def append(self, record: dict, step: bool = True) -> None:
        """Buffer one record; ``step`` counts it as a completed control step."""
        for key, value in record.items():
            self._buffers.setdefault(key, []).append(value)
        self._pending += 1
        self._steps_buffered += int(step)
        if self._pending >= self.flush_every or time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        h5py = self._h5py
        for key, values in self._buffers.items():
            if not values:
                continue
            arr = np.asarray(values)
            dtype = arr.dtype
            if arr.dtype.kind in "UO":
                arr, dtype = arr.astype(object), h5py.string_dtype()
            ds = self._datasets.get(key)
            if ds is None:
                ds = self._datasets[key] = self.file.create_dataset(
                    key, shape=(0,) + arr.shape[1:], maxshape=(None,) + arr.shape[1:], dtype=dtype,
                    # chunks of at most 64 KiB: short runs stay small on disk
                    chunks=(max(1, min(256, 2**16 // max(1, arr[0:1].nbytes))),) + arr.shape[1:],
                )
                if key in UNITS:
                    ds.attrs["units"] = UNITS[key]
            n = ds.shape[0]
            ds.resize(n + arr.shape[0], axis=0)
            ds[n:] = arr
            values.clear()
        self._pending = 0
        self.steps_done += self._steps_buffered
        self._steps_buffered = 0
        self.file.attrs["steps_done"] = self.steps_done
        self.file.flush()
        self._last_flush = time.monotonic()

    def set_attrs(self, **attrs) -> None:
        for key, value in attrs.items():
            self.file.attrs[key] = value

    def close(self, **attrs) -> None:
        if not self.file.id.valid:
            return
        self.flush()
        self.set_attrs(**attrs)
        self.file.close()


# --------------------------------------------------------------------------- reading


@dataclass
class Result:
    """A stored run in memory. Shapes are checked on creation."""

    path: Path
    attrs: dict
    data: dict[str, np.ndarray] = field(repr=False)

    def __post_init__(self):
        for key in ("time", "state", "reference", "input", "distance"):
            if key not in self.data:
                raise ResultFileError(f"{self.path}: dataset {key!r} is missing; the file is damaged or not a tsnr result")
        k1 = self.data["time"].shape[0]
        m = self.data["state"].shape[1] if self.data["state"].ndim == 3 else -1
        expect = {"state": (k1, m, 6), "reference": (k1, m, 6)}
        for key, shape in expect.items():
            if self.data[key].shape != shape:
                raise ResultFileError(f"{self.path}: dataset {key!r} has shape {self.data[key].shape}, expected {shape}")
        k = self.data["input"].shape[0]
        if k not in (k1 - 1, k1) or self.data["input"].shape[1:] != (m, 3):
            raise ResultFileError(f"{self.path}: dataset 'input' has shape {self.data['input'].shape}, expected ({k1 - 1}, {m}, 3)")

    # convenient views -------------------------------------------------------
    @property
    def complete(self) -> bool:
        return bool(self.attrs.get("complete", False))

    @functools.cached_property
    def config(self) -> ExperimentConfig:
        """The resolved config the run used, validated again (the one typed view of it)."""
        import yaml
        from pydantic import ValidationError

        from tsnr_cli.config.schema import ExperimentConfig

        # libyaml's parser when PyYAML was built with it: the same values in a tenth of the
        # time (5-10 ms for a resolved config)
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        raw = yaml.load(self.attrs.get("config_resolved", "{}"), Loader=loader) or {}
        try:
            return ExperimentConfig.model_validate(raw)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            raise ResultFileError(f"{self.path}: its stored config does not validate under this tsnr "
                                  f"({where}: {err['msg']}); open it with the tsnr version that wrote it") from None

    @functools.cached_property
    def config_dict(self) -> dict:
        """:attr:`config` as plain JSON-like data (for comparing runs key by key)."""
        return self.config.model_dump(mode="json")

    @functools.cached_property
    def overrides(self) -> dict:
        """The dotted keys the run was asked to set (its study's axes and ``--set``), as stored."""
        return json.loads(self.attrs.get("overrides") or "{}")

    @property
    def is_auxiliary(self) -> bool:
        """Whether the run applied the auxiliary law alone (nothing was optimised, nothing fell back)."""
        return self.config.controller.variant == "auxiliary"

    @property
    def n_steps(self) -> int:
        return int(self.data["input"].shape[0])

    @property
    def n_agents(self) -> int:
        return int(self.data["state"].shape[1])

    @property
    def pairs(self) -> list[tuple[int, int]]:
        p = self.data.get("distance_pairs")
        return [] if p is None else [tuple(int(v) for v in row) for row in np.asarray(p).reshape(-1, 2)]

    def get(self, key: str, default=None):
        return self.data.get(key, default)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def __contains__(self, key: str) -> bool:
        return key in self.data


def read_attrs(path: str | Path) -> dict:
    """Only the root attributes of a result file (cheap: for resuming and indexing)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
    except (OSError, KeyError, ValueError) as exc:
        raise ResultFileError(f"{path}: cannot read the result file ({exc})") from None
    if attrs.get("format") != FORMAT_NAME:
        raise ResultFileError(f"{path}: not a tsnr result file (no format={FORMAT_NAME!r} attribute)")
    return attrs


def load_result(path: str | Path, keys=None) -> Result:
    """Read a result file, truncating per-sample datasets to the steps actually done.

    ``keys``: read only these datasets (those the file lacks are left out), e.g.
    :data:`tsnr_cli.analysis.metrics.SUMMARY_KEYS`; by default every dataset. Reading a dataset costs
    a fraction of a millisecond, and a net run stores some fifty.
    """
    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path}: no such result file (run `tsnr run CONFIG` first)")
    import h5py

    try:
        with h5py.File(path, "r") as f:
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT_NAME:
                raise ResultFileError(f"{path}: not a tsnr result file (no format={FORMAT_NAME!r} attribute)")
            version = int(attrs.get("schema_version", -1))
            if version > SCHEMA_VERSION:
                raise ResultFileError(f"{path}: schema version {version} is newer than this tsnr reads ({SCHEMA_VERSION}); upgrade tsnr")
            data: dict[str, np.ndarray] = {}

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    arr = obj[()]
                    if obj.dtype.kind == "O":
                        flat = [v.decode() if isinstance(v, bytes) else v for v in np.ravel(arr)]
                        arr = np.array(flat, dtype=object).reshape(np.shape(arr))
                    data[name] = arr

            if keys is None:
                f.visititems(visit)
            else:
                for key in keys:
                    if key in f:
                        visit(key, f[key])
    except ResultFileError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise ResultFileError(f"{path}: cannot read the result file ({exc}); it may be damaged or still being written") from None
    # an interrupted run may hold one more sample than steps (x(k+1) written after the step)
    steps = min(data["input"].shape[0], int(attrs.get("steps_done", 0))) if "input" in data else 0
    for key in list(data):
        arr = data[key]
        if key in SAMPLE_KEYS:
            data[key] = arr[: steps + 1]
        elif arr.ndim and arr.shape[0] > steps and _is_step_key(key):
            data[key] = arr[:steps]
    return Result(path, attrs, data)


SAMPLE_KEYS = ("time", "state", "reference", "distance", "observer/x_o", "observer/x_e", "observer/psi")


def _is_step_key(key: str) -> bool:
    return key in ("input", "input_aux", "disturbance", "lyapunov", "prediction", "observer/zeta") or key.startswith("solver/")


def _attr(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def provenance() -> dict:
    """Versions of the packages a run depends on, the git commit when there is one."""
    return dict(_provenance())


@functools.cache
def _provenance() -> dict:
    # once per process: the code a process runs is the code it imported, whatever happens to
    # the installed files or the checkout later (and it cost 50 ms of every run's start)
    import platform
    import subprocess
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for pkg in ("tsnr", "numpy", "scipy", "casadi", "clarabel", "daqp", "numba", "h5py", "pydantic"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    commit = ""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            commit = out.stdout.strip()
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5)
            if dirty.stdout.strip():
                commit += "-dirty"
    except (OSError, subprocess.SubprocessError):
        pass
    return {"versions": json.dumps(versions), "git_commit": commit, "host": platform.node()}
