"""Browser tests: real headless Chromium (Debian's) against a real `multinet-view serve` on a free
127.0.0.1 port, over a temporary copy of a small workspace of real run files and checkpoints.

Chromium is Debian's /usr/bin/chromium driven by PyPI playwright (never `playwright install`).
Without it the tests fail under CI (CI=true) and are skipped elsewhere, saying why.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from tests.browser.ui_workspace import make_workspace
from tests.integration.conftest import start_server, stop_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 800}
# how long a wait may take before it fails: a 2-core machine running the suite's three workers
# and more beside them (load 20 and up) took over 30 s for a drive's first frame; a wait that
# holds returns as soon as it holds, so only a failing test pays it
TIMEOUT_MS = 90_000
SCREENSHOTS = Path(__file__).parent / "screenshots"

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if Path(str(item.fspath)).parent == Path(__file__).parent:
            item.add_marker(pytest.mark.browser)
            item.add_marker(pytest.mark.slow)


def _need_chromium() -> None:
    if Path(CHROMIUM).exists():
        return
    message = f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)"
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(message)
    pytest.skip(message)


@dataclass
class Server:
    url: str
    workspace: Path
    proc: subprocess.Popen

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=f"{self.url}/api/v1", timeout=30)


def _start(workspace: Path, timeout: float = 90, *extra: str) -> Server:
    """`multinet-view serve` in a child process whose output goes to a log file: a pipe nobody
    reads blocks the server once 64 KB of warnings fill it (a drive then never starts)."""
    s = start_server(workspace, *extra, timeout=timeout)
    return Server(s.url, workspace, s.proc)


def _stop(proc: subprocess.Popen) -> None:
    stop_server(proc)


def fresh_copy(template: Path, tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """A module's own copy of the template workspace: tests that change what a server holds
    (edits, drives, review marks) get one, so the session server stays as every test expects."""
    folder = tmp_path_factory.mktemp(name) / "workspace"
    shutil.copytree(template, folder)
    return folder


def empty_workspace(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """An empty workspace (its four folders) for a module that brings its own runs and models;
    without Chromium the module is skipped (failed under CI) before anything is written."""
    _need_chromium()
    root = tmp_path_factory.mktemp(name) / "workspace"
    for sub in ("runs", "models", "results", "recordings"):
        (root / sub).mkdir(parents=True)
    return root


@contextmanager
def serving(workspace: Path, *extra: str, timeout: float = 90) -> Iterator[Server]:
    """A server on `workspace` for a fixture's lifetime; stopped at the end, whichever process
    it runs then (a restart test puts the new one in `Server.proc`)."""
    s = _start(workspace, timeout, *extra)
    try:
        yield s
    finally:
        _stop(s.proc)


@pytest.fixture(scope="session")
def workspace_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_workspace(tmp_path_factory.mktemp("browser-template"))


@pytest.fixture(scope="session")
def server(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    _need_chromium()
    with serving(fresh_copy(workspace_template, tmp_path_factory, "browser")) as s:
        yield s


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    _need_chromium()
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=TIMEOUT_MS)  # its own default is 5 s, whatever the context's
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True)
        yield b
        b.close()


@dataclass
class Console:
    """What the page said: errors from our own origin fail the test."""

    origin: str
    errors: list[str] = field(default_factory=list)
    foreign: list[str] = field(default_factory=list)  # from the embedded viewers' own origins
    allowed: list[re.Pattern] = field(default_factory=list)

    def allow(self, pattern: str) -> None:
        """A test that provokes a failure on purpose (a 409) expects the browser to log it."""
        self.allowed.append(re.compile(pattern))

    def on_console(self, msg) -> None:  # noqa: ANN001 - playwright ConsoleMessage
        if msg.type != "error":
            return
        where = (msg.location or {}).get("url", "")
        text = f"{msg.text} ({where})"
        if where and not where.startswith(self.origin):
            self.foreign.append(text)
        elif not any(p.search(text) for p in self.allowed):
            self.errors.append(text)

    def on_page_error(self, err) -> None:  # noqa: ANN001
        self.errors.append(f"uncaught: {err}")


def new_context(browser, **options: object):  # noqa: ANN001, ANN201 - playwright's types
    """A browser context whose waits default to TIMEOUT_MS (`expect`: the `browser` fixture)."""
    context = browser.new_context(**options)
    context.set_default_timeout(TIMEOUT_MS)
    return context


def watched_page(browser, server: Server, *, timeout_ms: int = TIMEOUT_MS,  # noqa: ANN001
                 allow: Iterable[str] = ()) -> Iterator[object]:
    """A page in a context of its own whose console is watched (`page.console`): errors from
    our origin fail the test at the end, save the `allow`ed ones a test provokes on purpose.
    A fixture yields from it."""
    context = new_context(browser, viewport=VIEWPORT, accept_downloads=True)
    page = context.new_page()
    console = Console(server.url)
    for pattern in allow:
        console.allow(pattern)
    page.on("console", console.on_console)
    page.on("pageerror", console.on_page_error)
    page.console = console  # type: ignore[attr-defined]
    page.set_default_timeout(timeout_ms)
    yield page
    context.close()
    assert not console.errors, f"errors in the browser console: {console.errors}"


@pytest.fixture
def page(browser, server: Server) -> Iterator[object]:
    yield from watched_page(browser, server)


def open_page(page, server: Server, query: str = "") -> None:  # noqa: ANN001
    """Open the page and wait until it has shown a moment (DOM state, no sleeps)."""
    page.goto(f"{server.url}/{query}")
    page.wait_for_selector("body[data-ready='true']")
    page.wait_for_selector("#moment[data-exact='true']")


def screenshot(page, name: str) -> Path:  # noqa: ANN001
    SCREENSHOTS.mkdir(exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path
