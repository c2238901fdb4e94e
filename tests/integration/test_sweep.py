"""Sweeps: local pool and Dask LocalCluster agree, resume skips finished runs, dispersions are applied."""

import csv
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from tsnr_cli.config.loading import load_study
from tsnr_cli.io.results import load_result
from tsnr_cli.experiments.sweep import run_path, run_sweep, write_index

SWEEP = """\
extends: {base}
simulation:
  duration_s: {duration}
controller:
  variant: auxiliary
grid:
  disturbance.kind: [f1, f2]
monte_carlo:
  samples: 4
  seed: 5
  vary_seed: true
  draws:
    formation.initial_positions_m.3.0: {{uniform: [0.0, 1.0]}}
    disturbance.f1.amplitude_mps2: {{normal: [0.004, 0.0005]}}
    communication.delay_steps: {{integers: [0, 3]}}
"""


@pytest.fixture
def sweep_file(tmp_path, configs_dir):
    def make(duration=1.0):
        p = tmp_path / f"sweep{duration:g}.yaml"
        p.write_text(SWEEP.format(base=configs_dir / "base.yaml", duration=duration))
        return p
    return make


def _get(cfg: dict, dotted: str):
    node = cfg
    for part in dotted.split("."):
        node = node[int(part)] if part.isdigit() else node[part]
    return node


def test_sweep_expands_and_applies_every_dispersion(sweep_file, tmp_path):
    specs = load_study(sweep_file())
    assert len(specs) == 8
    outcomes = run_sweep(specs, tmp_path / "out", jobs=1)
    assert [o.status for o in outcomes] == ["complete"] * 8
    seeds = set()
    for spec, oc in zip(specs, outcomes):
        res = load_result(oc.path)
        asked = res.attrs["overrides"]
        import json

        asked = json.loads(asked)
        resolved = res.config_dict
        for key, value in asked.items():  # what was asked is what the run used
            assert _get(resolved, key) == value, key
        # ... and it reached the physics, not only the record
        assert res["state"][0, 3, 0] == asked["formation.initial_positions_m.3.0"]
        assert 0.0 <= asked["formation.initial_positions_m.3.0"] <= 1.0
        assert asked["communication.delay_steps"] in (0, 1, 2, 3)
        seeds.add(resolved["simulation"]["seed"])
        if resolved["disturbance"]["kind"] == "f1":
            amp = asked["disturbance.f1.amplitude_mps2"]
            assert np.abs(res["disturbance"]).max() <= amp
            assert np.abs(res["disturbance"]).max() > 0.5 * amp
    assert seeds == {0, 1, 2, 3}
    index = write_index(specs, outcomes, tmp_path / "out")
    with index.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and all(r["status"] == "complete" for r in rows)
    assert float(rows[0]["formation.initial_positions_m.3.0"]) == load_study(sweep_file())[0].overrides["formation.initial_positions_m.3.0"]


def test_draws_are_reproducible_and_differ_between_samples(sweep_file):
    a = [s.overrides for s in load_study(sweep_file())]
    b = [s.overrides for s in load_study(sweep_file())]
    assert a == b
    draws = [o["formation.initial_positions_m.3.0"] for o in a[:4]]
    assert len(set(draws)) == 4


def test_local_pool_and_dask_cluster_give_identical_results(sweep_file, tmp_path):
    pytest.importorskip("distributed")
    specs = load_study(sweep_file())
    local = run_sweep(specs, tmp_path / "local", jobs=2)
    dask = run_sweep(specs, tmp_path / "dask", jobs=2, cluster="local")
    for a, b in zip(local, dask):
        assert a.status == b.status == "complete"
        ra, rb = load_result(a.path), load_result(b.path)
        for key in ("state", "input", "disturbance", "observer/x_e", "distance"):
            assert np.array_equal(ra[key], rb[key]), (a.path.name, key)


def test_a_second_sweep_on_the_same_dask_scheduler_runs_to_the_end(sweep_file, tmp_path):
    """Each sweep registers tsnr's worker plugin, which replaces the one already there: the old
    one's teardown (that stops the runs of a closing worker) must not stop the runs to come."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from distributed import Client

    specs = load_study(sweep_file())[:2]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with Client(cluster) as client:
            workers = client.run(os.getpid)
        for out in ("first", "second"):
            outcomes = run_sweep(specs, tmp_path / out, scheduler=cluster.scheduler_address)
            assert [(o.status, load_result(o.path).attrs["status"]) for o in outcomes] == [("complete", "complete")] * 2
        # the same worker process ran both: a stopped run had ended it, and Dask retried on a new one
        with Client(cluster) as client:
            assert client.run(os.getpid) == workers


def test_resume_after_kill_reruns_only_what_is_missing(sweep_file, tmp_path):
    path = sweep_file(duration=20.0)
    out = tmp_path / "resume"
    cmd = [sys.executable, "-m", "tsnr_cli.cli", "sweep", str(path), "--out", str(out), "-q"]

    def complete_files():
        done = []
        for f in out.glob("*.h5") if out.exists() else []:
            try:
                with h5py.File(f, "r", locking=False) as h:
                    if h.attrs.get("complete"):
                        done.append(f)
            except OSError:
                pass
        return done

    # a run store of its own: copying runs an earlier test stored would finish the sweep at once
    env = {**os.environ, "TSNR_STORE": str(tmp_path / "store")}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 120
    while time.time() < deadline and len(complete_files()) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    done = complete_files()  # counted again: a run may have completed between the poll and the kill
    assert 2 <= len(done) < 8, "the sweep should have been killed midway"
    mtimes = {f: f.stat().st_mtime_ns for f in done}
    specs = load_study(path)
    outcomes = run_sweep(specs, out, jobs=1)
    statuses = [o.status for o in outcomes]
    assert statuses.count("reused") == len(done)
    assert statuses.count("complete") == 8 - len(done)
    for f, t in mtimes.items():
        assert f.stat().st_mtime_ns == t  # not rewritten
    assert all(load_result(o.path).complete for o in outcomes)


def test_changed_config_never_reuses_old_results(sweep_file, tmp_path):
    specs = load_study(sweep_file())[:1]
    first = run_sweep(specs, tmp_path / "o", jobs=1)
    changed = load_study(sweep_file(), ["controller.gain_position=9.0"])[:1]
    assert run_path(changed[0], tmp_path / "o") != first[0].path
    again = run_sweep(changed, tmp_path / "o", jobs=1)
    assert again[0].status == "complete"


def test_bad_axis_fails_before_anything_runs(tmp_path, configs_dir, cli):
    p = tmp_path / "bad.yaml"
    p.write_text(f"extends: {configs_dir / 'base.yaml'}\ngrid:\n  controller.horizn: [4, 6]\n")
    code, _, err = cli("sweep", p, "--out", tmp_path / "never")
    assert code == 2 and "controller.horizn" in err and "did you mean 'horizon'" in err
    assert not (tmp_path / "never").exists()
    p.write_text(f"extends: {configs_dir / 'base.yaml'}\ngrid:\n  controller.horizon: [4, -1]\n")
    code, _, err = cli("sweep", p, "--out", tmp_path / "never")
    assert code == 2 and "controller.horizon" in err and "greater than or equal to 1" in err
    assert not (tmp_path / "never").exists()


def test_sweep_report_leaves_failed_runs_out_of_the_scans(configs_dir, tmp_path, monkeypatch):
    # a run that fails at its first step has the metrics of its initial sample only; plotted,
    # it was a point of the scan like the complete runs
    from tsnr_cli.report import sweep as sweep_report

    drawn = []

    def axis_figure(runs, axis, left_out=0):
        drawn.append(([r.row["label"] for r in runs], left_out))
        return real(runs, axis, left_out)

    real = sweep_report.axis_figure
    monkeypatch.setattr(sweep_report, "axis_figure", axis_figure)

    study = tmp_path / "failing.yaml"
    shutil.copy(configs_dir / "base.yaml", tmp_path / "base.yaml")
    study.write_text("extends: base.yaml\nname: failing\ndisturbance:\n  kind: f1\nsimulation:\n  duration_s: 2\n"
                     "controller:\n  variant: auxiliary\ngrid:\n  disturbance.f1.amplitude_mps2: [0.005, 0.004, 1.0e+306]\n")
    specs = load_study(study)
    out = tmp_path / "out"
    outcomes = run_sweep(specs, out, jobs=1)
    assert [oc.status for oc in outcomes] == ["complete", "complete", "failed"]
    write_index(specs, outcomes, out)
    sweep_report.render_sweep_report(out, tmp_path / "sweep.html")
    html = (tmp_path / "sweep.html").read_text()
    assert "3 (2 completed, 1 failed or incomplete)" in html
    assert drawn == [(["amplitude_mps2-0.005", "amplitude_mps2-0.004"], 1)]
    runs, _ = sweep_report.load_sweep(out)
    ok = [r for r in runs if r.ok]
    fig = real(ok, "disturbance.f1.amplitude_mps2", left_out=1)
    assert fig._suptitle.get_text() == "Metrics against disturbance.f1.amplitude_mps2 (2 runs; 1 failed or incomplete left out)"
    median = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "median"][0]
    assert np.allclose(sorted(median.get_ydata()), sorted(r.metrics["centre_rms_m"] for r in ok))


def test_sweep_report_takes_the_window_asked_for(sweep_file, tmp_path, cli):
    # --window was accepted for a sweep directory and ignored: the metrics were the index's
    from tsnr_cli.analysis.metrics import summary
    from tsnr_cli.io.results import load_result
    from tsnr_cli.report.sweep import load_sweep

    specs = load_study(sweep_file())
    out = tmp_path / "rep"
    write_index(specs, run_sweep(specs, out, jobs=1), out)
    runs, _ = load_sweep(out)
    half = {r.path: summary(load_result(r.path), 0.5)["centre_rms_m"] for r in runs}
    assert all(half[r.path] != r.metrics["centre_rms_m"] for r in runs)  # the index's are of 0.3
    worst = max(runs, key=lambda r: half[r.path])
    code, _, err = cli("report", out, "-o", tmp_path / "half.html", "--window", "0.5")
    assert code == 0, err
    html = (tmp_path / "half.html").read_text()
    table = html[html.index('data-table="worst"'):]
    assert f">{half[worst.path]:.4g}<" in table and "the last 50% of each run" in html
    code, _, err = cli("report", out, "-o", tmp_path / "none.html", "--window", "0")
    assert code == 2 and "0 < window <= 1" in err
    code, _, err = cli("report", out, "-o", tmp_path / "none.html", "--baseline", "a.h5")  # was ignored
    assert code == 2 and "--baseline a.h5: a sweep report has no baseline" in err


def test_sweep_report_is_computed_from_the_stored_runs(sweep_file, tmp_path, cli):
    specs = load_study(sweep_file())
    out = tmp_path / "rep"
    outcomes = run_sweep(specs, out, jobs=1)
    write_index(specs, outcomes, out)
    code, stdout, err = cli("report", out, "-o", tmp_path / "sweep.html", "--pdf")
    assert code == 0, err
    html = (tmp_path / "sweep.html").read_text()
    # one axis figure per varying parameter (seed indexes the draws) plus the solver times
    for axis in ("disturbance.kind", "formation.initial_positions_m.3.0", "disturbance.f1.amplitude_mps2"):
        assert f"Metrics against {axis}" in html
    assert 'data-figure="solver-time"' in html and "8 (8 completed" in html
    # the PDF's figure pages are numbered and titled as the HTML's figures (they had captions only)
    from pypdf import PdfReader

    text = " ".join(p.extract_text() for p in PdfReader(tmp_path / "sweep.pdf").pages)
    n = html.count("<figcaption><strong>Figure ")
    assert [int(k) for k in re.findall(r"Figure (\d+)\. (?:Metrics against|Solver time across)", text)] == list(range(1, n + 1))
    # each caption says what its figure drew (the draws are shared by the two kinds: 2 runs a value)
    def caption(axis):
        fig = html[html.index(f"Metrics against {axis}."):]
        return fig[:fig.index("</figcaption>")]

    assert "band over the 2 runs that share each value" in caption("formation.initial_positions_m.3.0")
    assert "band over the 4 runs that share each value" in caption("disturbance.kind")
    from tsnr_cli.report.sweep import axis_figure, load_sweep

    runs, axes = load_sweep(out)
    fig = axis_figure(runs, "disturbance.kind")
    median_line = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "median"][0]
    expect = [np.median([r.metrics["centre_rms_m"] for r in runs if r.axes["disturbance.kind"] == k]) for k in ("f1", "f2")]
    assert np.allclose(median_line.get_ydata(), expect)
    # the worst-runs table: the worst stored run first, its numbers from its own metrics
    worst = max(runs, key=lambda r: r.metrics["centre_rms_m"])
    table = html[html.index('data-table="worst"'):]

    def row_at(r):
        return table.index(f">{r.row.get('label') or r.row['run']}</a>")

    assert row_at(worst) < min(row_at(r) for r in runs if r is not worst)
    assert f"{worst.metrics['centre_rms_m']:.4g}" in table and "disturbance.<wbr>f1.<wbr>amplitude_mps2" in table
    pdf = tmp_path / "sweep.pdf"
    if shutil.which("pdftotext"):  # the PDF carries the summary and the table before the figures
        pages = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], check=True, capture_output=True,
                               text=True).stdout.split("\f")[:-1]
        assert len(pages) == 2 + html.count("data-figure=")
        assert "8 (8 completed, 0 failed or incomplete)" in pages[0] and "page 1" in pages[0]
        assert "Worst runs" in pages[1] and (worst.row.get("label") or worst.row["run"]) in pages[1]
        assert "Metrics against disturbance.kind" in pages[2] and "Solver time" in pages[-1]
        # each figure page carries the HTML's caption (the PDF had none)
        flat = [" ".join(page.split()) for page in pages]
        assert "band over the 4 runs that share each value" in flat[2]
        assert "Every per-agent solve of every run" in flat[-1]
    else:
        assert pdf.stat().st_size > 1000
    code, _, err = cli("report", tmp_path, "-o", tmp_path / "x.html")
    assert code == 2 and "no index.csv" in err


def test_an_unknown_cluster_is_refused_before_any_work(configs_dir, cli):
    """--cluster lokal said Dask was missing (it was installed or not), after a progress bar."""
    for args in (["sweep", configs_dir / "sweeps/seeds_f1.yaml"], ["audit", "--quick"]):
        code, out, err = cli(*args, "--cluster", "lokal")
        assert code == 2 and out == "" and err.strip() == (
            "tsnr: error: --cluster 'lokal': only 'local' is built in; start other clusters yourself and pass "
            "--scheduler (valid example: --cluster local)")


def test_a_cluster_and_a_scheduler_together_are_refused_before_any_work(configs_dir, cli):
    """The scheduler won, silently, and its address failed after a 20-s timeout."""
    code, out, err = cli("sweep", configs_dir / "sweeps/seeds_f1.yaml", "--cluster", "local", "--scheduler",
                         "tcp://127.0.0.1:1")
    assert code == 2 and out == "" and err.strip() == (
        "tsnr: error: --cluster local and --scheduler tcp://127.0.0.1:1: one or the other (valid example: "
        "--cluster local --jobs 4, or --scheduler tcp://10.0.0.5:8786)")


def test_the_axis_caption_says_what_the_figure_drew():
    from tsnr_cli.report.sweep import SweepRun, axis_caption, axis_figure

    def runs(values):
        return [SweepRun({}, {"a": v}, {"centre_rms_m": 1.0 + i, "formation_rms_m": 1.0, "min_distance_m": 1.0,
                                        "fallback_share": 0.0}, Path(f"r{i}.h5"), True) for i, v in enumerate(values)]

    many = runs([0.1 * i for i in range(8)])
    assert axis_caption(many, "a") == ("Each dot is one run; every run has its own value of the axis, "
                                       "so there is no median or band.")
    assert not any(ln.get_label() == "median" for ln in axis_figure(many, "a").axes[0].get_lines())
    shared = runs([0.1 * (i % 7) for i in range(14)])
    assert "the axis takes 7 distinct values, more than 6 to group by" in axis_caption(shared, "a")
    assert axis_caption(runs([1, 2, 3]), "a").startswith("One run per value")
    assert axis_caption(runs([1, 2, 2, 3, 3]), "a").startswith("Median (line) and 5-95 % band over the 1-2 runs")


def test_runs_copied_from_the_run_store_are_counted_and_indexed_as_copies(sweep_file, tmp_path, cli, monkeypatch):
    """A second sweep of the same physics into a new directory copies every run from the
    store: it says so, and each index row names the file it copies (they were counted as
    computed)."""
    path = sweep_file()
    monkeypatch.setenv("TSNR_STORE", str(tmp_path / "store"))
    code, out, _ = cli("sweep", path, "-q", "--out", tmp_path / "a")
    assert code == 0 and "8 runs: 8 computed, 0 copied, 0 reused, 0 failed" in out, out
    code, out, _ = cli("sweep", path, "-q", "--out", tmp_path / "b")
    assert code == 0 and "8 runs: 0 computed, 8 copied, 0 reused, 0 failed" in out, out
    first = (tmp_path / "a" / "index.csv").read_text()
    with open(tmp_path / "a" / "index.csv") as fh:
        computed = list(csv.DictReader(fh))
    assert [row["copy_of"] for row in computed] == [""] * 8
    with open(tmp_path / "b" / "index.csv") as fh:
        rows = list(csv.DictReader(fh))
    # each copy names the file it was computed as, relative to its own directory (the bare
    # name, the same as the row's own file, did not say it was another directory's)
    assert [(row["status"], row["copy_of"]) for row in rows] == [("complete", f"../a/{row['file']}")
                                                                  for row in computed]
    for row in rows:
        assert np.array_equal(load_result(tmp_path / "b" / row["file"])["state"],
                              load_result(tmp_path / "b" / row["copy_of"])["state"])
    # a rerun reuses every file and writes the same index (it said 'reused' and lost copy_of)
    again = (tmp_path / "b" / "index.csv").read_text()
    code, out, _ = cli("sweep", path, "-q", "--out", tmp_path / "b")
    assert code == 0 and "8 runs: 0 computed, 0 copied, 8 reused, 0 failed" in out
    assert (tmp_path / "b" / "index.csv").read_text() == again
    code, out, _ = cli("sweep", path, "-q", "--out", tmp_path / "a")
    assert (tmp_path / "a" / "index.csv").read_text() == first


def test_a_sweep_of_one_run_counts_it_in_the_singular(configs_dir, tmp_path, cli, monkeypatch):
    monkeypatch.setenv("TSNR_STORE", str(tmp_path / "store"))
    code, out, _ = cli("sweep", configs_dir / "f1.yaml", "-q", "--out", tmp_path / "one", "--set",
                       "simulation.duration_s=0.2", "--set", "simulation.plant=discrete")
    assert code == 0 and out.startswith("1 run: 1 computed, 0 copied, 0 reused, 0 failed; index "), out


def test_report_of_a_sweep_that_did_not_end_says_how_to_finish_it(tmp_path, cli):
    half = tmp_path / "half"
    half.mkdir()
    (half / "run-0.h5").write_bytes(b"")   # a run the sweep had started; it writes index.csv at its end
    code, _, err = cli("report", half)
    assert code == 2 and "no index.csv, which a sweep writes when it ends: this one did not end" in err
    assert f"tsnr report {half}/*.h5" in err


def test_a_reader_that_goes_away_ends_the_output_quietly(configs_dir, tmp_path):
    import subprocess
    import sys

    path = tmp_path / "r.h5"
    subprocess.run([sys.executable, "-m", "tsnr_cli.cli", "run", configs_dir / "f1.yaml", "-q", "-o", path, "--set",
                    "simulation.duration_s=0.5", "--set", "simulation.plant=discrete"], check=True, capture_output=True)
    # `tsnr show A A A ... | head -1`: it said 'output: cannot be written (Broken pipe)' with exit 3
    show = subprocess.Popen([sys.executable, "-m", "tsnr_cli.cli", "show", *[path] * 400], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    show.stdout.readline()
    show.stdout.close()
    with show.stderr:
        err = show.stderr.read().decode()
    assert show.wait(timeout=60) == 141 and err == "", err
