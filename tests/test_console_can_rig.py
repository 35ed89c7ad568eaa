"""The console walks the emulated CAN rig: `biartic emulate` and `biartic up --config` on
one copy of examples/rig-emulated.toml, as in two terminals, and headless Chromium
(Debian's `chromium`, driven by Playwright) on the console. Its Calibrate button
calibrates the standing wearer, its Start button walks the rig (the drives carry
current and the ankle moves through a stride, seen in the server's telemetry), the page
says RUNNING and shows the CAN drivers with their bus counts, and Stop brings the rig
back to idle. Skips cleanly where no `chromium` is on PATH (`.ci/run` installs it).

The rig's stale limit is 20 ms here (`HEAD`). A fault during the walk that a stall of
the emulator explains (it reports each, as tests/test_can_rig_faults.py says) measured
the machine, not the console: the test is skipped naming it. Any other fault fails it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.bus_helpers import Collector, free_port
from tests.can_rig_processes import (
    TIMEOUT_S,
    EmulatorProcess,
    emulator_stalls,
    rig_files,
    running_emulator,
)
from tests.process_helpers import WALKING_STALL_LIMIT, stop_process, wait_http, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.rig_timing, pytest.mark.timeout(240)]

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

from playwright.sync_api import Page, sync_playwright  # noqa: E402

WALK_TICKS = 3000
"""3 s of walking: more than a stride at 1 m/s."""
STALL_WINDOW_S = 0.050
HEAD = "[safety]\nstale_after_s = 0.020\n"
"""What this test shows is the console driving the rig, not the stale limit (the fault
tests' part): 20 ms rides out the emulator's shorter stalls, which come often while
Chromium renders the leg on the CPU."""


def _faults(events: Collector) -> list[dict[str, object]]:
    return [e for e in events.snapshot() if e["kind"] == "fault"]


def _skip_if_the_machine_stalled(
    events: Collector, telemetry: Collector, emulator: EmulatorProcess
) -> None:
    """Skip, naming it, when each fault came within `STALL_WINDOW_S` of an emulator stall."""
    faults = _faults(events)
    if not faults:
        return
    wakes = {s["seq"]: int(str(s["tick_monotonic_ns"])) * 1e-9 for s in telemetry.snapshot()}
    stalls = emulator_stalls(emulator)
    explained = []
    for fault in faults:
        near = [
            f"{length_s * 1e3:.1f} ms at {at_s:.6f}"
            for at_s, length_s in stalls
            if fault["seq"] in wakes and abs(wakes[fault["seq"]] - at_s) <= STALL_WINDOW_S
        ]
        if not near:
            return  # a fault no stall explains: the test fails on it
        explained.append(f"{fault['detail']} (the emulator stalled {', '.join(near)})")
    pytest.skip(f"the machine stalled the emulator: {explained}")


@pytest.fixture
def console_up(tmp_path: Path) -> Iterator[tuple[str, zenoh.Session, RigKeys, EmulatorProcess]]:
    files = rig_files(tmp_path, head=HEAD)
    port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = [
        sys.executable, "-m", "biartic", "up", "--config", str(files.server_config),
        "--port", str(http_port), "--endpoint", endpoint, *WALKING_STALL_LIMIT,
    ]  # fmt: skip
    with running_emulator(files) as emulator:
        process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
        session = zenoh.open(zenoh_config(connect=[endpoint]))
        try:
            url = f"http://127.0.0.1:{http_port}"
            wait_http(url, process)
            yield url, session, RigKeys(files.rig), emulator
        finally:
            stop_process(process)
            session.close()  # type: ignore[no-untyped-call]


def _calibrated(status: Collector) -> bool:
    statuses = status.snapshot()
    drivers = statuses[-1]["drivers"] if statuses else {}
    return isinstance(drivers, dict) and drivers.get("calibrated") == "yes"


def _button(page: Page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def test_the_console_calibrates_walks_and_stops_the_emulated_can_rig(
    console_up: tuple[str, zenoh.Session, RigKeys, EmulatorProcess],
) -> None:
    url, session, keys, emulator = console_up
    telemetry, events, status = Collector(), Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.telemetry, telemetry.add_json),
        session.declare_subscriber(keys.events, events.add_json),
        session.declare_subscriber(keys.status, status.add_json),
    ]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.get_by_text("Allocation κ").first.wait_for(timeout=60_000)
            page.get_by_text(re.compile(r"Drivers\s+can")).first.wait_for(timeout=30_000)
            assert not _faults(events), _faults(events)

            _button(page, "Calibrate")
            page.get_by_text("calibration done").first.wait_for(timeout=30_000)
            wait_until(lambda: _calibrated(status), TIMEOUT_S, "the status calibrated")

            _button(page, "Start")
            page.locator('[data-state="RUNNING"]').first.wait_for(timeout=30_000)
            first = len(telemetry.snapshot())
            wait_until(
                lambda: len(telemetry.snapshot()) - first >= WALK_TICKS or bool(_faults(events)),
                TIMEOUT_S,
                f"{WALK_TICKS} ticks of walking",
            )
            _skip_if_the_machine_stalled(events, telemetry, emulator)
            assert not _faults(events), _faults(events)
            walked = telemetry.snapshot()[first:]
            currents = [abs(float(str(s["prosthesis_current_A"]))) for s in walked]
            angles_rad = [float(str(s["ankle_angle_rad"])) for s in walked]
            assert max(currents) > 1.0, "the drives carried no current"
            assert max(angles_rad) - min(angles_rad) > 0.2, "the ankle did not move a stride"
            page.get_by_text("late frames in").first.wait_for(timeout=10_000)

            _button(page, "Stop")
            page.locator('[data-state="STOPPED"]').first.wait_for(timeout=30_000)
            _skip_if_the_machine_stalled(events, telemetry, emulator)
            assert not _faults(events), _faults(events)
        finally:
            browser.close()
            for subscriber in subscribers:
                subscriber.undeclare()  # type: ignore[no-untyped-call]
