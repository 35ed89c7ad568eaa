"""Waiting for conditions and for processes, shared by the tests that start real ones."""

from __future__ import annotations

import signal
import subprocess
import time
import urllib.request
from collections.abc import Callable

START_TIMEOUT_S = 90.0
"""A server designs its controllers and a console loads viser before either answers."""

WALKING_STALL_LIMIT = ("--stall-limit", "1.0")
"""For servers of tests that walk but are not about stalls. Under load this VM's
hypervisor holds the loop for up to 100 ms now and then, past the 20 ms default that
latches `overruns` while the rig runs; test_tick.py tests that limit itself."""


def wait_until(predicate: Callable[[], object], timeout_s: float = 30.0, what: str = "") -> None:
    """Poll until `predicate()` is true; AssertionError naming `what` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what or 'condition'} not reached in {timeout_s:g} s")
        time.sleep(0.05)


def wait_http(url: str, process: subprocess.Popen[bytes] | None = None) -> None:
    """Until `url` answers; fails at once if `process` (the one serving it) has exited."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            with urllib.request.urlopen(url, timeout=1.0):
                return
        except OSError:
            exited = process is not None and process.poll() is not None
            if exited or time.monotonic() > deadline:
                raise AssertionError(f"{url} did not come up") from None
            time.sleep(0.3)


def stop_process(
    process: subprocess.Popen[bytes], sig: signal.Signals = signal.SIGINT, timeout_s: float = 15.0
) -> None:
    """Ask a process to end (Ctrl-C by default), wait, and kill it if it does not."""
    if process.poll() is not None:
        return
    process.send_signal(sig)
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
