"""The first compile on a fresh install: declared signatures, the helper process, the status."""

import os
import subprocess
import sys

from tsnr_cli import kernel_compile
from tsnr_cli.config.loading import load_experiment
from tsnr_cli.sim.loop import _helper_kernels, build_scenario

SHORT = ["simulation.duration_s=0.3"]


def _python(code, **env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ, **env),
                          check=True).stdout


def _runs(configs_dir, *override_sets):
    """Code that runs f3 shortly with each set of overrides, in a fresh process."""
    lines = ["from tsnr_cli.config.loading import load_experiment",
             "from tsnr_cli.sim.loop import build_scenario, run_loop"]
    for extra in override_sets:
        lines.append(f"run_loop(build_scenario(load_experiment({str(configs_dir / 'f3.yaml')!r}, "
                     f"{SHORT + list(extra)!r})), lambda rec, step: None)")
    return "\n".join(lines) + "\n"


def test_each_kernel_has_exactly_its_declared_signature_after_runs(configs_dir):
    # a kernel whose arguments changed type would be compiled twice on a fresh install: once
    # by the helper (or `tsnr warmup`) for the stale declaration, once by the run
    out = _python(_runs(configs_dir, [], ["simulation.plant=discrete"]) + (
        # the ipm back-end's one-mode path from Python (its Clarabel-fallback rerun) as well
        f"sc = build_scenario(load_experiment({str(configs_dir / 'f3.yaml')!r}, {SHORT!r}))\n"
        "ctl = sc.controllers[3]\n"
        "raw = ctl._inputs(sc.x0[3], sc.u_n[0, 3], sc.observer.correction(sc.x0)[1][3], sc.tau[:7, 3], "
        "sc.u_n[:6, 3], sc.mailbox.assumed(0, 3, 2)[None])\n"
        "ctl.backend.solve(2, ctl.problem.derive(*raw))\n"  # fixed u0: fewer variables, strided slices
        "from tsnr_cli import kernel_compile as kc\n"
        "for name, sig in kc.signatures().items():\n"
        "    d = kc.dispatcher(name)\n"
        "    cpu = d.targetctx.codegen().magic_tuple()\n"
        "    cached = {key[0] for key in d._cache._cache_file._load_index() if key[1] == cpu}\n"
        "    print(name, cached == {sig} and set(d.signatures) <= {sig})\n"))
    # (a kernel the runs load from the cache has no signature in memory, hence the index)
    assert out.split() == [w for name in kernel_compile.signatures() for w in (name, "True")]


def test_a_discrete_run_compiles_none_of_the_net_kernels(configs_dir):
    out = _python(_runs(configs_dir, ["simulation.plant=discrete"]) + (
        "import sys; print('tsnr_cli.plants.net_kernel' in sys.modules)\n"))
    assert out.strip() == "False"
    sc = build_scenario(load_experiment(configs_dir / "f3.yaml", SHORT + ["simulation.plant=discrete"]))
    assert _helper_kernels(sc) == ["conic_ipm.solve"]
    sc = build_scenario(load_experiment(configs_dir / "f3.yaml", SHORT + ["simulation.plant=discrete",
                                                                           "controller.solver=clarabel"]))
    assert _helper_kernels(sc) == []


def test_backends_name_declared_kernels():
    from tsnr_cli.control.dlmpc_backends import BACKENDS

    for cls in BACKENDS.values():
        assert set(cls.compiled_kernels) <= set(kernel_compile.signatures()), cls


def test_the_helper_fills_the_cache_and_the_run_loads_from_it(tmp_path):
    out = _python(
        "from tsnr_cli import kernel_compile as kc\n"
        "name = 'net_kernel.element_state'\n"
        "print(kc.is_cached(name))\n"
        "with kc.BackgroundCompile([name]):\n"
        "    kc.compile_kernel(name)\n"           # waits for the helper, then loads
        "d = kc.dispatcher(name)\n"
        "print(kc.is_cached(name), sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))\n",
        NUMBA_CACHE_DIR=str(tmp_path))
    assert out.split() == ["False", "True", "1", "0"]


def test_version_reports_an_empty_cache(tmp_path):
    out = _python("from tsnr_cli.cli import version_text; print(version_text())", NUMBA_CACHE_DIR=str(tmp_path))
    lines = out.strip().splitlines()
    assert lines[0].startswith("tsnr 0.")
    assert lines[1].startswith("git commit: ")
    total = len(kernel_compile.signatures())
    assert lines[2].startswith(f"compiled kernels: 0 of {total} cached") and "tsnr warmup" in lines[2]
    assert all(name in lines[2] for name in kernel_compile.signatures())


def test_version_names_the_checkouts_commit(cli):
    from tsnr_cli.about import PACKAGE

    head = subprocess.run(["git", "-C", str(PACKAGE.parent), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    code, out, _ = cli("--version")
    assert code == 0
    assert f"git commit: {head} (checkout {PACKAGE.parent}" in out


def test_the_cache_location_names_every_kernel_modules_cache():
    """It named control/__pycache__ alone, where the model's and the plant's kernels are not."""
    import os

    from tsnr_cli.kernel_compile import cache_status, dispatcher, signatures

    where = cache_status()[2]
    for name in signatures():
        d = os.path.dirname(dispatcher(name)._cache._cache_path)
        assert os.path.basename(d) in where and os.path.basename(dispatcher(name)._cache._cache_path) in where
