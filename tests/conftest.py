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


@pytest.fixture(autouse=True, scope="session")
def _sigint_not_ignored():
    """The Ctrl-C tests send SIGINT to the tsnr processes they start. A test session started in
    the background of a non-interactive shell (``bash .ci/run &``) inherits SIGINT ignored, and
    so did every tsnr it started: Python then raises no KeyboardInterrupt, and the sweeps ran on
    as if the signal were lost. A signal with a handler (not ignored) is reset to its default
    in a child process, so the children start as from a terminal."""
    import signal

    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield


class _Browser:
    """A headless Chromium; :meth:`open` loads a document and records what it fetches from
    outside (a document must need nothing but itself and local files)."""

    def __init__(self, browser):
        self.browser = browser

    def open(self, uri: str, width: int = 1280, height: int = 900):
        page = self.browser.new_page(viewport={"width": width, "height": height})
        external = []
        page.on("request", lambda r: external.append(r.url) if not r.url.startswith(("file:", "data:")) else None)
        page.goto(uri)
        return page, external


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
            yield _Browser(browser)
        finally:
            browser.close()
