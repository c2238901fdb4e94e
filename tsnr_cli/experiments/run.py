"""Execute one validated run into an HDF5 file: provenance, interruption safety.

Several runs, in parallel or on Dask, go through :mod:`tsnr_cli.experiments.launcher`."""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np

from tsnr_cli.config.loading import RunSpec, dump_config
from tsnr_cli.config.schema import DESIGN_FIELDS
from tsnr_cli.errors import SimulationError, TsnrError
from tsnr_cli.io.paths import output_dir, output_file


def output_path(spec: RunSpec, out: str | Path | None = None, multi: bool = False, option: str = "--out") -> Path:
    """Where a run is written: ``--out`` (a directory when several runs), output.path, or
    results/NAME.h5; ``option``: what the messages call ``out`` (``out_path`` in Python)."""
    name = re.sub(r"[^A-Za-z0-9._+-]+", "_", spec.name)
    if out is not None:
        if multi:  # one file per run, named after it
            return output_dir(out, Path("results") / (Path(spec.config_file).stem or "study"),
                              "the runs of a config that declares several", option) / f"{name}.h5"
        return output_file(out, Path("results") / f"{name}.h5", option, suffixes=(".h5", ".hdf5"))
    if spec.config.output.path:
        p = Path(spec.config.output.path)
        return p.with_name(f"{p.stem}-{spec.label}{p.suffix}") if spec.label else p
    return Path("results") / f"{name}.h5"


def refuse_existing(path: Path, force: bool, python: bool = False) -> None:
    """The one check that a result is never overwritten without --force (``python``: in
    the words of the Python API's ``run(cfg, out_path, force=True)``)."""
    if Path(path).exists() and not force:
        if python:
            raise TsnrError(f"{path} exists; pass force=True to overwrite it (or another out_path)")
        raise TsnrError(f"{path} exists; pass --force to overwrite it (or --out another file or directory)")


#: set to stop the runs of this process from another thread (a Dask worker closing: its runs
#: execute in threads, where no signal handler of theirs can be installed): the run in
#: progress stops between steps and closes its file marked interrupted, as on a signal
STOP_RUNS = threading.Event()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def spec_attrs(spec: RunSpec) -> dict:
    """The file attributes that name a run and record the config it came from."""
    return {
        "name": spec.name,
        "label": spec.label,
        "config_file": spec.config_file,
        "config_resolved": dump_config(spec.config),
        "config_sources": json.dumps(spec.texts),
        "overrides": json.dumps(spec.overrides, default=str),
    }


def execute(spec: RunSpec, path: Path, force: bool = False, progress=None, python: bool = False) -> Path:
    """Run one experiment into ``path``; whatever happens, the file keeps every flushed step.

    The file's :class:`~tsnr_cli.io.results.ResultLock` is held from the existence check to the
    close, so a second writer aimed at it is refused at once (``python``: in the Python API's words).
    """
    from tsnr_cli.io.results import ResultLock

    path = Path(path)
    with ResultLock(path):
        refuse_existing(path, force, python)
        _execute_locked(spec, path, progress)
    return path


def result_layout(sc, static: dict) -> dict:
    """The run-axis datasets of a scenario's file (:func:`tsnr_cli.io.schema.run_layout`)."""
    from tsnr_cli.io.schema import run_layout

    cfg = sc.cfg
    dims = {"K": sc.n_steps, "M": cfg.n_agents, "N": sc.horizon, "P": len(sc.pairs),
            "NODES": np.shape(static.get("net/node_position0", ()))[0] if "net/node_position0" in static else 0,
            "record_every": cfg.net.record_every}
    features = {"prediction"} if cfg.output.record_prediction else set()
    if cfg.simulation.plant == "net":
        features.add("net")
    return run_layout(dims, features)


def _execute_locked(spec: RunSpec, path: Path, progress) -> None:
    from tsnr_cli.about import __version__
    from tsnr_cli.errors import ResultWriteError
    from tsnr_cli.sim.loop import build_scenario, run_loop, static_records
    from tsnr_cli.io.results import RunWriter, provenance

    sc = build_scenario(spec.config)
    cfg = spec.config
    attrs = {
        **spec_attrs(spec),
        "seed": cfg.simulation.seed,
        "variant": cfg.controller.variant,
        **dict(zip(("embedding", "contraction", "aux_state"), cfg.controller.resolved_flags())),
        # what the variant's preset resolved to (README dlmpc-certified)
        "embedding_mode": cfg.controller.embedding_mode(),
        **{k: cfg.controller.design(k) for k in DESIGN_FIELDS},
        "plant": cfg.simulation.plant,
        "record_every": cfg.net.record_every,
        "tsnr_version": __version__,
        "fbar_resolved_mps2": sc.disturbance.fbar,
        "started": _now(),
        "status": "running",
        **provenance(),
    }
    static = static_records(sc)
    writer = RunWriter(path, attrs, result_layout(sc, static), static)
    if progress is not None:
        progress(0, sc.n_steps)  # the file exists: a progress bar may start
    t0 = time.perf_counter()
    status, write_failure = "interrupted", None

    # a signal only sets a flag: raising from a handler can land inside a weakref or
    # __del__ callback, where Python ignores the exception and the run would go on
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)

    handlers = {}
    if _main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, on_signal)
    try:
        # absurd but valid inputs overflow; run_loop stops on the first non-finite value
        # with a message, so numpy's warnings would only repeat it
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            run_loop(sc, writer.append, progress, should_stop=lambda: bool(stop) or STOP_RUNS.is_set())
        status = "complete"
    except ResultWriteError as exc:
        write_failure = f"failed: {exc}"
        raise
    except SimulationError as exc:
        status = f"failed: {exc}"
        raise
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as exc:
        status = f"failed: {type(exc).__name__}: {exc}"
        raise
    finally:
        end = {"finished": _now(), "wall_time_s": time.perf_counter() - t0}
        try:
            if write_failure is not None:
                writer.abandon(status=write_failure, **end)
            else:
                writer.close(complete=status == "complete", status=status, **end)
        finally:
            for sig, previous in handlers.items():
                signal.signal(sig, previous)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def worker_init(parent_pid: int) -> None:
    """Make a pool worker die with its parent, however the parent dies (SIGKILL included).

    The one set-up of every worker process tsnr starts. On Linux the kernel sends the
    parent-death signal (prctl PR_SET_PDEATHSIG); everywhere a watchdog thread notices the
    parent's pid change. Either way the worker gets SIGTERM first, so a run in progress
    closes its file marked interrupted, and exits for good ``grace_s`` later.
    """
    import sys

    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass  # the watchdog still covers it
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="tsnr-parent-watchdog").start()


def _watch_parent(parent_pid: int, interval_s: float = 0.5, grace_s: float = 5.0) -> None:
    while os.getppid() == parent_pid:
        time.sleep(interval_s)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(grace_s)
    os._exit(1)
