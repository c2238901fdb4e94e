"""`tsnr sweep`: many runs of one study, resumable, on local processes or a Dask cluster.

A sweep file is an ordinary config with ``runs`` / ``zip`` / ``grid`` / ``monte_carlo``
(see :func:`tsnr_cli.config.loading.load_study`): one mechanism for the paper's
comparisons and for large studies. Each run's file is named after its label and a hash of
its resolved config, so a rerun skips complete files of the same config, reruns incomplete
ones and never mixes results of a changed config. Results are written by whoever runs the
simulation (a local process or a Dask worker) straight into the output directory, which
must therefore be on a file system the workers share.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from tsnr_cli.errors import TsnrError

INDEX_FILE = "index.csv"


def config_hash(spec) -> str:
    from tsnr_cli.config.loading import dump_config

    return hashlib.sha256(dump_config(spec.config).encode()).hexdigest()[:12]


def run_path(spec, out_dir: Path) -> Path:
    label = re.sub(r"[^A-Za-z0-9._+-]+", "_", spec.label or spec.name)
    return Path(out_dir) / f"{label}-{config_hash(spec)}.h5"


@dataclass
class Outcome:
    path: Path
    status: str  # complete | reused | failed: ... | interrupted
    error: str | None = None


def run_sweep(specs, out_dir: Path, jobs: int = 1, scheduler: str | None = None, cluster: str | None = None,
              on_done=None) -> list[Outcome]:
    """Run every spec not already complete in ``out_dir``; failures are collected, not raised."""
    from tsnr_cli.runner import execute_many, is_current, run_to_file

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [run_path(s, out_dir) for s in specs]
    outcomes: dict[Path, Outcome] = {}
    todo = []
    for spec, path in zip(specs, paths):
        if is_current(path, spec):
            outcomes[path] = Outcome(path, "reused")
            if on_done:
                on_done(outcomes[path])
        else:
            todo.append((spec, path, True))

    def record(path, err):
        outcomes[Path(path)] = Outcome(Path(path), "complete" if err is None else "failed", err)
        if on_done:
            on_done(outcomes[Path(path)])

    if scheduler or cluster:
        _run_dask(todo, scheduler, cluster, jobs, record, run_to_file)
    elif todo:
        execute_many([s for s, _, _ in todo], [p for _, p, _ in todo], True, jobs, record)
    return [outcomes[p] for p in paths]


def _run_dask(todo, scheduler, cluster, jobs, record, run_to_file) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise TsnrError("the Dask back-end needs dask.distributed: pip install 'tsnr[cluster]'") from None
    if cluster not in (None, "local"):
        raise TsnrError(f"--cluster {cluster!r}: only 'local' is built in; start other clusters yourself and pass --scheduler")
    local = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise TsnrError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc}); "
                            "start one with `dask scheduler` (example: --scheduler tcp://10.0.0.5:8786)") from None
    else:
        # ":0": a free port for the scheduler's HTTP server; None still binds 8787, so a second
        # sweep (or test run) on the same machine failed with "Port 8787 is already in use"
        local = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(local)
    futures = []
    try:
        futures = [client.submit(run_to_file, item, key=f"tsnr-{item[1].stem}", pure=False) for item in todo]
        for fut in as_completed(futures):
            record(*fut.result())
    except BaseException:
        client.cancel(futures)  # an interrupted client leaves no work queued on the cluster
        raise
    finally:
        client.close()
        if local is not None:
            local.close()


INDEX_METRICS = ("centre_rms_m", "formation_rms_m", "tracking_rms_m", "min_distance_m", "max_distance_m",
                 "violation_samples", "fuel_total_mps", "solve_ms_median", "solve_ms_p95", "fallback_count")


def _cell(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def write_index(specs, outcomes: list[Outcome], out_dir: Path) -> Path:
    """One CSV row per run: its axes (asked), status, headline metrics and file (pandas / spreadsheet)."""
    from tsnr_cli.metrics import SUMMARY_KEYS, summary
    from tsnr_cli.store import load_result

    axes = list(dict.fromkeys(k for s in specs for k in s.overrides))
    path = Path(out_dir) / INDEX_FILE
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "label", *axes, "status", *INDEX_METRICS, "file", "config_hash"])
        for spec, oc in zip(specs, outcomes):
            metrics = {}
            status = oc.status if oc.error is None else f"failed: {oc.error}"
            if oc.path.exists():
                try:
                    res = load_result(oc.path, SUMMARY_KEYS)
                    metrics = summary(res)
                    if not res.complete:
                        status = res.attrs.get("status", "incomplete")
                except TsnrError as exc:
                    status = f"unreadable: {exc}"
            w.writerow([spec.name, spec.label, *(_cell(spec.overrides.get(k)) for k in axes), status,
                        *(metrics.get(m, "") for m in INDEX_METRICS), oc.path.name, config_hash(spec)])
    return path
