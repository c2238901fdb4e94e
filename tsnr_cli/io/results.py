"""HDF5 result files: crash-consistent writing, one writer per file, and reading back.

The layout is declared in :mod:`tsnr_cli.io.schema`. Why the writer survives SIGKILL:
HDF5 keeps its structure (object headers, B-trees, heaps, the superblock's end of file) in
metadata that it rewrites as datasets grow, and a process killed while that metadata is
half written leaves a file that no longer opens ("bad object header version number": what
growing chunked datasets did). Since the number of steps K is known, every run-axis dataset
is created at full length, contiguous and allocated (its fill value written: NaN in the
floating-point ones, zeros in the others) when the file is created; after that first layout only raw data changes, at offsets fixed at creation, and a
kill at any moment leaves the structure intact. ``steps_done`` is a scalar dataset, so
counting a step is a raw write too; it is written after the steps it counts are flushed and
fsync'ed, so it never counts a step that is not on disk. SWMR was not chosen: h5py issue
1807 reports SWMR files that open after a crash only once their consistency flag is cleared.
Writing the fill values at creation also claims the disk space up front, so a full disk is found
before the loop. A process lays out each layout once, in memory, and writes that image for
every run with it (the runs of a sweep share one): the same file, written in about 2 ms
where creating its datasets one by one takes 25-35 ms.
"""

from __future__ import annotations

import collections
import difflib
import functools
import json
import math
import os
import re
import shutil
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tsnr_cli.errors import ConfigError, ResultFileError, ResultWriteError
from tsnr_cli.io.schema import (
    AXIS_LABELS, AXIS_SCALES, AXIS_START, BY_PATH, COORDINATES, FORMAT_NAME, SCHEMA_VERSION, STEPS_DONE, axis_kind,
    dimension_names, run_length,
)

if TYPE_CHECKING:
    from tsnr_cli.config.schema import ExperimentConfig


def write_error(path, exc: Exception, what: str = "cannot write the result file", kept: int | None = None
                ) -> ResultWriteError:
    """One line naming the file and the cause of a write failure (and what stays readable)."""
    cause = getattr(exc, "strerror", None) or str(exc)
    errno_text = re.search(r"error message = '([^']+)'", cause)  # HDF5's long form: keep the OS's words
    cause = errno_text.group(1) if errno_text else cause
    tail = "" if kept is None else f"; the {kept} steps stored before it stay readable, marked incomplete"
    return ResultWriteError(f"{path}: {what} ({cause}){tail}")


def _set_attr(obj, key: str, value) -> None:
    """``obj.attrs[key] = value``, stored as h5py stores it (a str as variable-length UTF-8,
    a bool as h5py's enum, a number as its numpy type); a scalar through h5py's low-level
    API, a quarter of h5py's cost (100 us each, some 130 per file)."""
    import h5py
    from h5py import h5a, h5s

    if isinstance(value, str):
        data = np.array(value, dtype=h5py.string_dtype())
    else:
        data = np.asarray(value)
        if data.ndim or data.dtype.kind not in "biuf":
            obj.attrs[key] = value  # arrays and the rest: h5py's general path
            return
    name = key.encode()
    file_type, memory_type = _attr_types(data.dtype)
    attr = None
    if h5a.exists(obj.id, name):
        attr = h5a.open(obj.id, name)
        # the same type and shape (status, complete at the end): a new value in place, a
        # tenth of the cost of deleting it from the object header and creating it again
        if attr.get_type() != file_type or attr.get_space().get_simple_extent_type() != h5s.SCALAR:
            attr.close()
            h5a.delete(obj.id, name)
            attr = None
    if attr is None:
        attr = h5a.create(obj.id, name, file_type, h5s.create(h5s.SCALAR))
    try:
        attr.write(data, mtype=memory_type)
    finally:
        attr.close()


@functools.cache
def _attr_types(dtype: np.dtype):
    """The file and memory types h5py makes for an attribute of ``dtype`` (the object dtype
    comes here only as h5py's variable-length string)."""
    from h5py import h5t

    return h5t.py_create(dtype, logical=True), h5t.py_create(dtype)


def _describe(ds, key: str) -> None:
    """Units, meaning and axis labels of a dataset from the schema, so that generic HDF5 and
    netCDF tools show them (h5py's dimension-label API)."""
    spec = BY_PATH.get(key)
    if spec is None:
        return
    if spec.unit:
        _set_attr(ds, "units", spec.unit)
    _set_attr(ds, "long_name", spec.meaning)
    names = dimension_names(spec)
    if len(names) == ds.ndim:
        for axis, name in enumerate(names):
            ds.dims[axis].label = name


def _attach_scales(f, paths) -> None:
    """An HDF5 dimension scale on every axis of every dataset of ``paths``
    (:data:`~tsnr_cli.io.schema.AXIS_SCALES`): ``time`` and ``net/node_time`` for the time
    axes, so that netCDF readers show the samples' times, and for every other axis a root
    dataset of its name holding its indices."""
    axes = {}  # axis name -> length (one per file: the schema's symbols fix it)
    for path in paths:
        for name, n in zip(dimension_names(BY_PATH[path]), f[path].shape):
            axes.setdefault(name, n)
    scales = {}
    for name, n in axes.items():
        if AXIS_SCALES.get(name) in paths:
            scale = f[AXIS_SCALES[name]]
        else:
            start = AXIS_START.get(name, 0)
            scale = f.create_dataset(name, data=np.arange(start, start + n, dtype=np.int64))
            scale.attrs["long_name"] = f"{name} index" + (f" (from {start})" if start else "")
        scale.make_scale(name)
        scales[name] = scale
    for path in paths:
        ds = f[path]
        for dim, name in zip(ds.dims, dimension_names(BY_PATH[path])):
            if scales[name] != ds:
                dim.attach_scale(scales[name])


def _fixed_width(arr: np.ndarray, width: int) -> np.ndarray:
    """UTF-8 bytes of each string, cut to ``width`` bytes (ending in ...) when longer."""
    def cut(text: str) -> bytes:
        raw = str(text).encode()
        return raw if len(raw) <= width else raw[: width - 3].decode(errors="ignore").encode() + b"..."

    # each distinct text once: a run's statuses are a handful, repeated for every agent and step
    texts, where = np.unique(arr.astype(str), return_inverse=True)
    return np.array([cut(t) for t in texts], dtype=f"S{width}")[where].reshape(arr.shape)


class ResultLock:
    """One writer per result file: an exclusive ``flock`` on ``NAME.lock`` beside it.

    The kernel drops the lock when its holder exits, however it exits (SIGKILL included),
    so a lock left by a killed process never blocks a later run. The lock file holds the
    holder's pid and host for the refusal message.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.lock_path = self.path.with_name(self.path.name + ".lock")
        self._fd = None

    def __enter__(self) -> "ResultLock":
        import fcntl

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            while True:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
                    os.close(fd)
                    raise ResultWriteError(f"{self.path}: another tsnr is writing this file ({holder}); "
                                           "wait for it to finish or --out another file") from None
                # the previous holder may have removed the file between our open and flock
                try:
                    if os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino:
                        break
                except FileNotFoundError:
                    pass
                os.close(fd)
            os.ftruncate(fd, 0)
            os.write(fd, f"pid {os.getpid()} on host {socket.gethostname()}\n".encode())
        except OSError as exc:
            raise write_error(self.path, exc, "cannot create the lock file beside the result") from None
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.lock_path)  # while still holding it: see the inode check above
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None


def has_live_writer(path: str | Path) -> bool:
    """True while a process holds the :class:`ResultLock` of ``path``."""
    import fcntl

    try:
        fd = os.open(ResultLock(path).lock_path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


#: up to this size a file is laid out once per process, in memory, and its image written per
#: run (the last 4 images are kept: 64 MB at most); a larger one is laid out in place, its run
#: long enough that the 20-40 ms do not matter
IMAGE_MAX_BYTES = 16 << 20


def _lay_out(f, layout: dict, static: dict) -> None:
    """Create every dataset of a run in ``f``, with its description and dimension scales.

    ``layout``: the run-axis datasets, contiguous and allocated in full, their fill value
    written (see the module docstring): NaN in the floating-point ones, so that a generic
    reader (h5py, netCDF, xarray) of an incomplete run sees NaN past its last step rather than
    zeros that look like data (a complete run writes every entry: its values are the same);
    zeros in the others (integers, booleans, text), which have no NaN: ``steps_done`` says how
    many of their entries are data; ``static``: ``{path: (shape, dtype)}`` of the datasets
    written once, zeros until the run's values replace them."""
    import h5py

    # the root attributes a reader relies on (schema.ATTRIBUTES): the file says it is a run
    # being written from the start, whatever comes later
    for key, value in {"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "complete": False,
                       "status": "running", "steps_done": 0}.items():
        _set_attr(f, key, value)
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)  # the structure is final at creation
    nan_dcpl = dcpl.copy()  # h5py changes the list it is given: one per fill value
    nan_dcpl.set_fill_value(np.array(np.nan))
    for key, (shape, dtype) in {**layout, STEPS_DONE: ((), "int64")}.items():
        plist = nan_dcpl if np.dtype(dtype).kind == "f" else dcpl
        _describe(f.create_dataset(key, shape=shape, dtype=dtype, dcpl=plist, fill_time="alloc"), key)
    f[STEPS_DONE][()] = -1  # until sample 0 is on disk
    for key, (shape, dtype) in static.items():
        _describe(f.create_dataset(key, data=np.zeros(shape, dtype)), key)
    _attach_scales(f, [*layout, *static])


@functools.lru_cache(maxsize=4)
def _image(layout: tuple, static: tuple) -> bytes:
    """The bytes of a file laid out by :func:`_lay_out` (arguments as item tuples): a sweep's
    runs share a layout, and copying it costs about 2 ms where creating some fifty datasets
    with h5py costs 20-40 ms."""
    import h5py

    with h5py.File(f"tsnr-layout-{id(layout)}", "w", driver="core", backing_store=False) as f:
        _lay_out(f, dict(layout), dict(static))
        f.flush()
        return f.id.get_file_image()


def _open_dataset(f, key: str):
    """Dataset ``key`` of ``f`` through h5py's low-level API (its Dataset objects cost 0.1 ms
    each to make)."""
    from h5py import h5d

    return h5d.open(f.id, key.encode())


def _fill(f, attrs: dict, static: dict, arrays: dict) -> None:
    """A run's attributes and static values (``arrays``: the non-text ones as arrays) into the
    file :func:`_lay_out` made."""
    for key, value in attrs.items():
        _set_attr(f, key, value)
    for key, value in static.items():
        if isinstance(value, str):
            _set_attr(f, key, value)
        elif arrays[key].size:
            _write_all(_open_dataset(f, key), arrays[key])


def _write_rows(dsid, start: int, arr: np.ndarray) -> None:
    """``arr`` into entries ``start ..`` of a dataset (h5py's low-level API: a slice
    assignment costs several times more in selection objects)."""
    from h5py import h5s

    fspace = dsid.get_space()
    fspace.select_hyperslab((start,) + (0,) * (arr.ndim - 1), arr.shape)
    dsid.write(h5s.create_simple(arr.shape), fspace, arr, mtype=_memory_type(arr.dtype))


def _write_all(dsid, arr: np.ndarray) -> None:
    """``arr`` as the whole of a dataset."""
    from h5py import h5s

    dsid.write(h5s.ALL, h5s.ALL, arr, mtype=_memory_type(arr.dtype))


@functools.cache
def _memory_type(dtype: np.dtype):
    """HDF5's type of a numpy dtype, the one h5py would make anew (7-10 us) at every write;
    HDF5 converts from it to the dataset's type as before."""
    from h5py import h5t

    return h5t.py_create(dtype)


class RunWriter:
    """Write a run into a file laid out in full at creation (see the module docstring).

    ``layout``: ``{path: (full shape, dtype)}`` of the run-axis datasets
    (:func:`tsnr_cli.io.schema.run_layout`); ``static``: datasets written once.
    Records are buffered and written every ``flush_interval_s`` of wall time (checked at
    each append) and at :meth:`close`.
    """

    def __init__(self, path: str | Path, attrs: dict, layout: dict, static: dict, flush_interval_s: float = 0.5):
        import h5py

        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self._buffers: dict[str, list] = collections.defaultdict(list)  # no list made per value
        self._written: dict[str, int] = {}
        self._steps_buffered = 0
        self.steps_done = -1  # until sample 0 is on disk
        self.file = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            arrays = {key: np.asarray(v, order="C") for key, v in static.items() if not isinstance(v, str)}
            need = self._check_space(layout, arrays, attrs)
            shapes = {key: (arr.shape, arr.dtype.str) for key, arr in arrays.items()}
            if need <= IMAGE_MAX_BYTES:
                # a reader that opens it before _fill finds what it would find a moment later:
                # a run that is running and has no sample yet (the layout holds the attributes
                # readers rely on); filling the image in memory instead costs 6 ms in copies
                # written beside and renamed into place: a kill in between leaves no file,
                # never an empty one (it left 0 bytes when killed within some 50 ms)
                part = self.path.with_name(f".{self.path.name}.part")
                try:
                    with open(part, "wb") as fh:
                        fh.write(_image(tuple(layout.items()), tuple(shapes.items())))
                    os.replace(part, self.path)
                except BaseException:
                    part.unlink(missing_ok=True)
                    raise
                self.file = h5py.File(self.path, "r+")
            else:
                self.file = h5py.File(self.path, "w")
                _lay_out(self.file, layout, shapes)
            self._ino = os.fstat(self._fd()).st_ino
            _fill(self.file, attrs, static, arrays)
            # what flush needs of each dataset, from the layout rather than asked of h5py each time
            self._datasets = {key: (_open_dataset(self.file, key), shape, np.dtype(dtype))
                              for key, (shape, dtype) in layout.items()}
            self._steps_ds = _open_dataset(self.file, STEPS_DONE)
            self._sync()
        except (OSError, RuntimeError) as exc:
            self._close_quietly()
            raise write_error(self.path, exc, "cannot create the result file") from None
        self._last_flush = -float("inf")  # the first record (sample 0) is flushed at once

    def _fd(self) -> int:
        return self.file.id.get_vfd_handle()

    def _check_space(self, layout, arrays, attrs) -> int:
        """The bytes the run's file needs (``arrays``: the static datasets); refuse a file
        system without them."""
        need = 1 << 20  # HDF5 metadata, attributes, headroom
        for shape, dtype in layout.values():
            need += int(math.prod(shape)) * np.dtype(dtype).itemsize
        need += sum(arr.nbytes for arr in arrays.values())
        need += sum(len(str(v)) for v in attrs.values())
        free = shutil.disk_usage(self.path.parent).free
        if free < need:
            raise ResultWriteError(f"{self.path}: not enough space on the file system: the run needs about "
                                   f"{need / 1e6:.1f} MB, {free / 1e6:.1f} MB are free")
        return need

    def append(self, record: dict, step: bool = True) -> None:
        """Buffer one record; ``step`` counts it as a completed control step."""
        buffers = self._buffers
        for key, value in record.items():
            buffers[key].append(value)
        self._steps_buffered += int(step)
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered records, fsync, then count them in ``steps_done``."""
        try:
            self._check_not_removed()
            for key, values in self._buffers.items():
                if not values:
                    continue
                if key not in self._datasets:
                    raise KeyError(f"dataset {key!r} is not declared in tsnr_cli.io.schema (or not for this run)")
                dsid, shape, dtype = self._datasets[key]
                arr = np.asarray(values)
                if dtype.kind == "S":
                    arr = _fixed_width(arr, dtype.itemsize)
                n = self._written.get(key, 0)
                if arr.shape[1:] != shape[1:] or n + arr.shape[0] > shape[0]:
                    raise ValueError(f"dataset {key!r}: entries of shape {arr.shape[1:]} at {n}..{n + arr.shape[0]} "
                                     f"do not fit its declared shape {shape}")
                _write_rows(dsid, n, arr)
                self._written[key] = n + arr.shape[0]
                values.clear()
            if self._steps_buffered or (self.steps_done < 0 and self._written):
                self._sync()
                self.steps_done = max(self.steps_done, 0) + self._steps_buffered
                self._steps_buffered = 0
                _write_all(self._steps_ds, np.array(self.steps_done, dtype=np.int64))
            self.file.flush()
        except (OSError, RuntimeError) as exc:  # h5py raises RuntimeError when a flush fails
            raise write_error(self.path, exc, kept=max(self.steps_done, 0)) from None
        self._last_flush = time.monotonic()

    def _sync(self) -> None:
        self.file.flush()
        os.fsync(self._fd())

    def _check_not_removed(self) -> None:
        try:
            same = os.stat(self.path).st_ino == self._ino
        except FileNotFoundError:
            same = False
        if not same:
            raise ResultWriteError(f"{self.path}: the result file was removed while the run was writing it "
                                   "(or its directory was); nothing of this run is kept")

    def close(self, **attrs) -> None:
        """Flush, then mark the file (``complete``, ``status`` ...) once its data are on disk."""
        if self.file is None or not self.file.id.valid:
            return
        try:
            self.flush()
            # the last steps_done on disk before complete says so: in one fsync with it, a
            # power cut could keep complete and lose the count
            self._sync()
            for key, value in {**attrs, "steps_done": max(self.steps_done, 0)}.items():
                _set_attr(self.file, key, value)
            self._sync()
            self.file.close()
        except (OSError, RuntimeError) as exc:
            self._close_quietly()
            raise write_error(self.path, exc, kept=max(self.steps_done, 0)) from None
        except BaseException:
            self._close_quietly()
            raise

    def abandon(self, **attrs) -> None:
        """Close after a write failure: mark what can be marked, keep what was flushed."""
        if self.file is None or not self.file.id.valid:
            return
        try:
            for key, value in attrs.items():
                _set_attr(self.file, key, value)
        except (OSError, RuntimeError):
            pass
        self._close_quietly()

    def _close_quietly(self) -> None:
        if self.file is not None:
            try:
                self.file.close()
            except (OSError, RuntimeError):
                pass


# --------------------------------------------------------------------------- reading


#: the datasets every result holds (a file without one is damaged or no tsnr result), and
#: those whose shapes :class:`Result` checks against the schema on creation
REQUIRED = ("time", "state", "reference", "input", "distance")
SHAPE_CHECKED = ("state", "reference", "input")


@dataclass
class Result:
    """A stored run in memory. Shapes are checked on creation."""

    path: Path
    attrs: dict
    data: dict[str, np.ndarray] = field(repr=False)

    def __post_init__(self):
        for key in REQUIRED:
            if key not in self.data:
                raise ResultFileError(f"{self.path}: dataset {key!r} is missing; the file is damaged or not a tsnr result")
        k1 = self.data["time"].shape[0]
        state = self.data["state"]
        sizes = {"M": state.shape[1] if state.ndim == 1 + len(BY_PATH["state"].shape) else -1}
        for key in SHAPE_CHECKED:
            spec, shape = BY_PATH[key], self.data[key].shape
            expect = (run_length(spec.kind, k1 - 1), *(sizes.get(s, s) for s in spec.shape))
            # a schema-1 file may hold as many steps as samples (its last sample not written)
            lengths = (expect[0], k1) if spec.kind == "step" else (expect[0],)
            if len(shape) != len(expect) or shape[0] not in lengths or shape[1:] != expect[1:]:
                raise ResultFileError(f"{self.path}: dataset {key!r} has shape {shape}, expected {expect}")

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

    def to_xarray(self, separator: str = "/"):
        """The run as an ``xarray.Dataset`` with named dimensions (time, step, agent,
        component, ...: :func:`tsnr_cli.io.schema.dimension_names`), units and meanings
        as variable attributes, the provenance as dataset attributes. A variable is named as
        its dataset (``solver/path``), ``separator`` between the group and the name: netCDF
        writers refuse a ``/`` in a name (it separates groups), so ``to_xarray("_")``
        (``solver_path``) is the Dataset ``to_netcdf`` saves. Every dimension has a
        coordinate: ``time`` and ``node_time`` the samples' times, ``step`` each step's start
        time, ``component`` and ``axis`` their names (x y z xd yd zd, x y z:
        :data:`~tsnr_cli.io.schema.AXIS_LABELS`), the others their indices as the file's
        scales hold them (agents and horizon from 1). True/false attributes (``complete``,
        ``embedding``) are int8 1/0, so that ``to_netcdf`` with either engine saves the
        Dataset (netCDF has no boolean type). Needs the optional ``xarray`` extra (``pip
        install '.[xarray]'``)."""
        try:
            import xarray as xr
        except ImportError:
            raise ResultFileError("to_xarray() needs xarray: pip install '.[xarray]' in tsnr's repository (or pip install xarray)") from None
        t = np.asarray(self.data["time"], dtype=float)
        coords = {"time": ("time", t, {"units": "s"}), "step": ("step", t[: self.n_steps], {"units": "s",
                  "long_name": "start time of the control step"}), "agent": ("agent", np.arange(1, self.n_agents + 1))}
        if "net/node_time" in self.data:
            coords["node_time"] = ("node_time", np.asarray(self.data["net/node_time"]), {"units": "s"})
        keys = [k for k in self.data if k in BY_PATH and k not in ("time", "net/node_time")]
        names = [k.replace("/", separator) for k in keys] if isinstance(separator, str) else None
        if names is None or len(set(names) | set(coords)) != len(names) + len(coords):
            why = "not a string" if names is None else "two variables would share a name"
            raise ConfigError(f"to_xarray(separator={separator!r}): {why}; valid example: to_xarray('_')",
                              field="separator")
        variables = {}
        for key, name in zip(keys, names):
            spec, arr = BY_PATH[key], np.asarray(self.data[key])
            if arr.dtype == object:
                arr = arr.astype(str)
            variables[name] = (dimension_names(spec), arr, {"units": spec.unit, "long_name": spec.meaning})
        for dims, arr, _ in list(variables.values()):
            for name, n in zip(dims, arr.shape):
                if name not in coords:
                    coords[name] = _axis_coordinate(name, n)
        attrs = {k: np.int8(v) if isinstance(v, (bool, np.bool_)) else v for k, v in self.attrs.items()
                 if isinstance(v, (str, int, float, bool, np.number, np.bool_))}
        return xr.Dataset(variables, coords=coords, attrs=attrs)

    def get(self, key: str, default=None):
        return self.data.get(key, default)

    def keys(self):
        """The names of the run's datasets (``res[name]`` reads one), as the file holds them."""
        return self.data.keys()

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.data[key]
        except (KeyError, TypeError):
            raise KeyError(self._no_dataset(key)) from None

    def _no_dataset(self, key) -> str:
        """``key`` is no dataset of this run: the name meant, or the names there are."""
        names = list(self.data)
        text = str(key)
        guess = [n for n in names if n.lower() == text.lower()] or difflib.get_close_matches(text, names, n=1)
        hint = f"did you mean {guess[0]!r}?" if guess else f"its datasets: {', '.join(names)}"
        return f"{key!r}: no dataset of that name in {self.path}; {hint}"

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def __iter__(self):
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def __repr__(self) -> str:
        status = "complete" if self.complete else f"incomplete ({self.attrs.get('status', 'unknown status')})"
        name = self.attrs.get("name")
        return (f"<Result {str(self.path)!r}{f' {name!r}' if name else ''}: {status}, {self.n_steps} steps, "
                f"{self.n_agents} agents>")


def _axis_coordinate(name: str, n: int) -> tuple:
    """The xarray coordinate of axis ``name`` of length ``n``: its entries' names where the
    schema gives them, else the indices the file's dimension scale of that axis holds."""
    kind = axis_kind(name)
    labels, meaning = AXIS_LABELS.get(kind, ((), ""))
    if len(labels) == n:
        return (name, np.array(labels), {"long_name": meaning})
    start = AXIS_START.get(name, AXIS_START.get(kind, 0))
    return (name, np.arange(start, start + n, dtype=np.int64), {"long_name": f"{name} index" + (f" (from {start})" if start else "")})


def _open_to_read(path):
    """The file opened read-only without HDF5's file lock (a run being written holds it); in
    a process that already has the file open with the lock (xarray with h5netcdf, h5py's
    default), HDF5 refuses other lock flags, so it is opened as that one was."""
    import h5py

    try:
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        if "locking flag values don't match" not in str(exc):
            raise
        return h5py.File(path, "r")


def read_attrs(path: str | Path) -> dict:
    """Only the root attributes of a result file (cheap: for resuming and indexing)."""
    try:
        with _open_to_read(path) as f:
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
    except (OSError, KeyError, ValueError) as exc:
        raise ResultFileError(f"{path}: cannot read the result file ({exc})") from None
    if attrs.get("format") != FORMAT_NAME:
        raise ResultFileError(f"{path}: not a tsnr result file (no format={FORMAT_NAME!r} attribute)")
    return attrs


def load_result(path: str | Path, keys=None) -> Result:
    """Read a result file, truncating every run-axis dataset (per sample, per step, per node
    record: their kinds in :mod:`tsnr_cli.io.schema`) to the steps actually done.

    ``keys``: read only these datasets (those the file lacks are left out), e.g.
    :data:`tsnr_cli.analysis.metrics.SUMMARY_KEYS`; by default every dataset. Reading a dataset costs
    a fraction of a millisecond, and a net run stores some fifty.
    """
    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path}: no such result file (run `tsnr run CONFIG` first)")
    import h5py

    try:
        if path.is_dir() or path.suffix.lower() in (".yaml", ".yml"):  # a config or a folder, empty or not
            raise ResultFileError(_not_hdf5(path))
        if path.stat().st_size == 0:  # a run's file the instant before its writer lays it out, or a failed copy
            raise ResultFileError(f"{path}: an empty file, nothing to read yet (a run just starting writes its "
                                  "layout within milliseconds; otherwise the file was cut off, e.g. a failed copy)")
        if not h5py.is_hdf5(path):
            raise ResultFileError(_not_hdf5(path))
        with _open_to_read(path) as f:
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT_NAME:
                raise ResultFileError(f"{path}: not a tsnr result file (no format={FORMAT_NAME!r} attribute)")
            version = int(attrs.get("schema_version", -1))
            if version > SCHEMA_VERSION:
                raise ResultFileError(f"{path}: schema version {version} is newer than this tsnr reads ({SCHEMA_VERSION}); upgrade tsnr")
            data: dict[str, np.ndarray] = {}

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and name not in COORDINATES:
                    arr = obj[()]
                    if obj.dtype.kind in "OS":  # text: vlen (schema 1) or fixed-width UTF-8
                        flat = [v.decode() if isinstance(v, bytes) else v for v in np.ravel(arr)]
                        arr = np.array(flat, dtype=object).reshape(np.shape(arr))
                    data[name] = arr

            if keys is None:
                f.visititems(visit)
            else:
                for key in (*keys, STEPS_DONE):
                    if key in f:
                        visit(key, f[key])
    except ResultFileError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise ResultFileError(f"{path}: cannot read the result file ({exc}); it may be damaged or still being written") from None
    if version >= 2 and STEPS_DONE not in data:
        raise ResultFileError(f"{path}: dataset {STEPS_DONE!r} is missing; the file is damaged or not a tsnr result")
    if attrs.get("status") == "running" and not has_live_writer(path):
        attrs["status"] = KILLED  # the writer died without closing the file (SIGKILL, power loss)
    steps = _steps_kept(data, attrs, version)
    if steps < 0:
        raise ResultFileError(f"{path}: the run was stopped before its first sample was stored "
                              f"(status {attrs.get('status')!r}); there is nothing to read")
    record_every = None
    for key in list(data):
        spec = BY_PATH.get(key)  # every name a file of either version holds is declared there
        if spec is None or spec.kind == "static":
            continue
        if spec.kind == "node_sample" and record_every is None:
            record_every = _record_every(attrs)
        data[key] = data[key][: run_length(spec.kind, steps, record_every or 1)]
    data.pop(STEPS_DONE, None)
    attrs["steps_done"] = steps
    return Result(path, attrs, data)


def _not_hdf5(path: Path) -> str:
    """The one-line refusal of a file with no HDF5 signature: most often a config given where
    a result belongs (``tsnr show configs/f3.yaml``), which then gets the command it meant."""
    if path.is_dir():
        return f"{path}: a directory, not a result file; give one of its .h5 files (`tsnr report DIR` reads a sweep's)"
    if path.suffix.lower() in (".yaml", ".yml"):
        return (f"{path}: a config, not a result file; `tsnr run {path}` writes its result "
                f"(results/NAME.h5, e.g. results/f3.h5), which this command reads")
    return f"{path}: not an HDF5 file, so no tsnr result (`tsnr run CONFIG` writes them, e.g. results/f3.h5)"


#: the status a reader reports for a file whose writer died while running
KILLED = "killed while running"


def _steps_kept(data: dict, attrs: dict, version: int) -> int:
    """Finished steps: the ``steps_done`` dataset (schema 2, kept current while running), else
    the attribute; version 1 files may hold one more sample than steps."""
    if version >= 2:
        return int(data[STEPS_DONE])
    return min(data["input"].shape[0], int(attrs.get("steps_done", 0))) if "input" in data else 0


def _record_every(attrs: dict) -> int:
    """Control steps per net node record: the root attribute, which schema-1 files lack (their
    stored config says it), else the config's default of 1."""
    if "record_every" in attrs:
        return int(attrs["record_every"])
    import yaml

    try:
        raw = yaml.load(attrs.get("config_resolved") or "{}", Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        return int(raw["net"]["record_every"])
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return 1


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
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for pkg in ("tsnr", "numpy", "scipy", "casadi", "clarabel", "daqp", "numba", "h5py", "pydantic"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    from tsnr_cli.about import git_commit

    # the same lookup as `tsnr --version`: a non-editable install records its build commit
    found = git_commit()
    commit = "" if found is None else found[0] + ("-dirty" if found[1] else "")
    return {"versions": json.dumps(versions), "git_commit": commit, "host": platform.node()}
