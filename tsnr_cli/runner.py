"""Execute validated runs into HDF5 files: provenance, interruption safety, parallel jobs."""

from __future__ import annotations

import datetime as _dt
import json
import re
import signal
import time
from pathlib import Path

from tsnr_cli.config.loading import RunSpec, dump_config
from tsnr_cli.config.schema import DESIGN_FIELDS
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


def is_current(path: Path, spec) -> bool:
    """True when ``path`` holds a complete run of exactly this resolved config."""
    from tsnr_cli.config.loading import dump_config
    from tsnr_cli.errors import ResultFileError
    from tsnr_cli.store import read_attrs

    if not path.exists():
        return False
    try:
        attrs = read_attrs(path)
    except ResultFileError:
        return False
    return bool(attrs.get("complete")) and attrs.get("config_resolved") == dump_config(spec.config)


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


def copy_run(source: Path, spec: RunSpec, path: Path) -> None:
    """Store the run of ``spec`` at ``path`` as a copy of ``source``, a complete run with the
    same :func:`physics_key`: same data, this spec's names and config, and ``computed_as``
    naming the file that was computed."""
    import shutil

    import h5py

    tmp = path.with_name(path.name + ".part")
    shutil.copyfile(source, tmp)
    with h5py.File(tmp, "r+") as f:
        for key, value in spec_attrs(spec).items():
            f.attrs[key] = value
        f.attrs["computed_as"] = str(f.attrs.get("computed_as", source.name))
    tmp.replace(path)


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
        # what the variant's preset resolved to (README dlmpc-certified)
        "embedding_mode": cfg.controller.embedding_mode(),
        **{k: cfg.controller.design(k) for k in DESIGN_FIELDS},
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


def run_to_file(args):
    """Process / Dask-worker entry point: run ``(spec, path, force)``; return (path, error or None)."""
    spec, path, force = args
    try:
        execute(spec, path, force)
        return str(path), None
    except TsnrError as exc:
        return str(path), str(exc)
    except Exception as exc:  # a bug in one run must not take the others down
        return str(path), f"{type(exc).__name__}: {exc}"


def process_pool(jobs: int):
    """The process pool of ``jobs`` workers that execute_many uses (spawned: no forked state)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))


def execute_many(specs: list[RunSpec], paths: list[Path], force: bool, jobs: int, on_done=None,
                 pool=None) -> list[tuple[str, str | None]]:
    """Run several experiments in ``jobs`` processes; failures are collected, not fatal.

    ``pool``: a :func:`process_pool` to run in (the caller may give it other work as runs
    finish, from ``on_done``); by default one is made for the call when ``jobs`` > 1.

    Runs whose :func:`physics_key` equals an earlier one's are not computed again: once the
    first has finished, each is stored as its :func:`copy_run` (the paper study names the
    same run up to eight times, once per figure that shows it).
    """
    for p in paths:
        refuse_existing(p, force)
    first: dict[str, int] = {}
    copies: dict[int, list[int]] = {}
    for n, key in enumerate(physics_key(spec) for spec in specs):
        if key in first:
            copies.setdefault(first[key], []).append(n)
        else:
            first[key] = n
    # longest first, so that no long run is left to finish alone at the end
    unique = sorted(first.values(), key=lambda n: -specs[n].config.simulation.duration_s)

    def finish(res):
        out = [res]
        n = next(i for i in unique if str(paths[i]) == res[0])
        for c in copies.get(n, []):
            if res[1] is None:
                try:
                    copy_run(Path(paths[n]), specs[c], Path(paths[c]))
                    out.append((str(paths[c]), None))
                except OSError as exc:
                    out.append((str(paths[c]), f"could not copy {paths[n]}: {exc}"))
            else:
                out.append((str(paths[c]), f"same run as {paths[n]}, which failed: {res[1]}"))
        return out

    results = _execute_unique([specs[n] for n in unique], [paths[n] for n in unique], force, jobs,
                              finish, on_done, pool)
    order = {str(p): i for i, p in enumerate(paths)}
    return sorted(results, key=lambda r: order[r[0]])


def _execute_unique(specs, paths, force, jobs, finish, on_done, pool) -> list[tuple[str, str | None]]:
    from concurrent.futures import as_completed

    results = []

    def collect(res):
        for r in finish(res):
            results.append(r)
            if on_done:
                on_done(*r)

    if pool is None and (jobs <= 1 or len(specs) == 1):
        for spec, p in zip(specs, paths):
            collect(run_to_file((spec, p, force)))
        return results
    own = pool is None
    pool = process_pool(min(jobs, len(specs))) if own else pool
    try:
        futures = [pool.submit(run_to_file, (s, p, force)) for s, p in zip(specs, paths)]
        for fut in as_completed(futures):
            collect(fut.result())
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return results
