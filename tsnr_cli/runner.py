"""Execute one validated run into an HDF5 file: provenance, interruption safety.

Several runs, in parallel or on Dask, go through :mod:`tsnr_cli.experiments.launcher`."""

from __future__ import annotations

import datetime as _dt
import json
import re
import signal
import time
from pathlib import Path

from tsnr_cli.config.loading import RunSpec, dump_config
from tsnr_cli.errors import SimulationError, TsnrError


def output_path(spec: RunSpec, out: str | Path | None = None, multi: bool = False) -> Path:
    """Where a run is written: ``--out`` (a directory when several runs), output.path, or results/NAME.h5."""
    name = re.sub(r"[^A-Za-z0-9._+-]+", "_", spec.name)
    if out is not None:
        out = Path(out)
        return out / f"{name}.h5" if multi or out.suffix not in (".h5", ".hdf5") else out
    if spec.config.output.path:
        p = Path(spec.config.output.path)
        return p.with_name(f"{p.stem}-{spec.label}{p.suffix}") if spec.label else p
    return Path("results") / f"{name}.h5"


def refuse_existing(path: Path, force: bool) -> None:
    """The one check that a result is never overwritten without --force."""
    if Path(path).exists() and not force:
        raise TsnrError(f"{path} exists; pass --force to overwrite it (or --out another file or directory)")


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


def execute(spec: RunSpec, path: Path, force: bool = False, progress=None) -> Path:
    """Run one experiment into ``path``; whatever happens, the file keeps every finished step."""
    from tsnr_cli import __version__
    from tsnr_cli.simulate import build_scenario, run_loop, static_records
    from tsnr_cli.store import RunWriter, provenance

    path = Path(path)
    refuse_existing(path, force)
    sc = build_scenario(spec.config)
    cfg = spec.config
    attrs = {
        **spec_attrs(spec),
        "seed": cfg.simulation.seed,
        "variant": cfg.controller.variant,
        **dict(zip(("embedding", "contraction", "aux_state"), cfg.controller.resolved_flags())),
        "plant": cfg.simulation.plant,
        "tsnr_version": __version__,
        "fbar_resolved_mps2": sc.disturbance.fbar,
        "started": _now(),
        "status": "running",
        **provenance(),
    }
    writer = RunWriter(path, attrs)
    writer.write_static(static_records(sc))
    t0 = time.perf_counter()
    status, complete = "interrupted", False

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
        run_loop(sc, writer.append, progress, should_stop=lambda: bool(stop))
        status, complete = "complete", True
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
        writer.close(complete=complete, status=status, finished=_now(), wall_time_s=time.perf_counter() - t0)
        for sig, previous in handlers.items():
            signal.signal(sig, previous)
    return path


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
