"""`biartic up --config examples/testrobot.toml`: the console shows and steers the robot.

The server and the console as `biartic up` starts them, separate processes on loopback,
and headless Chromium (Debian's `chromium`, driven by Playwright) on the console, as an
operator uses it: the page draws the robot and offers Home while Start waits for it;
Home homes the robot (the status says homed), Start walks it (the carriage and the thigh
move in the server's telemetry and the page says RUNNING), and E-STOP latches zero
volts. (The robot's parameter sets: tests/test_testrobot_server.py.) Skips cleanly where no
`chromium` is on PATH (`.ci/run` installs it).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.bus_helpers import Collector, free_port
from tests.process_helpers import stop_process, wait_http, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

from playwright.sync_api import Page, expect, sync_playwright  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "testrobot.toml"
HOMING_TIMEOUT_S = 90.0
WALK_TICKS = 3000
"""3 s of walking: more than two strides at 1 m/s."""


@pytest.fixture
def robot_up() -> Iterator[tuple[str, zenoh.Session, RigKeys]]:
    port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = [
        sys.executable, "-m", "biartic", "up", "--config", str(EXAMPLE),
        "--port", str(http_port), "--endpoint", endpoint,
    ]  # fmt: skip
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        url = f"http://127.0.0.1:{http_port}"
        wait_http(url, process)
        yield url, session, RigKeys("testrobot")
    finally:
        stop_process(process)
        session.close()  # type: ignore[no-untyped-call]


def _latest(collector: Collector) -> dict[str, object]:
    items = collector.snapshot()
    return items[-1] if items else {}


def _homed(status: Collector) -> bool:
    drivers = _latest(status).get("drivers")
    return isinstance(drivers, dict) and drivers.get("homed") == "yes"


def _button(page: Page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def test_the_console_homes_walks_and_stops_the_robot(
    robot_up: tuple[str, zenoh.Session, RigKeys],
) -> None:
    url, session, keys = robot_up
    telemetry, status, events = Collector(), Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.telemetry_batch, telemetry.add_json),
        session.declare_subscriber(keys.status, status.add_json),
        session.declare_subscriber(keys.events, events.add_json),
    ]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.get_by_text("Vertical bias").first.wait_for(timeout=60_000)
            start = page.get_by_role("button", name="Start", exact=True)
            expect(start).to_be_disabled(timeout=30_000)  # not homed

            _button(page, "Home")
            wait_until(lambda: _homed(status), HOMING_TIMEOUT_S, "the robot homed")
            wait_until(lambda: _latest(status).get("state") == "idle", 10.0, "idle after homing")
            expect(start).to_be_enabled(timeout=30_000)

            _button(page, "Start")
            page.locator('[data-state="RUNNING"]').first.wait_for(timeout=30_000)
            first = len(telemetry.snapshot())
            wait_until(
                lambda: len(telemetry.snapshot()) - first >= WALK_TICKS,
                60.0,
                f"{WALK_TICKS} ticks of walking",
            )
            walked = telemetry.snapshot()[first:]
            carriage_m = [float(str(s["carriage_m"])) for s in walked]
            thigh_rad = [float(str(s["thigh_angle_rad"])) for s in walked]
            assert max(carriage_m) - min(carriage_m) > 0.02, "the hip did not ride up and down"
            assert max(thigh_rad) - min(thigh_rad) > 0.3, "the thigh did not swing"
            assert not [e for e in events.snapshot() if e["kind"] == "fault"]

            _button(page, "E-STOP")
            wait_until(lambda: _latest(status).get("state") == "estop", 10.0, "estop")
            estop_seq = int(str(_latest(status)["seq"]))
            wait_until(
                lambda: int(str(telemetry.snapshot()[-1]["seq"])) > estop_seq + 20, 10.0, "ticks"
            )
            after = [s for s in telemetry.snapshot() if int(str(s["seq"])) > estop_seq]
            assert all(s["vertical_voltage_V"] == 0.0 for s in after)
            assert all(s["rotary_voltage_V"] == 0.0 for s in after)
        finally:
            browser.close()
            for subscriber in subscribers:
                subscriber.undeclare()  # type: ignore[no-untyped-call]
