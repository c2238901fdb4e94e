"""`tsnr report` documents from real stored runs: HTML in headless Chromium, PDF pages, GIF.

Three short runs are simulated once per session (auxiliary variant, ~1-3 s each): two on
the discrete plant that differ only in the disturbance, one on the net plant. The
browser and PDF checks need the `chromium` and `pdftoppm` binaries (Debian packages
chromium and poppler-utils) and are skipped with that reason when they are absent.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tsnr_cli.errors import ResultFileError
from tsnr_cli.report import animate, render_report
from tsnr_cli.report.animation import frame_indices
from tsnr_cli.report.document import FIGURES

REPO = Path(__file__).resolve().parents[2]
PDFTOPPM = shutil.which("pdftoppm")
PDFTOTEXT = shutil.which("pdftotext")
SHORT = ["simulation.duration_s=5", "controller.variant=auxiliary", "simulation.plant=discrete",
         "output.record_prediction=false"]


def _run(config: str, sets: list[str], path: Path) -> Path:
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute

    (spec,) = load_study(REPO / "configs" / config, sets)
    return execute(spec, path)


@pytest.fixture(scope="session")
def stored(tmp_path_factory):
    """Result files: f1 and f2 on the discrete plant (5 s), f3 on the net plant (2 s)."""
    d = tmp_path_factory.mktemp("runs")
    return {
        "f1": _run("f1.yaml", SHORT, d / "f1.h5"),
        "f2": _run("f2.yaml", SHORT, d / "f2.h5"),
        "net": _run("f3.yaml", ["simulation.duration_s=2", "controller.variant=auxiliary", "simulation.plant=net",
                                "net.record_every=5", "output.record_prediction=false"], d / "net.h5"),
    }


@pytest.fixture(scope="session")
def comparison(stored, tmp_path_factory):
    """An HTML comparison of the two discrete runs, baseline f2 by file name."""
    out = tmp_path_factory.mktemp("report") / "compare.html"
    return render_report([stored["f1"], stored["f2"]], out, baseline="f2.h5")


def test_comparison_labels_come_from_the_config_diff(comparison):
    assert [r["label"] for r in comparison["runs"]] == ["disturbance=f1", "disturbance=f2"]
    assert comparison["baseline"] == "disturbance=f2"
    assert comparison["pdf"] is None and comparison["written"] == [comparison["html"]]
    html = comparison["html"].read_text()
    assert "disturbance.kind" in html  # the differences table
    # no network: nothing is fetched from anywhere
    assert "http://" not in html.replace("http://www.w3.org", "") and "https://" not in html
    assert "<script" not in html


def test_missing_groups_are_skipped_and_said_so(comparison):
    skipped = {s["title"]: s["reason"] for s in comparison["skipped"]}
    assert "net node data" in skipped["Tethered net snapshots"]
    assert "net data" in skipped["Towing cable tensions and net energy"]
    assert "observer.a_psi" in skipped["Observer sensitivity to A_ψ = γ I"]
    html = comparison["html"].read_text()
    for title, reason in skipped.items():
        assert reason in html
    keys = [f["key"] for f in comparison["figures"]]
    assert "net-snapshots" not in keys and "safety" in keys and "centre-error" in keys


def test_html_renders_in_headless_chromium(comparison, tmp_path, chromium):
    page, requests = chromium.open(comparison["html"].as_uri())
    widths = page.evaluate("[...document.images].map(i => i.complete ? i.naturalWidth : 0)")
    figures = page.evaluate("[...document.querySelectorAll('figure[data-figure]')].map(f => f.dataset.figure)")
    tables = page.evaluate("[...document.querySelectorAll('table[data-table]')].map(t => t.dataset.table)")
    best = page.evaluate("[...document.querySelectorAll('td.best')].map(td => td.dataset.col)")
    details = page.evaluate("document.querySelectorAll('details > pre').length")
    page.screenshot(path=str(tmp_path / "desktop.png"), full_page=True)
    phone, _ = chromium.open(comparison["html"].as_uri(), 390, 844)
    overflow = phone.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    img_fit = phone.evaluate("[...document.images].every(i => i.getBoundingClientRect().width <= window.innerWidth)")
    assert requests == []
    assert len(widths) == len(comparison["figures"]) and all(w > 0 for w in widths)
    assert figures == [f["key"] for f in comparison["figures"]]
    assert tables == [t["key"] for t in comparison["tables"]] == ["differences", "accuracy", "safety", "effort"]
    assert "centre_rms_m" in best or "formation_rms_m" in best
    assert details == 2
    assert overflow <= 0 and img_fit  # readable on a phone: no sideways scrolling of the page


@pytest.mark.skipif(PDFTOPPM is None or PDFTOTEXT is None,
                    reason="PDF check needs pdftoppm and pdftotext (Debian package poppler-utils)")
def test_pdf_pages_carry_every_figure(stored, tmp_path, monkeypatch):
    from PIL import Image

    import tsnr_cli.sim.loop as simulate

    def forbidden(*args, **kwargs):
        raise AssertionError("a report must never simulate")

    # a report reads files only
    monkeypatch.setattr(simulate, "run_loop", forbidden)
    monkeypatch.setattr(simulate, "build_scenario", forbidden)
    out = render_report([stored["net"]], tmp_path / "net.html", pdf=True, title="net run report")
    assert out["runs"][0]["label"] == "f3" and out["baseline"] is None
    pdf = out["pdf"]
    assert pdf == tmp_path / "net.pdf" and pdf.exists() and out["written"] == [out["html"], pdf]
    keys = [f["key"] for f in out["figures"]]
    assert {"net-snapshots", "net-tension", "disturbance-estimate"} <= set(keys)
    subprocess.run([PDFTOPPM, "-r", "30", "-png", str(pdf), str(tmp_path / "page")], check=True, capture_output=True)
    pages = sorted(tmp_path.glob("page-*.png"))
    # title page, the table page(s), one page per figure, provenance
    assert len(pages) == out["pages"]
    assert len(pages) >= 2 + len(keys) + 1
    texts = []
    for n in range(1, len(pages) + 1):
        res = subprocess.run([PDFTOTEXT, "-f", str(n), "-l", str(n), "-layout", str(pdf), "-"], check=True,
                             capture_output=True, text=True)
        texts.append(res.stdout)
    assert "net run report" in texts[0] and "page 1" in texts[0]
    for fig in out["figures"]:
        on = [k for k, t in enumerate(texts) if f"Figure {fig['number']}. {fig['title']}" in t]
        assert len(on) == 1, f"figure {fig['number']} ({fig['title']}) not on exactly one page"
        k = on[0]
        assert f"page {k + 1}" in texts[k]
        ink = np.asarray(Image.open(pages[k]).convert("L")) < 200
        assert ink.mean() > 0.01, f"page {k + 1} carries almost nothing"
        # axis labels with units are text in the PDF: vector graphics, not a pasted image
        assert any(unit in texts[k] for unit in ("[s]", "[m]", "[ms]", "[N]")), texts[k]
    assert any("Tracking accuracy" in t for t in texts[1:3])
    # the provenance page names the command that prints a run's resolved config
    assert "`tsnr show FILE --config`" in " ".join(texts[-1].split()), texts[-1]


def test_animation_of_the_net(stored, tmp_path):
    from PIL import Image

    gif = animate(stored["net"], tmp_path / "net.gif", fps=10)
    with Image.open(gif) as im:
        n_frames = im.n_frames
        size = im.size
    from tsnr_cli.io.results import load_result

    res = load_result(stored["net"])
    stored_frames = res["net/node_position"].shape[0] + 1  # + the initial net
    assert n_frames == len(frame_indices(stored_frames, 300))
    assert size == (720, 640)
    # --max-frames strides the stored samples; progress hears of every frame
    calls = []
    short = animate(stored["net"], tmp_path / "short.gif", max_frames=2, progress=lambda *a: calls.append(a))
    want = len(frame_indices(stored_frames, 2))
    with Image.open(short) as im:
        assert im.n_frames == want < n_frames
    assert calls == [(k, want) for k in range(1, want + 1)]
    with pytest.raises(ResultFileError, match="no net data"):
        animate(stored["f1"], tmp_path / "x.gif")


def test_max_frames_is_a_bound_the_first_and_last_snapshot_kept(stored, cli, tmp_path):
    """--max-frames N wrote N + 1 frames when the stored samples did not fit (5 -> 6, 1 -> 2)."""
    from PIL import Image

    for n_stored in range(1, 60):
        for max_frames in range(1, 70):
            idx = frame_indices(n_stored, max_frames)
            assert 1 <= len(idx) <= max_frames and np.all(np.diff(idx) > 0), (n_stored, max_frames, idx)
            assert idx[0] >= 0 and idx[-1] == n_stored - 1, (n_stored, max_frames, idx)
            if max_frames >= 2:
                assert idx[0] == 0, (n_stored, max_frames, idx)
            if n_stored <= max_frames:
                assert len(idx) == n_stored
            elif max_frames >= 2:  # evenly strided: one stride throughout, the last gap no longer than it
                gaps = np.diff(idx)
                assert np.all(gaps[:-1] == gaps[0]) and gaps[-1] <= gaps[0], (n_stored, max_frames, idx)
    assert list(frame_indices(101, 5)) == [0, 25, 50, 75, 100] and list(frame_indices(101, 1)) == [100]
    # the net run stores 5 snapshots: 1 and 2 frames asked for gave 2 and 3
    for max_frames in (1, 2, 3):
        gif = tmp_path / f"max{max_frames}.gif"
        code, _, err = cli("animate", stored["net"], "--max-frames", max_frames, "-o", gif, "-q")
        assert code == 0, err
        with Image.open(gif) as im:
            assert im.n_frames == max_frames, (max_frames, im.n_frames)


def test_animation_of_an_incomplete_run_says_so(stored, tmp_path, monkeypatch):
    """Every frame of an interrupted (or killed) run's animation is titled as the report
    marks the run: it said only 'f3: net and spacecraft, t = 1.0 s'."""
    from matplotlib.animation import PillowWriter

    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute
    from tsnr_cli.sim import loop

    run_loop, asked = loop._run_loop, []

    def stop_after_10(sc, sink, progress, should_stop):
        return run_loop(sc, sink, progress, lambda: asked.append(1) or len(asked) > 10)

    monkeypatch.setattr(loop, "_run_loop", stop_after_10)
    (spec,) = load_study(REPO / "configs" / "f3.yaml", ["simulation.duration_s=2", "controller.variant=auxiliary",
                                                        "net.record_every=5", "output.record_prediction=false"])
    with pytest.raises(KeyboardInterrupt):
        execute(spec, tmp_path / "stopped.h5")
    titles, grab = [], PillowWriter.grab_frame

    def grab_frame(self, **kw):
        titles.append(self.fig.axes[0].get_title())
        return grab(self, **kw)

    monkeypatch.setattr(PillowWriter, "grab_frame", grab_frame)
    animate(tmp_path / "stopped.h5", tmp_path / "stopped.gif")
    assert titles and all(t.endswith("(incomplete: interrupted after 10 steps)") for t in titles), titles
    assert titles[-1].startswith("f3: net and spacecraft, t = 1.0 s")
    titles.clear()
    animate(stored["net"], tmp_path / "complete.gif")
    assert titles and not any("incomplete" in t for t in titles), titles


def test_a_run_stopped_after_its_initial_sample_still_reports(tmp_path, monkeypatch):
    # interrupted before its first step: every figure with nothing to draw, and no warning
    # (the fallback panel set equal x limits, which matplotlib warns about; warnings are errors here)
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute
    from tsnr_cli.io.results import load_result
    from tsnr_cli.sim import loop

    run_loop = loop._run_loop
    monkeypatch.setattr(loop, "_run_loop", lambda sc, sink, progress, should_stop: run_loop(sc, sink, progress, lambda: True))
    (spec,) = load_study(REPO / "configs" / "f2.yaml", ["simulation.duration_s=5", "simulation.plant=discrete"])
    with pytest.raises(KeyboardInterrupt):
        execute(spec, tmp_path / "zero.h5")
    assert load_result(tmp_path / "zero.h5").n_steps == 0
    render_report([tmp_path / "zero.h5"], tmp_path / "zero.html", pdf=True)
    assert (tmp_path / "zero.html").stat().st_size > 0 and (tmp_path / "zero.pdf").stat().st_size > 0


def test_figure_registry_names_paper_figures():
    papers = {spec.key: spec.paper for spec in FIGURES}
    assert papers["trajectories"] == "figs 3, 14" and papers["net-snapshots"] == "fig 4"
    assert papers["centre-error"].startswith("fig 5") and papers["gamma-sensitivity"] == "fig 10"


@pytest.mark.skipif(PDFTOTEXT is None, reason="PDF check needs pdftotext (Debian package poppler-utils)")
@pytest.mark.skipif(PDFTOTEXT is None, reason="needs pdftotext (Debian package poppler-utils)")
def test_a_document_given_claims_heads_with_them_in_html_and_pdf(stored, tmp_path):
    from tsnr_cli.analysis.claims import Verdict

    claims = [Verdict(4, "embedding helps", "ratio 0.999", "ratio < 1", True, 0.999, [], "a ratio near 1"),
              Verdict(5, "delay hurts little", "ratio 1.3", "ratio <= 1.25", False, 1.3, [])]
    out = render_report([stored["f1"]], tmp_path / "d.html", pdf=True, claims=claims)
    html = out["html"].read_text()
    section = html[html.index('<section id="claims">'):html.index("</section>", html.index('<section id="claims">'))]
    assert section.index('data-claim="4"') < section.index('data-claim="5"')
    assert "verdict-yes" in section and "verdict-no" in section and "fragile, read as undecided: a ratio near 1" in section
    assert html.index('<section id="claims">') < html.index('<section id="runs">')
    pages = subprocess.run([PDFTOTEXT, "-layout", str(out["pdf"]), "-"], check=True, capture_output=True,
                           text=True).stdout.split("\f")
    flat = " ".join(pages[1].split())
    assert "The paper's claims (4, 5)" in flat and "NOT reproduced" in flat and "ratio <= 1.25" in flat
    # a document without claims has no such section
    assert 'id="claims"' not in render_report([stored["f1"]], tmp_path / "n.html")["html"].read_text()


def test_reproduce_summary_pdf_carries_every_verdict(tmp_path):
    from tsnr_cli.analysis.claims import Verdict
    from tsnr_cli.report.reproduce import _summary_pdf

    verdicts = [Verdict(n, f"claim text {n}", f"measured {n}", f"threshold {n}", n % 3 == 0, 0.0, [],
                        "a ratio near its threshold" if n == 6 else "") for n in range(1, 8)]
    change = "claim 2 reproduced in the baseline and now does not reproduce (measured 2)"
    pdf = _summary_pdf(verdicts, [change], [], "quick", tmp_path / "summary.pdf")
    text = subprocess.run([PDFTOTEXT, "-layout", str(pdf), "-"], check=True, capture_output=True, text=True).stdout
    first, rest = text.split("\f", 1)
    # claim 6 holds but is fragile: undecided, not counted as reproduced
    assert "the paper's claims" in first and change in first
    assert "1 of 7 claims reproduce, 1 undecided (fragile), 5 not reproduced" in " ".join(first.split())
    assert "claim (paper)" in rest and "run" not in rest.split()
    for v in verdicts:
        block = rest[rest.index(f"{v.number}. claim text {v.number}"):]
        assert f"measured {v.number}" in block and f"threshold {v.number}" in block
    flat = " ".join(rest.split())
    # the fragile verdict's cell wraps: its two lines come out apart
    assert flat.count("NOT reproduced") == 5 and "reproduced; fragile, read as" in flat
    assert "undecided: a ratio near its threshold" in flat


def test_output_paths_a_directory_or_refused_before_any_work(stored, cli, tmp_path):
    """--out DIR puts the document in it (as `tsnr run --out DIR` does); an --out under a
    file or of another kind is refused in one line before anything is drawn (it was a
    traceback after every figure), and so is a sweep's --out that is a file."""
    out_dir = tmp_path / "docs"
    out_dir.mkdir()
    code, stdout, _ = cli("report", stored["f1"], "--out", out_dir)
    assert code == 0 and (out_dir / "f1.html").is_file() and stdout.strip() == str(out_dir / "f1.html")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for args, fragment in ((["report", stored["f1"], "--out", blocker / "x.html"], "is a file, not a directory"),
                           (["report", stored["f1"], "--out", tmp_path / "x.pdf"], "not a .html or .htm file"),
                           (["animate", stored["net"], "--out", tmp_path / "x.png"], "not a .gif or .mp4 file"),
                           (["sweep", REPO / "configs/sweeps/seeds_f1.yaml", "--out", blocker, "-q"],
                            "a file, not a directory"),
                           # the same rule for a run's file: x.txt made a directory x.txt
                           (["run", REPO / "configs/f1.yaml", "--out", tmp_path / "x.txt"], "not a .h5 or .hdf5 file"),
                           (["run", REPO / "configs/f1.yaml", "--out", blocker / "x.h5"], "is a file, not a directory")):
        code, _, stderr = cli(*args)
        assert code == 2 and fragment in stderr and len(stderr.strip().splitlines()) == 1, (args, stderr)
    assert not (tmp_path / "x.pdf").exists() and not (tmp_path / "x.txt").exists()
    # a file animate refuses gets its one line and nothing before it (a started progress bar left a blank line)
    import sys

    proc = subprocess.run([sys.executable, "-m", "tsnr_cli.cli", "animate", str(stored["f1"]), "--out",
                           str(tmp_path / "f1.gif")], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.startswith("tsnr: error: ") and "net" in proc.stderr, proc.stderr
    assert proc.stdout == "", repr(proc.stdout)


def test_a_report_refuses_what_it_would_ignore_or_label_twice(stored, cli, tmp_path):
    """--baseline of a one-run report was accepted and ignored; a file given twice was
    compared with itself, both rows labelled alike."""
    code, _, err = cli("report", stored["f1"], "--baseline", "nosuch", "--out", tmp_path / "a.html")
    assert code == 2 and "a report of one run has no ratios to a baseline" in err and not (tmp_path / "a.html").exists()
    code, _, err = cli("report", stored["f1"], stored["f1"], "--out", tmp_path / "b.html")
    assert code == 2 and "given twice" in err and err.count("\n") == 1


@pytest.fixture
def no_step_net_run(configs_dir, tmp_path, monkeypatch):
    """A net run stopped after its initial sample, before its first step (Ctrl-C while the
    kernels load leaves one)."""
    import tsnr_cli.sim.loop as loop
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute

    real, calls = loop._neighbour_trajs, []

    def stop_at_the_first_step(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:   # the first call is the warm-up's
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(loop, "_neighbour_trajs", stop_at_the_first_step)
    path = tmp_path / "stopped.h5"
    with pytest.raises(KeyboardInterrupt):
        execute(load_study(configs_dir / "f3.yaml", {"simulation.duration_s": 1.0})[0], path)
    monkeypatch.undo()
    return path


def test_a_run_stopped_before_its_first_step_reports_without_a_traceback(no_step_net_run, stored, tmp_path, cli):
    from tsnr_cli.analysis.metrics import summary
    from tsnr_cli.io.results import load_result
    from tsnr_cli.report.document import NO_STEPS

    res = load_result(no_step_net_run)
    assert res.n_steps == 0 and not res.complete
    # the initial sample's error read as a steady-state RMS in index.csv and show --json
    s = summary(res)
    assert s["steps"] == 0 and all(np.all(np.isnan(v)) for k, v in s.items() if k not in ("complete", "steps"))
    out = render_report([no_step_net_run], tmp_path / "one.html", pdf=True)   # IndexError in the tension figure
    assert out["figures"] == [] and {x["reason"] for x in out["skipped"]} >= {NO_STEPS}
    both = render_report([stored["net"], no_step_net_run], tmp_path / "two.html")
    assert "net-tension" in [f["key"] for f in both["figures"]]
    code, text, _ = cli("show", no_step_net_run, "--json")
    assert code == 0 and '"centre_rms_m": null' in text
