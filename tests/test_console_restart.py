"""The console keeps working while its server restarts, and says so (headless Chromium).

`biartic server` and `biartic console` as separate processes: the server stops, the
page says the server is not running; a new server on the same endpoint comes up, the
page shows its state again and its controls reach it. Skips where no `chromium` is on
PATH.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator

import pytest

from tests.bus_helpers import free_port, server_argv
from tests.process_helpers import stop_process, wait_http

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402

RIG = "restart"
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    started: list[subprocess.Popen[bytes]] = []
    try:
        yield started
    finally:
        for process in reversed(started):
            stop_process(process, signal.SIGTERM)


def test_the_console_says_the_server_is_gone_and_follows_it_back(
    processes: list[subprocess.Popen[bytes]],
) -> None:
    bus_port, http_port = free_port(), free_port()
    processes.append(subprocess.Popen(server_argv(RIG, bus_port), env=ENV))
    console_argv = [
        sys.executable, "-m", "biartic", "console", "--rig", RIG, "--port", str(http_port),
        "--connect", f"tcp/127.0.0.1:{bus_port}",
    ]  # fmt: skip
    processes.append(subprocess.Popen(console_argv, env=ENV))
    url = f"http://127.0.0.1:{http_port}"
    wait_http(url)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(url)
        page.get_by_text("STOPPED").first.wait_for(timeout=90_000)
        stop_process(processes[0], signal.SIGTERM)  # the server goes away
        page.get_by_text("server not running").first.wait_for(timeout=30_000)
        processes[0] = subprocess.Popen(server_argv(RIG, bus_port), env=ENV)
        page.get_by_text("server not running").first.wait_for(state="detached", timeout=90_000)
        page.get_by_text("STOPPED").first.wait_for(timeout=30_000)
        page.get_by_role("button", name="Start").click()
        page.get_by_text("RUNNING").first.wait_for(timeout=30_000)
        browser.close()
