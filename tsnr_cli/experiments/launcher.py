"""Where runs execute, and the one way every command runs a set of them.

A :class:`Launcher` is this process (``jobs=1``), a pool of warm local worker processes
(``jobs>1``), or a Dask cluster (``scheduler=`` an address, or ``cluster="local"``): the
callers only ``submit`` and iterate ``as_completed``. A worker is warm: it imports tsnr (or,
forked, starts with this process's imports: :func:`start_method`) and loads the compiled
kernels once (:func:`warm`), then runs many experiments, each of which
starts its first step within tens of milliseconds instead of the second a fresh process
pays. :func:`plan` decides which runs are computed, reused or copied (the rule of
:mod:`tsnr_cli.experiments.cache`); :meth:`Plan.run` computes them on a launcher.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from tsnr_cli.errors import TsnrError
from tsnr_cli.experiments.cache import RunStore, copy_run, is_current, physics_key


def warm() -> None:
    """Import the simulation code and load its compiled kernels (numba's cache, compiling
    what is missing) by running two steps of a net-plant and a discrete-plant scenario in
    memory, so that later runs in this process start at once."""
    from tsnr_cli.config.schema import ExperimentConfig
    from tsnr_cli.sim.loop import build_scenario, run_loop

    for plant in ("net", "discrete"):
        cfg = ExperimentConfig.model_validate({"simulation": {"plant": plant, "duration_s": 0.2},
                                               "disturbance": {"kind": "f3"}})
        run_loop(build_scenario(cfg), lambda record, step=True: None)


#: set in a local pool's worker process (:func:`_init_worker`)
_IN_POOL_WORKER = False


def _init_worker(parent_pid: int) -> None:
    """A local pool worker: dies with its parent (:func:`tsnr_cli.experiments.run.worker_init`), then warms up.

    Ctrl-C is the parent's to handle: it stops its workers with SIGTERM (a terminal sends
    SIGINT to the whole process group, which between runs would end a worker in a traceback)."""
    import signal

    from tsnr_cli.experiments.run import worker_init

    global _IN_POOL_WORKER
    _IN_POOL_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    worker_init(parent_pid)
    warm()


def start_method() -> str:
    """How a local pool starts its workers: ``fork`` where that is safe, else ``spawn``.

    A forked worker starts with this process's imports (0.8 s of numpy, scipy, numba and
    tsnr that a spawned one repeats on the other core while this one loads the study) and
    only loads the kernels: the first runs of a ``--jobs 2`` sweep started 0.5-0.9 s sooner
    (benchmarks/HISTORY.md). Safe means Linux (elsewhere system libraries may not survive a
    fork), this process running one thread (a lock held by another thread would stay locked
    in the copy forever) and no HDF5 file open (the copy could flush its stale metadata into
    it); otherwise a clean ``spawn``. For a fork, what the workers run is imported here first
    (this process needs it too: it validates the runs)."""
    import os
    import sys

    try:
        if not sys.platform.startswith("linux") or len(os.listdir("/proc/self/task")) != 1:
            return "spawn"
    except OSError:  # no /proc to count the threads in
        return "spawn"
    if "h5py" in sys.modules:
        import h5py

        if h5py.h5f.get_obj_count(h5py.h5f.OBJ_ALL, h5py.h5f.OBJ_FILE):
            return "spawn"
    from tsnr_cli.experiments import run
    from tsnr_cli.sim import loop

    del run, loop  # imported for the workers to start with: what each of them runs
    return "fork"


def _no_op() -> None:
    """Submitted once per worker when a pool opens: the pool starts a worker per call."""


class _Deferred:
    """A call of ``jobs=1``: run here when its result is first asked for, so that runs
    report one by one as they finish (a progress bar moves) instead of all at the end."""

    def __init__(self, fn, args):
        self._call, self._done, self._value, self._error = (fn, args), False, None, None

    def _run(self) -> None:
        if not self._done:
            fn, args = self._call
            try:
                self._value = fn(*args)
            except Exception as exc:  # handed to the caller by result(), like a pool's future
                self._error = exc
            self._done = True

    def result(self):
        self._run()
        if self._error is not None:
            raise self._error
        return self._value

    def done(self) -> bool:
        return self._done

    def cancel(self) -> bool:
        if self._done:
            return False
        from concurrent.futures import CancelledError

        self._done, self._error = True, CancelledError()
        return True


class _InProcess:
    def submit(self, fn, *args) -> _Deferred:
        return _Deferred(fn, args)

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


class Launcher:
    """Run callables here, in warm local processes or on Dask; a context manager.

    Parameters
    ----------
    jobs : int
        Local worker processes (1: this process), or LocalCluster workers with
        ``cluster="local"``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``).
    cluster : {"local"}, optional
        Start a Dask LocalCluster of ``jobs`` single-threaded worker processes.
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, cluster: str | None = None):
        self.jobs, self.scheduler, self.cluster = max(1, int(jobs)), scheduler, cluster
        self._pool = self._client = self._local = None
        self._futures = []  # of the local pool: all done means its workers are idle

    @property
    def parallel(self) -> bool:
        """Whether submitted calls run beside this process (so it can do other work meanwhile)."""
        return self._client is not None or self.jobs > 1

    def __enter__(self) -> Launcher:
        if self.scheduler or self.cluster:
            self._client = self._connect()
        elif self.jobs > 1:
            import multiprocessing as mp
            import os
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=mp.get_context(start_method()),
                                             initializer=_init_worker, initargs=(os.getpid(),))
            # every worker starts now and warms up while the caller still loads and plans its
            # runs (the pool would start them only at the first submit, one core idle meanwhile)
            for _ in range(self.jobs):
                self._pool.submit(_no_op)
        else:
            self._pool = _InProcess()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._pool is not None:
            idle = all(f.done() for f in self._futures)
            if (exc_type is not None or idle) and not isinstance(self._pool, _InProcess):
                # leaving by an error or Ctrl-C: stop the workers (SIGTERM: a run in progress
                # closes its file marked interrupted) instead of waiting for their runs; every
                # call done: stop them rather than wait for the interpreters' exit (0.5 s)
                for proc in list((self._pool._processes or {}).values()):
                    if proc.is_alive():
                        proc.terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self._client is not None:
            self._client.close()
        if self._local is not None:
            self._local.close()
        return False

    def submit(self, fn: Callable, *args):
        """Start ``fn(*args)``; a future with ``.result()``."""
        if self._client is not None:
            return self._client.submit(fn, *args, pure=False)
        future = self._pool.submit(fn, *args)
        if not isinstance(self._pool, _InProcess):
            self._futures.append(future)
        return future

    def as_completed(self, futures):
        """The futures in the order they finish; leaving early (an error, Ctrl-C) cancels
        those not finished, on Dask too."""
        futures = list(futures)
        if self._client is not None:
            from distributed import as_completed
        elif isinstance(self._pool, _InProcess):
            def as_completed(fs):
                for f in fs:
                    f._run()
                    yield f
        else:
            from concurrent.futures import as_completed
        try:
            yield from as_completed(futures)
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                if self._client is not None:
                    self._client.cancel(pending)
                else:
                    for f in pending:
                        f.cancel()

    @staticmethod
    def check(scheduler: str | None = None, cluster: str | None = None) -> None:
        """Refuse a cluster name tsnr does not build, or Dask when it is not installed: the
        commands call it before any work (a progress bar, a study loaded) to fail at once."""
        if scheduler and cluster:  # the scheduler took over, and its address failed 20 s later
            raise TsnrError(f"--cluster {cluster} and --scheduler {scheduler}: one or the other (valid example: "
                            "--cluster local --jobs 4, or --scheduler tcp://10.0.0.5:8786)")
        if cluster not in (None, "local"):
            raise TsnrError(f"--cluster {cluster!r}: only 'local' is built in; start other clusters yourself "
                            "and pass --scheduler (valid example: --cluster local)")
        if scheduler or cluster:
            import importlib.util

            if importlib.util.find_spec("distributed") is None:
                raise TsnrError("the Dask back-end needs dask.distributed: pip install '.[cluster]' in tsnr's "
                                "repository (or pip install 'dask[distributed]')")

    def _connect(self):
        import logging

        self.check(self.scheduler, self.cluster)
        from distributed import Client, LocalCluster

        if self.scheduler:
            try:
                client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise TsnrError(f"--scheduler {self.scheduler}: cannot reach the Dask scheduler ({exc}); start one "
                                "with `dask scheduler` (example: --scheduler tcp://10.0.0.5:8786)") from None
        else:
            # ":0": a free port for the scheduler's HTTP server; None still binds 8787, so a second
            # sweep (or test run) on the same machine failed with "Port 8787 is already in use"
            # silence_logs: Dask's warnings about the tasks a Ctrl-C cancels repeated tsnr's own line
            self._local = LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(self._local)

        client.register_plugin(warm_worker_plugin(local=self._local is not None), name="tsnr-warm")
        return client


def warm_worker_plugin(local: bool):
    """The Dask worker plugin of tsnr: it loads the kernels once per worker, as the local
    pool's initializer does. ``local``: the workers are a LocalCluster's, started by this
    process, and leave Ctrl-C to it, as the pool's do (the terminal sends SIGINT to them
    too, and each printed Dask's traceback before tsnr's one line; this process closes the
    cluster, which stops them)."""
    from distributed import WorkerPlugin

    class WarmWorker(WorkerPlugin):
        def setup(self, worker):
            if local:
                import signal

                signal.signal(signal.SIGINT, signal.SIG_IGN)
            warm()

        def teardown(self, worker):
            # the worker is closing (the cluster closes, or it was told to): the run in
            # progress closes its file marked interrupted, as a pool worker's does on SIGTERM,
            # instead of being killed 4 s later and left 'killed while running'. Not when the
            # plugin is only replaced (a second sweep on the same scheduler registers it anew)
            from distributed.core import Status

            if worker.status in (Status.closing, Status.closing_gracefully, Status.closed):
                from tsnr_cli.experiments.run import STOP_RUNS

                STOP_RUNS.set()

    return WarmWorker()


def run_to_file(args):
    """Worker entry point: run ``(spec, path, force)``; return (path, error or None)."""
    from tsnr_cli.experiments.run import execute

    spec, path, force = args
    try:
        execute(spec, path, force)
        return str(path), None
    except KeyboardInterrupt:
        if _IN_POOL_WORKER:
            # a signal stopped the run (the parent's SIGTERM, or its death) and its file is closed,
            # marked interrupted; a worker that went on would start the calls queued for it, one
            # of them to be killed mid-run by the watchdog ('killed while running', seen in CI)
            import os

            os._exit(1)
        from tsnr_cli.experiments.run import STOP_RUNS

        if STOP_RUNS.is_set():  # in a Dask worker's thread: raised, it would end the worker process
            return str(path), "interrupted: its Dask worker closed"
        raise
    except TsnrError as exc:
        return str(path), str(exc)
    except Exception as exc:  # a bug in one run must not take the others down
        return str(path), f"{type(exc).__name__}: {exc}"


@dataclass
class Outcome:
    path: Path
    status: str  # complete | reused | failed
    error: str | None = None
    copy_of: Path | None = None  # stored as a copy of this file (same physics)

    @property
    def kind(self) -> str:
        """computed, copied (from a stored run of the same physics), reused or failed."""
        if self.error is not None:
            return "failed"
        if self.status == "reused":
            return "reused"
        return "computed" if self.copy_of is None else "copied"


@dataclass
class Plan:
    """Which of a set of runs are reused, copied from a stored twin, or computed."""

    specs: list
    paths: list[Path]
    reused: list[int] = field(default_factory=list)
    copied: dict[int, Path] = field(default_factory=dict)   # run -> stored file it copies
    computed: list[int] = field(default_factory=list)       # distinct runs, longest first
    twins: dict[int, list[int]] = field(default_factory=dict)  # computed run -> runs that copy it
    store: RunStore | None = None  # filled with every run computed here

    def run(self, launcher: Launcher, on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        """Copy, compute and copy again as planned; every outcome in the order of the specs.
        Failures are collected, not raised."""
        outcomes: dict[int, Outcome] = {}

        def done(n: int, oc: Outcome) -> None:
            outcomes[n] = oc
            if on_done:
                on_done(oc)

        # submitted first: parallel workers compute while this process copies and reports
        futures = {launcher.submit(run_to_file, (self.specs[n], self.paths[n], True)): n for n in self.computed}
        for n in self.reused:
            done(n, Outcome(self.paths[n], "reused"))
        for n, source in self.copied.items():
            done(n, self._copy(source, n))
        for fut in launcher.as_completed(futures):
            n = futures[fut]
            try:
                _, err = fut.result()
            except Exception as exc:
                # run_to_file returns the run's own errors: this is the end of the process running
                # it (a pool worker killed, by the out-of-memory killer say, breaks the whole pool,
                # and every run not finished ends here), to be reported, not raised as a traceback
                err = f"its worker process died before the run ended ({type(exc).__name__}); rerun to compute it"
            if err is None and self.store is not None:
                try:
                    self.store.put(self.specs[n], self.paths[n])
                except OSError as exc:  # the run itself is stored; only sharing it failed
                    err = f"computed, but could not add it to the run store {self.store.root}: {exc}"
            done(n, Outcome(self.paths[n], "failed" if err else "complete", err))
            for c in self.twins.get(n, []):
                done(c, self._copy(self.paths[n], c) if err is None else
                     Outcome(self.paths[c], "failed", f"same run as {self.paths[n]}, which failed: {err}"))
        return [outcomes[n] for n in range(len(self.specs))]

    def _copy(self, source: Path, n: int) -> Outcome:
        try:
            copy_run(Path(source), self.specs[n], Path(self.paths[n]))
            return Outcome(self.paths[n], "complete", copy_of=Path(source))
        except OSError as exc:
            return Outcome(self.paths[n], "failed", f"could not copy {source}: {exc}")


def plan(specs: list, paths: list, reuse: bool, store: RunStore | None = None) -> Plan:
    """Decide, by :func:`~tsnr_cli.experiments.cache.physics_key`, what running ``specs``
    into ``paths`` takes: with ``reuse``, files already holding the complete run of the
    same config are kept; a run whose same-physics twin is stored, or computed in this
    plan, is written as a copy of it (the paper study names its base run up to eight times).
    With a ``store``, a run whose physics the store holds is a copy of that entry, and
    what is computed is added to it."""
    p = Plan(list(specs), [Path(x) for x in paths], store=store)
    stored: dict[str, Path] = {}
    todo = []
    for n, (spec, path) in enumerate(zip(p.specs, p.paths)):
        if reuse and is_current(path, spec):
            p.reused.append(n)
            stored.setdefault(physics_key(spec), path)
        else:
            todo.append(n)
    first: dict[str, int] = {}
    for n in todo:
        key = physics_key(p.specs[n])
        if key not in stored and key not in first and store is not None:
            found = store.find(p.specs[n])
            if found is not None:
                stored[key] = found
        if key in stored:
            p.copied[n] = stored[key]
        elif key in first:
            p.twins.setdefault(first[key], []).append(n)
        else:
            first[key] = n
    # longest first, so that no long run is left to finish alone at the end
    p.computed = sorted(first.values(), key=lambda n: -p.specs[n].config.simulation.duration_s)
    return p


def launch(specs: list, paths: list, launcher: Launcher, reuse: bool = False,
           on_done: Callable[[Outcome], None] | None = None, store: RunStore | None = None) -> list[Outcome]:
    """:func:`plan` then :meth:`Plan.run`: what ``tsnr run``, ``sweep`` and ``reproduce`` call."""
    return plan(specs, paths, reuse, store).run(launcher, on_done)
