"""Many viewers of one rig: ten headless Chromium pages on one console process and three
more console processes, all on one real `biartic server --sim`.

Every page is an operator (the consoles serve 127.0.0.1). What one operator does reaches
every viewer: a Start from one page shows RUNNING on all of them, an E-STOP from another
reaches the server and shows E-STOP everywhere. The three other consoles are watched
through viser's websocket as a page receives it (tests/robot_console_bus.py's `Page`),
which costs far less than a Chromium page each and sees the same status block. The
server counts the console processes by their heartbeats, one per process however many
browsers it serves. Skips where no `chromium` is on PATH.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial

import msgspec
import pytest

from contract.messages import Status
from tests.bus_helpers import Collector, ServerClient, free_port, running_server
from tests.process_helpers import stop_process, wait_http, wait_until
from tests.robot_console_bus import Page

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

from playwright.sync_api import Browser, Locator, ViewportSize, expect, sync_playwright  # noqa: E402
from playwright.sync_api import Page as BrowserPage  # noqa: E402
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402

RIG = "viewers"
BROWSER_PAGES = 10
OTHER_CONSOLES = 3
PAGE_TIMEOUT_MS = 90_000
"""Ten pages load at once on two CPUs, each drawing the leg in software WebGL."""
VIEWPORT: ViewportSize = {"width": 1000, "height": 700}
"""Smaller than a lab screen, so that ten software-rendered pages cost less; the status
block and the buttons fit in it."""


class Follower:
    """A websocket page on a console, read all the time by a thread of its own: a page
    that is not read stops answering the console's websocket pings and is dropped."""

    def __init__(self, port: int) -> None:
        self._page = Page(port)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                with self._lock:
                    self._page.read(0.1)
            except ConnectionClosed:
                return  # the console went; what it sent stays for the checks

    def has_controls(self) -> bool:
        with self._lock:
            return bool(self._page.labelled("Allocation κ"))

    def shows(self, headline: str) -> bool:
        """Whether the status block last sent to this page says `headline` (STOPPED, ...)."""
        marker = f'data-state="{headline}"'
        with self._lock:
            return any(
                isinstance(value, str) and marker in value
                for props in self._page.gui.values()
                for value in props.values()
            )

    def close(self) -> None:
        self._stop.set()
        self._reader.join(5.0)
        self._page.close()


@dataclass
class Viewers:
    server: ServerClient
    status: Collector
    pages: list[BrowserPage]
    """On the first console."""
    consoles: list[subprocess.Popen[bytes]]
    """The first console's process, then the others'."""
    others: list[Follower]
    """One websocket page on each of the other consoles."""

    def latest(self) -> Status:
        statuses = self.status.snapshot()
        assert statuses, "no status from the server"
        return msgspec.convert(statuses[-1], Status)


def _alive(consoles: list[subprocess.Popen[bytes]]) -> None:
    """A console that ended is the failure, not the pages that then show nothing."""
    for index, process in enumerate(consoles):
        if process.poll() is not None:
            raise AssertionError(
                f"console {index} exited with {process.returncode} (its traceback is in the "
                "captured stderr)"
            )


def _until_visible(locator: Locator, consoles: list[subprocess.Popen[bytes]], what: str) -> None:
    deadline = time.monotonic() + PAGE_TIMEOUT_MS / 1000.0
    while True:
        _alive(consoles)
        try:
            locator.wait_for(timeout=2000)
            return
        except PlaywrightTimeoutError:
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not shown in {PAGE_TIMEOUT_MS / 1000:g} s") from None


def _console(port: int, endpoint: str) -> subprocess.Popen[bytes]:
    argv = [
        sys.executable, "-m", "biartic", "console", "--rig", RIG, "--connect", endpoint,
        "--port", str(port),
    ]  # fmt: skip
    return subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


def _endpoint(server: ServerClient) -> str:
    argv = server.process.args
    assert isinstance(argv, list)
    return str(argv[argv.index("--listen") + 1])


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def viewers(browser: Browser) -> Iterator[Viewers]:
    with ExitStack() as stack:
        server = stack.enter_context(running_server(RIG))
        status = Collector()
        subscriber = server.session.declare_subscriber(server.keys.status, status.add_json)
        stack.callback(subscriber.undeclare)
        ports = [free_port() for _ in range(1 + OTHER_CONSOLES)]
        consoles = []
        for port in ports:  # all started before any is waited for: they load viser at once
            process = _console(port, _endpoint(server))
            stack.callback(stop_process, process)
            consoles.append(process)
        for port, process in zip(ports, consoles, strict=True):
            wait_http(f"http://127.0.0.1:{port}", process)
        pages = []
        for _ in range(BROWSER_PAGES):
            page = browser.new_page(viewport=VIEWPORT)  # a context of its own each
            stack.callback(page.close)
            page.goto(f"http://127.0.0.1:{ports[0]}", wait_until="commit")  # all load at once
            pages.append(page)
        for index, page in enumerate(pages):
            controls = page.get_by_text("Allocation κ").first
            _until_visible(controls, consoles, f"the controls on browser page {index}")
        others = []
        for port in ports[1:]:
            other = Follower(port)
            stack.callback(other.close)
            others.append(other)
        for other in others:
            wait_until(other.has_controls, 60.0, "the operator controls on another console")
        _alive(consoles)
        yield Viewers(server, status, pages, consoles, others)


def _every_page_shows(viewers: Viewers, headline: str) -> None:
    for index, page in enumerate(viewers.pages):
        state = page.locator(f'[data-state="{headline}"]')
        _until_visible(state, viewers.consoles, f"{headline} on browser page {index}")
    _alive(viewers.consoles)
    for index, other in enumerate(viewers.others):
        wait_until(partial(other.shows, headline), 30.0, f"{headline} on console {index + 1}")


def _to_idle(viewers: Viewers) -> None:
    """Reset over the bus, and stop the rig if it runs, until the server says idle."""
    for name in ("stop", "reset"):
        viewers.server.command(name)
    wait_until(lambda: viewers.server.command("marker")["state"] == "idle", 10.0, "idle")


def test_every_page_shows_the_rigs_state(viewers: Viewers) -> None:
    _to_idle(viewers)
    _every_page_shows(viewers, "STOPPED")
    assert not any(other.shows("RUNNING") for other in viewers.others)


def test_a_start_from_one_page_shows_running_on_every_page(viewers: Viewers) -> None:
    _to_idle(viewers)
    _every_page_shows(viewers, "STOPPED")
    viewers.pages[3].get_by_role("button", name="Start", exact=True).click()
    wait_until(lambda: viewers.server.command("marker")["state"] == "running", 10.0, "running")
    _every_page_shows(viewers, "RUNNING")
    _to_idle(viewers)


def test_an_estop_from_one_page_reaches_the_server_and_every_page(viewers: Viewers) -> None:
    _to_idle(viewers)
    assert viewers.server.command("start")["state"] == "running"
    _every_page_shows(viewers, "RUNNING")
    viewers.pages[7].get_by_role("button", name="E-STOP", exact=True).click()
    wait_until(lambda: viewers.server.command("marker")["state"] == "estop", 10.0, "estop")
    _every_page_shows(viewers, "E-STOP")
    assert viewers.server.command("start")["state"] == "estop"  # latched until a reset
    _to_idle(viewers)


def test_the_server_counts_console_processes_not_browsers(viewers: Viewers) -> None:
    """Last: it stops one of the consoles."""
    wait_until(lambda: viewers.latest().consoles == 1 + OTHER_CONSOLES, 10.0, "four consoles")
    gone = viewers.consoles[-1]
    stop_process(gone)
    assert gone.returncode == 0
    wait_until(lambda: viewers.latest().consoles == OTHER_CONSOLES, 10.0, "three consoles")
    for page in viewers.pages:  # the browsers of the first console are still there
        expect(page.get_by_role("button", name="E-STOP", exact=True)).to_be_visible()
