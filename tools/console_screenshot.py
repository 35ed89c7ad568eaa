"""Take the README's screenshot of the console at work: `python tools/console_screenshot.py`.

Starts `biartic up` on free loopback ports, starts the simulated rig, lets it walk a few
strides, and saves docs/console.png from headless Chromium (Debian's `chromium`).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "console.png"


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def main() -> int:
    chromium = shutil.which("chromium")
    if chromium is None:
        print("console_screenshot: no chromium on PATH", file=sys.stderr)
        return 1
    http_port = _free_port()
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    argv = [sys.executable, "-m", "biartic", "up", "--rig", "demo", "--port", str(http_port)]
    up = subprocess.Popen(
        [*argv, "--endpoint", endpoint], env=dict(os.environ, OPENBLAS_NUM_THREADS="1")
    )
    url = f"http://127.0.0.1:{http_port}"
    try:
        for _ in range(240):
            try:
                with urllib.request.urlopen(url, timeout=1.0):
                    break
            except OSError:
                time.sleep(0.5)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(url)
            page.get_by_text("Allocation κ").first.wait_for(timeout=90_000)
            page.get_by_text("STOPPED").first.wait_for(timeout=90_000)  # the server is up
            page.get_by_role("button", name="Start", exact=True).click()
            page.get_by_text("RUNNING").first.wait_for(timeout=10_000)
            page.wait_for_timeout(7000)
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()
            page.wait_for_timeout(500)
            page.screenshot(path=str(OUTPUT))
            browser.close()
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(20)
    print(f"console_screenshot: wrote {OUTPUT.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
