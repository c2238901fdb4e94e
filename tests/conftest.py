"""Shared fixtures: a seeded generator, the repository's configs, a CLI runner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


@pytest.fixture
def rng():
    return np.random.default_rng(20260412)


@pytest.fixture
def configs_dir() -> Path:
    return CONFIGS


@pytest.fixture
def cli():
    """Invoke the typer app in-process: cli(args...) -> (exit_code, stdout, stderr)."""
    from typer.testing import CliRunner

    from tsnr_cli.cli import app

    runner = CliRunner()

    def invoke(*args):
        res = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
        return res.exit_code, res.stdout, res.stderr

    return invoke


@pytest.fixture(autouse=True, scope="session")
def _run_store(tmp_path_factory):
    """The shared run store (TSNR_STORE) of `reproduce`, `sweep` and `audit` in a temporary
    directory, not the repository's results/store; subprocesses inherit it."""
    import os

    old = os.environ.get("TSNR_STORE")
    os.environ["TSNR_STORE"] = str(tmp_path_factory.mktemp("store"))
    yield
    if old is None:
        os.environ.pop("TSNR_STORE", None)
    else:
        os.environ["TSNR_STORE"] = old


@pytest.fixture
def chromium():
    """A headless Chromium driven by playwright, for checking documents as a browser shows
    them; the test is skipped, with the reason, when either is missing."""
    import shutil

    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    if binary is None:
        pytest.skip("headless browser check needs the chromium binary (Debian package chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="the browser check drives chromium through playwright")
    args = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync"]
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=binary, args=args)
        try:
            yield browser
        finally:
            browser.close()
