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
import os
import re
from pathlib import Path

from tsnr_cli.errors import TsnrError

INDEX_FILE = "index.csv"


def config_hash(spec) -> str:
    from tsnr_cli.config.loading import dump_config

    return hashlib.sha256(dump_config(spec.config).encode()).hexdigest()[:12]


def run_path(spec, out_dir: Path) -> Path:
    label = re.sub(r"[^A-Za-z0-9._+-]+", "_", spec.label or spec.name)
    return Path(out_dir) / f"{label}-{config_hash(spec)}.h5"


def run_sweep(specs, out_dir: Path, jobs: int = 1, scheduler: str | None = None, cluster: str | None = None,
              on_done=None, store=None, launcher=None) -> list:
    """Run every spec not already complete in ``out_dir`` (or held by the
    :class:`~tsnr_cli.experiments.cache.RunStore` ``store``); failures are collected, not raised.
    ``launcher``: an open :class:`~tsnr_cli.experiments.launcher.Launcher` to run on (``tsnr
    sweep`` opens it before loading the study, so that its workers warm up meanwhile);
    otherwise one of ``jobs``, ``scheduler``, ``cluster`` is opened here.
    Returns one :class:`~tsnr_cli.experiments.launcher.Outcome` per spec."""
    from contextlib import nullcontext

    from tsnr_cli.experiments.launcher import Launcher, launch

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [run_path(s, out_dir) for s in specs]
    opened = nullcontext(launcher) if launcher is not None else Launcher(min(jobs, len(specs)), scheduler, cluster)
    with opened as active:
        return launch(specs, paths, active, reuse=True, on_done=on_done, store=store)


#: the steady-state window of the index's metrics (the last fraction of each run)
INDEX_WINDOW = 0.3
INDEX_METRICS = ("centre_rms_m", "formation_rms_m", "tracking_rms_m", "min_distance_m", "max_distance_m",
                 "violation_samples", "fuel_total_mps", "solve_ms_median", "solve_ms_p95", "fallback_count",
                 "fallback_share")


def _cell(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def index_entry(oc) -> tuple[str, dict]:
    """(status, headline metrics) of one run's outcome, read from its file: the file's own
    status (``complete`` also for a file this sweep reused, so that a rerun writes the same
    index), and with the metrics ``copy_of``, the run a copy was computed as (its
    ``computed_as`` relative to the sweep directory, empty for a run computed as itself).

    ``tsnr sweep`` calls it as each run finishes, so that with parallel workers the parent
    reads the files while the workers compute, not all at the end."""
    from tsnr_cli.analysis.metrics import SUMMARY_KEYS, summary
    from tsnr_cli.experiments.cache import computed_file
    from tsnr_cli.io.results import load_result

    status = "complete" if oc.error is None else f"failed: {oc.error}"
    if not oc.path.exists():
        return status, {}
    try:
        res = load_result(oc.path, SUMMARY_KEYS)
        copy_of = ""
        if res.attrs.get("computed_as"):  # relative to this directory: a name when beside it
            copy_of = os.path.relpath(computed_file(res.attrs, oc.path), oc.path.parent.resolve())
        metrics = {**summary(res, INDEX_WINDOW), "copy_of": copy_of}
        if not res.complete:
            status = res.attrs.get("status", "incomplete")
        return status, metrics
    except TsnrError as exc:
        return f"unreadable: {exc}", {}


def write_index(specs, outcomes: list, out_dir: Path, entries: dict | None = None) -> Path:
    """One CSV row per run: its axes (asked), status, headline metrics and file (pandas / spreadsheet).
    ``entries``: :func:`index_entry` of outcomes already read, by file path."""
    entries = entries or {}
    axes = list(dict.fromkeys(k for s in specs for k in s.overrides))
    path = Path(out_dir) / INDEX_FILE
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "label", *axes, "status", *INDEX_METRICS, "file", "config_hash", "copy_of"])
        for spec, oc in zip(specs, outcomes):
            status, metrics = entries.get(oc.path) or index_entry(oc)
            w.writerow([spec.name, spec.label, *(_cell(spec.overrides.get(k)) for k in axes), status,
                        *(metrics.get(m, "") for m in INDEX_METRICS), oc.path.name, config_hash(spec),
                        metrics.get("copy_of", "")])
    return path
