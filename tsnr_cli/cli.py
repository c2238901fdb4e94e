"""The `tsnr` command line. Heavy imports (CasADi, matplotlib, h5py) happen inside commands."""

from __future__ import annotations

import functools
import gc
import sys
from pathlib import Path
from typing import List, Optional

import typer
from typer.core import TyperGroup

from tsnr_cli.errors import TsnrError
from tsnr_cli.io.paths import output_file

#: click's UsageError (bad option value, unknown option, missing argument): typer vendors
#: click privately, and its public BadParameter derives from it
_USAGE_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


def usage_error_line(exc) -> str:
    """One line for a command-line usage error: click's message, a valid example when the
    option has a range, and where the options are listed (click's own form is four lines
    with the usage, or a box)."""
    message = exc.format_message().rstrip(".")
    param, ctx = getattr(exc, "param", None), exc.ctx
    lo = getattr(param, "min", None)  # typer's bound (click's IntRange keeps it on the type)
    if lo is None:
        lo = getattr(getattr(param, "type", None), "min", None)
    if lo is not None and getattr(param, "opts", None):
        default = param.default if isinstance(param.default, int) and param.default >= lo else lo
        message += f", e.g. {param.opts[0]} {default}"
    if ctx is not None:
        message += f" (see `{ctx.command_path} --help`)"
    return message


class _Group(TyperGroup):
    """tsnr's command group: usage errors as one line on stderr, exit status 2, like every
    other bad input (help shown for no arguments stays as it is)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _USAGE_ERROR as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":
                exc.show()
            else:
                typer.echo(f"tsnr: error: {usage_error_line(exc)}", err=True)
            sys.exit(exc.exit_code)
        except typer.TyperException as exc:  # click's other errors (unreadable file arguments ...)
            typer.echo(f"tsnr: error: {exc.format_message()}", err=True)
            sys.exit(getattr(exc, "exit_code", 1))
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        # without standalone mode click returns the exit code of a typer.Exit, else the
        # command's own value (None for every tsnr command)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=_Group,
    name="tsnr",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Reproduce and extend observer-embedded distributed Lyapunov MPC for tethered space net robots.",
)

SET_HELP = "Override a config value, dotted.key=value (value parsed as YAML); repeatable."


def _flag(*decls: str, **kw):
    """An off-by-default flag: it takes no value, so its help shows none (typer's "<bool>"
    after it read as if it did)."""
    return typer.Option(False, *decls, metavar="", **kw)


def _warn(specs) -> None:
    """Each distinct config warning once, one line on stderr (the API warns the same texts)."""
    from tsnr_cli.config.loading import distinct_warnings

    for note in distinct_warnings(specs):
        typer.echo(f"tsnr: warning: {note}", err=True)


def version_text() -> str:
    """The lines of ``tsnr --version``: the version and commit (:mod:`tsnr_cli.about`) and
    the kernel cache (:mod:`tsnr_cli.kernel_compile`, a layer above ``about``)."""
    from tsnr_cli.about import __version__, source_commit
    from tsnr_cli.kernel_compile import FIRST_COMPILE_S, cache_status

    commit = source_commit()
    missing, total, where = cache_status()
    if not missing:
        kernels = f"compiled kernels: cached for this install ({total} of {total}, {where})"
    else:
        kernels = (f"compiled kernels: {total - len(missing)} of {total} cached ({where}); not cached: "
                   f"{', '.join(missing)}; the first run that needs them compiles them once (a net run usually "
                   f"{FIRST_COMPILE_S[0]}-{FIRST_COMPILE_S[1]} s), or `tsnr warmup` now")
    return "\n".join([f"tsnr {__version__}", f"git commit: {commit or 'unknown (not built from a git checkout)'}",
                      kernels])


def _print_version(value: bool) -> None:
    if value:
        typer.echo(version_text())
        raise typer.Exit()


@app.callback()
def _options(version: bool = _flag("--version", is_eager=True, callback=_print_version,
                                          help="Print tsnr's version, its git commit and whether the compiled "
                                               "kernels are cached, then exit")):
    """Reproduce and extend observer-embedded distributed Lyapunov MPC for tethered space net robots."""


def _fail(message: str, code: int = 2) -> None:
    typer.echo(f"tsnr: error: {message}", err=True)
    raise typer.Exit(code)


def handles_errors(fn):
    """Turn TsnrError into one line on stderr with its exit status (2: bad input, 3: a result
    file cannot be written; see tsnr_cli.errors), never a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except TsnrError as exc:
            _fail(str(exc), exc.exit_status)
        except KeyboardInterrupt:
            # every result file is closed as it stood (complete or marked incomplete)
            _fail("interrupted; finished runs are kept, unfinished ones are marked incomplete", code=130)
        except BrokenPipeError:
            # the reader of the output went away (`tsnr show ... | head -1`): as any Unix tool, stop
            # quietly; stdout is pointed at devnull so that Python's flush at exit raises nothing
            import os
            import sys

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise typer.Exit(141)  # 128 + SIGPIPE, what a shell reports for a tool killed by it
        except FileExistsError as exc:  # mkdir of an output directory where a file is
            _fail(f"{exc.filename}: a file, not a directory; give another output directory", code=2)
        except OSError as exc:  # a document or file the system refuses to write (full disk, permissions)
            _fail(f"{exc.filename or 'output'}: cannot be written ({exc.strerror or exc})", code=3)

    return wrapper


@app.command()
@handles_errors
def run(
    config: Path = typer.Argument(..., help="Experiment YAML, e.g. configs/f3.yaml"),
    set_: List[str] = typer.Option([], "--set", help=SET_HELP),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Result file (or directory when the config declares several runs)"),
    force: bool = _flag("--force", help="Overwrite existing result files"),
    quiet: bool = _flag("--quiet", "-q", help="No progress bar"),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Parallel processes for a config with several runs"),
):
    """Run an experiment (every run it declares) and store each result as HDF5."""
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.run import execute, output_path, refuse_existing

    specs = load_study(config, set_)
    _warn(specs)
    multi = len(specs) > 1
    paths = [output_path(s, out, multi) for s in specs]
    if not multi:
        spec, path = specs[0], paths[0]
        refuse_existing(path, force)  # before the progress bar appears
        try:
            if quiet:
                execute(spec, path, force)
            else:
                with _progress(spec) as progress:
                    execute(spec, path, force, progress)
        except KeyboardInterrupt:
            typer.echo(f"tsnr: interrupted; the steps computed so far are in {path} (marked incomplete)", err=True)
            raise typer.Exit(130)
        if not quiet:
            _print_headline(path)
        typer.echo(str(path))
        return
    if not quiet:
        typer.echo(f"{len(specs)} runs from {config} ({jobs} job{'s' if jobs > 1 else ''}):", err=True)

    from tsnr_cli.experiments.launcher import Launcher, launch

    for p in paths:
        refuse_existing(p, force)

    def done(oc):
        if not quiet:
            what = {"failed": f"FAILED {oc.error}", "copied": f"copy of {oc.copy_of}"}.get(oc.kind, "done")
            typer.echo(f"  {what}: {oc.path}", err=True)

    with Launcher(min(jobs, len(specs))) as launcher:
        results = launch(specs, paths, launcher, on_done=done)
    for oc in results:
        typer.echo(str(oc.path))
    failed = [oc for oc in results if oc.error]
    if failed:
        _fail(f"{len(failed)} of {len(results)} runs failed; first: {failed[0].path}: {failed[0].error}", code=1)


def _progress_console():
    """Where progress bars draw: standard error, so that standard output holds only what a
    command produces (``path=$(tsnr run ...)`` got the bar's last line before the path)."""
    from rich.console import Console

    return Console(stderr=True)


class _progress:
    """A rich progress bar over control steps showing simulated time, rate and ETA. It
    starts at the call for step 0 (the run's file created), so that a run refused before
    (a held lock, a directory that cannot be written) prints its one line and no bar."""

    def __init__(self, spec):
        self.spec = spec
        self.bar = None

    def __enter__(self):
        return self

    def _start(self):
        import time

        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        from tsnr_cli.kernel_compile import cache_status, first_compile_hint

        self.dt = self.spec.config.simulation.dt_s
        self.bar = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("t = {task.fields[sim_t]:7.1f} s"), TextColumn("{task.fields[rate]:6.0f} steps/s"),
            TimeRemainingColumn(), transient=False, console=_progress_console(),
        )
        self.bar.__enter__()
        # the first step loads (on a fresh install: compiles) the numba kernels
        doing = first_compile_hint() if cache_status()[0] else "loading kernels"
        self.task = self.bar.add_task(f"{self.spec.name}: {doing}", total=None, sim_t=0.0, rate=0.0)
        self.time = time
        self.t0 = time.perf_counter()

    def __call__(self, k, total):
        if self.bar is None:
            self._start()
        if k == 0:
            return
        if k == 1:
            self.t0 = self.time.perf_counter()  # rate and ETA without the one-off loading
            self.bar.update(self.task, description=self.spec.name, completed=k, total=total)
        if k % 10 and k != total:
            return
        elapsed = max(self.time.perf_counter() - self.t0, 1e-9)
        self.bar.update(self.task, completed=k, total=total, sim_t=k * self.dt, rate=(k - 1) / elapsed)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False


def _print_headline(path: Path) -> None:
    from tsnr_cli.analysis.metrics import SUMMARY_KEYS, summary
    from tsnr_cli.io.results import load_result

    s = summary(load_result(path, SUMMARY_KEYS))
    line = (f"centre RMS {s['centre_rms_m']:.4g} m, formation RMS {s['formation_rms_m']:.4g} m, "
            f"distance [{s['min_distance_m']:.3f}, {s['max_distance_m']:.3f}] m")
    if "fallback_count" in s:
        line += f", fallbacks {s['fallback_count']}"
    typer.echo(line, err=True)


@app.command()
def warmup():
    """Compile the numerical kernels now (optional: `pip install .` brings them compiled; after \
an editable install the first run does it otherwise, once)."""
    import time

    from tsnr_cli.kernel_compile import cache_status, warm_up

    start = time.perf_counter()
    missing = cache_status()[0]
    typer.echo("compiling tsnr's kernels with numba (once per install; two processes)..." if missing
               else "every kernel is cached for this install: loading them (nothing to compile)...", err=True)
    warm_up(lambda name: typer.echo(f"  {name}: ready after {time.perf_counter() - start:.1f} s", err=True))
    missing, total, where = cache_status()
    typer.echo(f"{total - len(missing)} of {total} kernels cached in {where}")


@app.command()
@handles_errors
def validate(
    configs: List[Path] = typer.Argument(..., help="One or more experiment YAML files"),
    set_: List[str] = typer.Option([], "--set", help=SET_HELP),
    full: bool = _flag("--full", help="Print the whole resolved config as YAML"),
):
    """Check configs (schema and whole-scenario checks) and summarise the resolved experiments."""
    from tsnr_cli.config.loading import dump_config, load_study
    from tsnr_cli.model.disturbances import design_bound

    status = 0
    for config in configs:
        try:
            specs = load_study(config, set_)
        except TsnrError as exc:  # this file's one line; the files after it are still checked
            typer.echo(f"tsnr: error: {exc}", err=True)
            status = max(status, exc.exit_status)
            continue
        _warn(specs)
        for spec in specs:
            c = spec.config
            emb, con, aux = c.controller.resolved_flags()
            # the auxiliary law optimises nothing: a horizon, embedding and contraction would be no facts of it
            law = (f"the saturated feedback uhat alone, from {aux}" if c.controller.variant == "auxiliary" else
                   f"N={c.controller.horizon}, embedding {c.controller.embedding_mode()}, contraction {con}, "
                   f"uhat from {aux}")
            typer.echo(
                f"{config}: ok  {spec.name}: {c.n_agents} agents, plant {c.simulation.plant}, "
                f"{c.simulation.duration_s:g} s at dt {c.simulation.dt_s:g} s, reference {c.reference.name}, "
                f"disturbance {c.disturbance.kind} (fbar {design_bound(c.disturbance, c.n_agents):.4g} m/s^2), "
                f"controller {c.controller.variant} ({law}), delay {c.communication.delay_steps} steps"
            )
            if full:
                typer.echo(dump_config(c))
    if status:
        raise typer.Exit(status)


@app.command()
def schema():
    """Print the JSON Schema of an experiment config (for editor validation of the YAML)."""
    import json

    from tsnr_cli.config.schema import ExperimentConfig

    sch = ExperimentConfig.model_json_schema()
    sch["properties"]["extends"] = {"type": "string", "description": "Parent config, relative to this file"}
    sch["properties"]["runs"] = {"type": "array", "description": "Several runs: [{name: ..., set: {dotted.key: value}}]"}
    sch["properties"]["grid"] = {"type": "object", "description": "Cartesian product of dotted.key: [values]"}
    sch["properties"]["zip"] = {"type": "object", "description": "Paired values: dotted.key: [values], equal lengths"}
    sch["properties"]["monte_carlo"] = {
        "type": "object", "description": "Seeded draws: {samples, seed, vary_seed, draws: {dotted.key: "
        "{uniform: [lo, hi]} | {normal: [mean, std]} | {integers: [lo, hi]} | {choice: [...]}}}"}
    typer.echo(json.dumps(sch, indent=2))


@app.command()
@handles_errors
def show(
    ctx: typer.Context,
    results: List[Path] = typer.Argument(..., help="Result files (.h5); each one that cannot be read gets its one-line "
                                                   "error on stderr, the others are shown, and the exit status is 2"),
    json_out: bool = _flag("--json", help="Print the metrics as JSON (of the files that could be read)"),
    config_out: bool = _flag("--config", help="Print only the run's stored resolved config (YAML, as `tsnr run` "
                                              "resolved it), to save and run again; of one file"),
    window: float = typer.Option(0.3, help="Steady-state window: the last fraction of the run"),
):
    """Print what each stored run was, whether it completed, and its headline metrics."""
    import json

    from tsnr_cli.analysis.metrics import SUMMARY_KEYS, check_window, summary
    from tsnr_cli.errors import ResultFileError
    from tsnr_cli.io.results import load_result

    if config_out:
        _print_config(results, json_out, ctx.get_parameter_source("window").name != "DEFAULT")
        return
    check_window(window)  # a bad option is refused once, before any file
    out, failed = {}, 0
    for path in results:
        try:
            res = load_result(path, SUMMARY_KEYS)
            s = summary(res, window)
        except ResultFileError as exc:  # this file's one line; the files after it are still shown
            typer.echo(f"tsnr: error: {exc}", err=True)
            failed += 1
            continue
        out[str(path)] = {"name": res.attrs.get("name"), "status": res.attrs.get("status"), **s}
        if not json_out:
            _print_run(path, res, s, window)
    if json_out:
        from tsnr_cli.jsonable import json_ready

        # an undefined metric (never settled, no solve) is null: strict JSON has no NaN
        typer.echo(json.dumps(json_ready(out), indent=2, allow_nan=False))
    if failed:
        raise typer.Exit(2)


def _print_config(results: List[Path], json_out: bool, window_given: bool) -> None:
    """`tsnr show FILE --config`: the file attribute ``config_resolved`` as it is stored (the
    YAML `tsnr run` resolved and ran, every field), and nothing else, so that it can be
    redirected to a file and run again."""
    from tsnr_cli.io.results import load_result

    if len(results) != 1:
        raise TsnrError(f"--config prints the config of one run; give one result file, not {len(results)} "
                        f"(e.g. tsnr show {results[0]} --config > again.yaml)")
    for flag, given in (("--json", json_out), ("--window", window_given)):
        if given:
            raise TsnrError(f"{flag}: --config prints only the stored config; leave {flag} out "
                            f"(e.g. tsnr show {results[0]} --config > again.yaml)")
    res = load_result(results[0], ("time", "state", "reference", "input", "distance"))
    text = res.attrs.get("config_resolved")
    if not isinstance(text, str) or not text.strip():
        raise TsnrError(f"{results[0]}: no resolved config stored (file attribute config_resolved); "
                        "the file was not written by `tsnr run`")
    typer.echo(text, nl=not text.endswith("\n"))


def _print_run(path: Path, res, s: dict, window: float) -> None:
    """`tsnr show`'s lines for one run: what it was, how it ended, its metrics ``s``."""
    import math

    a = res.attrs
    wall = a.get("wall_time_s")  # written when the run closes its file: none when it was killed
    typer.echo(f"{path}: {a.get('name')}  [{a.get('status')}]  {res.n_steps} steps")
    typer.echo(f"  variant {a.get('variant')}, plant {a.get('plant')}, seed {a.get('seed')}, "
               f"started {a.get('started')}, wall {'-' if wall is None else f'{wall:.2f} s'}, "
               f"commit {a.get('git_commit') or '-'}")
    if a.get("computed_as"):
        typer.echo(f"  a copy of {a.get('computed_as')} (same physics, computed once; its own names and config)")
    if str(a.get("status", "")).startswith("failed"):
        finite = all(math.isfinite(v) for v in s.values() if isinstance(v, float))
        typer.echo(f"  the run failed; the metrics below cover the {res.n_steps} steps stored before it" if finite
                   else f"  the run failed; its {res.n_steps} stored steps hold values too large for metrics")
        if not finite:
            return
    if res.n_steps == 0:  # stopped after the initial sample: no step to take metrics over
        typer.echo("  no control step stored, only the initial sample: nothing to measure")
        return
    typer.echo(f"  centre error     RMS {s['centre_rms_m']:.4g} m   max {s['centre_max_m']:.4g} m   (last {window:.0%})")
    if len(res.pairs) == 0:  # a leader-only topology or one spacecraft: the metrics are undefined, not nan
        typer.echo("  formation error and neighbour distance: none, the topology has no neighbour pairs")
    else:
        typer.echo(f"  formation error  RMS {s['formation_rms_m']:.4g} m   max {s['formation_max_m']:.4g} m")
        typer.echo(f"  neighbour distance  min {s['min_distance_m']:.4f} m   max {s['max_distance_m']:.4f} m   "
                   f"violations {s['violation_samples']} samples (largest {s['violation_max_m']:.4g} m)")
    typer.echo(f"  fuel (delta-v)   total {s['fuel_total_mps']:.4g} m/s   per spacecraft "
               + ", ".join(f"{v:.4g}" for v in s["fuel_mps"]))
    if "solve_ms_median" in s:
        typer.echo(f"  solver wall time median {s['solve_ms_median']:.3f} ms   p95 {s['solve_ms_p95']:.3f} ms   "
                   f"max {s['solve_ms_max']:.3f} ms")
        typer.echo(f"  paths: optimal {s['optimal_count']}, relaxed {s['relaxed_count']}, auxiliary {s['auxiliary_count']} "
                   f"(fallbacks {s['fallback_count']}); largest constraint violation {s['solver_violation_max']:.3g} "
                   "(input box m/s², distance m or scaled contraction)")


@app.command()
@handles_errors
def check(
    config: Path = typer.Argument(..., help="Experiment YAML"),
    set_: List[str] = typer.Option([], "--set", help=SET_HELP),
    json_out: bool = _flag("--json", help="Print the table as JSON"),
):
    """Theory checks of Theorem 1: Schur radii, its quantities, the ultimate bound, the tightened safe sets."""
    import json

    from tsnr_cli.model.communication import neighbour_pairs
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.model.theory import (
        check_to_dict, compensated, format_check_table, format_saturation, saturation_level_set, theorem1_results,
        tighten_pairs,
    )

    from tsnr_cli.errors import ConfigError

    refused = None
    try:
        specs = load_study(config, set_)
    except ConfigError as exc:
        # a tightening refused for this config (theorem1 where its conditions fail) is what
        # these checks explain: show them, then the refusal
        try:
            specs = load_study(config, [*set_, "safety.tightening=none"])
        except ConfigError:
            raise exc from None
        refused = exc
    cfg = specs[0].config
    if len(specs) > 1:  # a study file: say which of its runs the numbers are of
        typer.echo(f"{config} declares {len(specs)} runs; these are the checks of the first, {cfg.name}", err=True)
    results = theorem1_results(cfg)
    labels = [f"S{i + 1}" for i in range(cfg.n_agents)]
    pairs = tighten_pairs({f"S{i + 1}": r.rho for i, r in enumerate(results)},
                          [(f"S{i + 1}", f"S{j + 1}") for i, j in neighbour_pairs(cfg.topology.adjacency)],
                          cfg.safety.r_min_m, cfg.safety.r_max_m)
    sat = saturation_level_set(cfg, results[0].rho)
    if json_out:
        typer.echo(json.dumps(check_to_dict(results, labels, pairs, sat), indent=2, allow_nan=False))
    else:
        c = cfg.controller
        typer.echo(f"{config}: {cfg.name}, variant {c.variant}, fbar = {results[0].fbar:.4g} m/s^2, "
                   f"Lyapunov weights {c.design('lyapunov_weights')}")
        if compensated(cfg):
            typer.echo("(uhat also cancels the observer's estimate: [B_e,0] in delta2, delta3 and lambda1 stands for "
                       "the coupling G = [B_e,0] - M [D_psi, C_psi], README dlmpc-certified)")
        typer.echo(format_check_table(results, labels, pairs))
        typer.echo("")
        typer.echo(format_saturation(sat, labels))
    if refused is not None:
        raise refused


@app.command()
@handles_errors
def report(
    results: List[Path] = typer.Argument(..., help="Result files (.h5), or one sweep directory"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="HTML file or directory (default reports/NAME.html)"),
    pdf: bool = _flag("--pdf", help="Also write a PDF next to the HTML"),
    title: Optional[str] = typer.Option(None, "--title", help="Document title"),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="Run that ratios refer to (label or file)"),
    window: float = typer.Option(0.3, help="Steady-state window: the last fraction of each run"),
):
    """Render an HTML (and PDF) report from stored runs; several runs give a comparison."""
    if len(results) == 1 and results[0].is_dir():
        from tsnr_cli.report.sweep import render_sweep_report

        if baseline is not None:  # a sweep report has no ratios to refer to a run
            raise TsnrError(f"--baseline {baseline}: a sweep report has no baseline; it compares result files "
                            f"(example: tsnr report results/a.h5 results/b.h5 --baseline a.h5)")

        target = output_file(out, Path("reports") / f"{results[0].name}.html")
        written = render_sweep_report(results[0], target, pdf=pdf, title=title, window=window)
    else:
        from tsnr_cli.report import render_report

        for p in results:
            if p.is_dir():
                raise TsnrError(f"{p}: a directory can only be reported alone (a sweep directory with index.csv)")
        stem = results[0].stem if len(results) == 1 else "comparison"
        target = output_file(out, Path("reports") / f"{stem}.html")
        written = render_report(list(results), target, pdf=pdf, title=title, baseline=baseline, window=window)
    for key in ("html", "pdf"):
        if written.get(key):
            typer.echo(str(written[key]))


@app.command()
@handles_errors
def animate(
    result: Path = typer.Argument(..., help="Result file of a net-plant run"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output .gif (or .mp4 with ffmpeg), or a directory"),
    fps: int = typer.Option(20, min=1, help="Frames per second"),
    max_frames: int = typer.Option(300, "--max-frames", min=1, help="At most this many frames (0.1-0.2 s each)"),
    quiet: bool = _flag("--quiet", "-q", help="No progress bar"),
):
    """Animate the tethered net of a stored run."""
    from tsnr_cli.report import animate as make_animation

    target = output_file(out, Path("reports") / f"{result.stem}-net.gif", suffixes=(".gif", ".mp4"))
    if quiet:
        bar, progress = None, None
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn(f"[bold]{target.name}"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
                       TimeRemainingColumn(), transient=True, console=_progress_console())
        task = bar.add_task("frames", total=None)

        def progress(done, total):
            # started at the first frame: a file refused before it gets its one line, not a
            # blank line left by a bar that had started
            if not bar.live.is_started:
                bar.start()
            bar.update(task, completed=done, total=total)
    try:
        written = make_animation(result, target, fps=fps, max_frames=max_frames, progress=progress)
    finally:
        if bar is not None and bar.live.is_started:
            bar.stop()
    typer.echo(str(written))


@app.command()
@handles_errors
def sweep(
    sweep_file: Path = typer.Argument(..., help="Sweep YAML: a config with runs / zip / grid / monte_carlo"),
    set_: List[str] = typer.Option([], "--set", help=SET_HELP),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory (default results/sweeps/NAME)"),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Local processes (or LocalCluster workers)"),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address, e.g. tcp://10.0.0.5:8786"),
    cluster: Optional[str] = typer.Option(None, help="'local': start a Dask LocalCluster with --jobs workers"),
    quiet: bool = _flag("--quiet", "-q", help="No progress bar"),
):
    """Run a sweep (resumable: complete runs of the same config are reused) and write its index.csv."""
    from contextlib import nullcontext

    from tsnr_cli.experiments.launcher import Launcher

    Launcher.check(scheduler, cluster)  # a bad --cluster before the study loads and the bar appears
    # local workers warm up while the study loads (a second); a Dask cluster is only
    # reached for a valid study, as before
    with Launcher(jobs) if jobs > 1 and not (scheduler or cluster) else nullcontext() as launcher:
        _sweep(sweep_file, set_, out, jobs, scheduler, cluster, quiet, launcher)


def _counted(counts: dict) -> str:
    """'38 computed, 2 copied, 0 reused, 0 failed': copied from a stored run of the same physics
    (the run store, or another run of this sweep), reused from the output directory."""
    return ", ".join(f"{n} {kind}" for kind, n in counts.items())


def _sweep(sweep_file, set_, out, jobs, scheduler, cluster, quiet, launcher) -> None:
    from tsnr_cli.config.loading import load_study
    from tsnr_cli.experiments.sweep import index_entry, run_sweep, write_index

    specs = load_study(sweep_file, set_)  # every run is validated before anything runs
    _warn(specs)
    from tsnr_cli.io.paths import output_dir

    default = Path("results") / "sweeps" / sweep_file.stem
    out = output_dir(out, default, "a sweep's runs and index") if out is not None else default
    counts = {"computed": 0, "copied": 0, "reused": 0, "failed": 0}
    failures = []
    entries = {}  # index rows read as runs finish: with --jobs > 1 while the workers compute
    bar = None
    if not quiet:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("{task.fields[note]}"), TimeRemainingColumn(), console=_progress_console())
        bar.start()
        task = bar.add_task("sweep", total=len(specs), note="")

    def on_done(oc):
        counts[oc.kind] += 1
        if oc.error:
            failures.append(oc)
        entries[oc.path] = index_entry(oc)
        if bar is not None:
            bar.update(task, advance=1, note=_counted(counts))

    from tsnr_cli.experiments.cache import RunStore

    try:
        outcomes = run_sweep(specs, out, jobs, scheduler, cluster, on_done, RunStore.default(), launcher)
    finally:
        if bar is not None:
            bar.stop()
    index = write_index(specs, outcomes, out, entries)
    typer.echo(f"{len(specs)} run{'s' if len(specs) != 1 else ''}: {_counted(counts)}; index {index}")
    for oc in failures:
        typer.echo(f"  failed: {oc.path.name}: {oc.error}", err=True)
    if failures:
        raise typer.Exit(1)


@app.command()
@handles_errors
def reproduce(
    quick: bool = _flag("--quick", help="Shorter runs (same physics, 20 s each) for CI"),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Parallel processes"),
    out: Path = typer.Option(Path("reports/paper"), "--out", "-o", help="Directory for results and reports"),
    configs: Path = typer.Option(Path("configs/paper"), "--configs", help="Directory of the figure configs"),
    json_out: bool = _flag("--json", help="Print the verdicts as JSON keyed by claim number (with --variant: "
                                          "{variant, claims, paper}, each keyed so)"),
    no_report: bool = _flag("--no-report", help="Skip the HTML/PDF documents"),
    sensitivity: bool = _flag("--sensitivity",
                                     help="Also run the four sensitivity studies (14 runs, N up to 48: 15-65 s)"),
    pdf: bool = _flag("--pdf", help="Also write PDF documents"),
    force: bool = _flag("--force", help="Rerun runs that are already stored"),
    update_baseline: bool = _flag("--update-baseline", help="Record these verdicts as the new baseline"),
    variant: Optional[str] = typer.Option(
        None, "--variant", help="Judge the claims with this controller variant as the proposed method (e.g. "
        "dlmpc-certified; default output reports/paper-VARIANT); the paper's verdicts are printed beside"),
):
    """Run the paper's study, evaluate its nine claims and compare with the recorded baseline."""
    import json

    from tsnr_cli.experiments import reproduce as rp
    from tsnr_cli.analysis.claims import COMPARED_VARIANTS, evaluate
    from tsnr_cli.config.schema import VARIANT_PRESETS
    from tsnr_cli.errors import ConfigError

    mode = "quick" if quick else "full"
    if variant is not None:
        # fig 13 (claim 8) compares the proposed method with these: none of them can take its place
        others = [v for v in VARIANT_PRESETS if v != "dlmpc" and v not in COMPARED_VARIANTS]
        rp.refuse_compared_variant(variant, f"--variant {variant}", f"--variant {others[0]}")
        if variant not in others:
            import difflib

            guess = difflib.get_close_matches(variant, others, n=1)
            if guess and variant != "dlmpc":
                raise ConfigError(f"--variant {variant}: unknown variant; did you mean '{guess[0]}'?")
            what = ("the paper's method, which tsnr reproduce judges without --variant" if variant == "dlmpc"
                    else "not another controller variant")
            raise ConfigError(f"--variant {variant}: {what}; valid example: "
                              f"--variant {others[0]}" + (f" (one of {', '.join(others)})" if len(others) > 1 else ""))
        if update_baseline:
            raise ConfigError("--update-baseline records the paper's method only; drop --variant")
        if out == Path("reports/paper"):
            out = Path(f"reports/paper-{variant}")
    results_dir = out / "results"
    log = (lambda msg: typer.echo(msg, err=True))
    studies = rp.load_studies(configs, rp.FIGURE_CONFIGS, results_dir, quick)
    paper_studies = []
    if variant is not None:
        # the paper's method beside it, stored apart; runs of the same physics are copies
        paper_studies = rp.load_studies(configs, rp.FIGURE_CONFIGS, out / "paper-results", quick)
        studies = rp.with_variant(studies, variant)
    sens = [] if not sensitivity else rp.load_studies(configs, rp.SENSITIVITY_CONFIGS, results_dir, quick)
    from tsnr_cli.experiments.launcher import Launcher

    with Launcher(jobs) as launcher:
        started, on_study_done = None, None
        if launcher.parallel and not no_report:
            # one pool for runs and documents: a figure's document is drawn as soon as its
            # runs are stored, beside the runs still going (26 % less wall time than drawing
            # them after the runs: benchmarks/bench_reproduce_docs.py)
            from tsnr_cli.report.reproduce import figure_document, figure_task

            started = []
            figure_studies = {id(st) for st in studies}

            def submit_document(st):
                if id(st) in figure_studies:
                    started.append(launcher.submit(figure_document, figure_task(st, out, pdf)))

            on_study_done = submit_document

        from tsnr_cli.experiments.cache import RunStore

        # --force recomputes: nothing is copied from the shared store either
        store = None if force else RunStore.default()
        outcomes = rp.run_studies(studies + sens + paper_studies, launcher, force, log, on_study_done, store)
        failed = [o for o in outcomes if o.error]
        if failed:
            raise TsnrError(f"{len(failed)} run{'s' if len(failed) != 1 else ''} failed; first: {failed[0].path}: "
                            f"{failed[0].error}")
        runs = rp.load_runs(studies)
        verdicts = evaluate(runs)
        paper_verdicts = evaluate(rp.load_runs(paper_studies)) if variant is not None else None
        baseline = rp.read_baseline(configs)
        if update_baseline:
            baseline[mode] = rp.baseline_entry(verdicts)
            (configs / rp.BASELINE_FILE).write_text(json.dumps(baseline, indent=2) + "\n")
            log(f"baseline for mode {mode!r} written to {configs / rp.BASELINE_FILE}")
        # the recorded baseline is the paper's method's; a variant has none to compare with
        changes, notes = rp.compare_with_baseline(verdicts, baseline, mode) if variant is None else ([], [])
        if not no_report:
            from tsnr_cli.report.reproduce import write_documents

            written = write_documents(studies, sens, verdicts, changes, out, mode, pdf, jobs, started, notes,
                                      None if variant is None else (variant, paper_verdicts))
            log(f"summary: {written}" + (f", {written.with_suffix('.pdf')}" if pdf else ""))
    if json_out:
        doc = {str(v.number): v.to_dict() for v in verdicts}
        if paper_verdicts is not None:
            doc = {"variant": variant, "claims": doc, "paper": {str(v.number): v.to_dict() for v in paper_verdicts}}
        typer.echo(json.dumps(doc, indent=2))
    elif paper_verdicts is not None:
        typer.echo(rp.format_side_by_side(paper_verdicts, verdicts, variant))
    else:
        typer.echo(rp.format_table(verdicts))
    for n in notes:
        typer.echo(f"tsnr: note: {n}", err=True)
    if changes:
        for c in changes:
            typer.echo(f"tsnr: verdict changed: {c}", err=True)
        raise typer.Exit(1)


@app.command()
@handles_errors
def audit(
    audit_file: Path = typer.Argument(Path("configs/paper/audit.yaml"), help="Audit YAML: claims, set, axes, maps"),
    quick: bool = _flag("--quick", help="Shorter runs (20 s each, same physics), as reproduce --quick"),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Local processes (or LocalCluster workers)"),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address, e.g. tcp://10.0.0.5:8786"),
    cluster: Optional[str] = typer.Option(None, help="'local': start a Dask LocalCluster with --jobs workers"),
    out: Path = typer.Option(Path("results/audit"), "--out", "-o", help="Directory of the audit's runs and audit.json"),
    configs: Path = typer.Option(Path("configs/paper"), "--configs", help="Directory of the figure configs"),
    json_out: bool = _flag("--json", help="Print the JSON document on standard output"),
    pdf: bool = _flag("--pdf", help="Also write the PDF beside the HTML (reports/audit.pdf by default)"),
    html: Path = typer.Option(Path("reports/audit.html"), "--html", help="Where the HTML document goes"),
    screen: Optional[str] = typer.Option(None, "--screen", help="'morris': SALib's Morris screening of the numeric axes"),
    trajectories: Optional[int] = typer.Option(None, "--trajectories", min=2,
                                               help="Morris trajectories (runs: R x (axes + 1) per claim) [default: 4]"),
):
    """Which verdicts rest on which choices, and what it would take for each claim to hold."""
    import json

    from tsnr_cli.experiments import audit as au
    from tsnr_cli.experiments.cache import RunStore
    from tsnr_cli.experiments.launcher import Launcher

    if screen not in (None, "morris"):
        raise TsnrError(f"--screen {screen!r}: the one screening method is morris (example: --screen morris --trajectories 4)")
    if trajectories is not None and screen is None:  # it would be ignored
        raise TsnrError(f"--trajectories {trajectories}: only the screening uses trajectories (example: --screen morris "
                        f"--trajectories {trajectories})")
    trajectories = 4 if trajectories is None else trajectories
    if screen is not None:
        au.require_salib()
    html = output_file(html, Path("reports/audit.html"), "--html")  # before the runs, not after them
    Launcher.check(scheduler, cluster)
    spec = au.load_audit(audit_file)
    log = (lambda msg: typer.echo(msg, err=True))
    with Launcher(jobs, scheduler, cluster) as launcher:
        doc = au.run_audit(spec, configs, out, quick, launcher, RunStore.default(), screen, trajectories, log)
    doc["html"] = str(html)
    out.mkdir(parents=True, exist_ok=True)
    (out / "audit.json").write_text(json.dumps(doc, indent=1) + "\n")
    from tsnr_cli.report.audit import write_audit_document

    written = write_audit_document(doc, html, pdf)
    log(f"audit: {out / 'audit.json'}, " + ", ".join(str(p) for p in written))
    if json_out:
        typer.echo(json.dumps(doc, indent=1))
    else:
        typer.echo(au.format_summary(doc))


#: BLAS thread pools tsnr keeps to one thread (unless the user set them): its matrices are
#: small (at most the net's ~90 bodies) and it runs experiments in parallel as processes. A
#: second OpenBLAS thread only spun, adding about 20 % to the CPU time of a run without
#: shortening it (benchmarks/bench_launcher.py), and took the core of the other worker.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main() -> None:  # pragma: no cover - the console script and ``python -m tsnr_cli.cli``
    import os

    for name in BLAS_THREAD_VARIABLES:  # before numpy is imported; inherited by workers
        os.environ.setdefault(name, "1")
    try:
        app()
    finally:
        # On its way out the interpreter runs full garbage collections over every live
        # object: after a run some 130 000, most of them numba's compiler state, which cost
        # 0.15-0.2 s of `tsnr run`. Frozen objects are skipped (the OS frees the memory);
        # atexit handlers still run and every result file is closed before this point.
        gc.freeze()


if __name__ == "__main__":  # pragma: no cover
    main()
