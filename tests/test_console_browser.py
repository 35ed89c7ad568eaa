"""The console in headless Chromium (Debian's `chromium`, driven by Playwright) against a
real `biartic up`: it renders, its controls reach the server, rejections show, E-STOP is
never lost in a burst of slider moves, observers cannot control, browsers stay in sync.
Skips cleanly where no `chromium` is on PATH (`.ci/run` installs it).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.bus_helpers import Collector, free_port
from tests.process_helpers import (
    START_TIMEOUT_S,
    WALKING_STALL_LIMIT,
    stop_process,
    wait_http,
    wait_until,
)

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

from playwright.sync_api import Browser, Locator, Page, expect, sync_playwright  # noqa: E402


@dataclass
class Bench:
    """`biartic up` with its console, and a plain Zenoh client of its server."""

    process: subprocess.Popen[bytes]
    session: zenoh.Session
    keys: RigKeys
    url: str
    telemetry: Collector
    status: Collector

    def get(self, key: str, payload: object | None = None) -> tuple[bool, dict[str, object]]:
        body = None if payload is None else json.dumps(payload).encode()
        for reply in self.session.get(key, payload=body, attachment=b"test", timeout=10.0):
            if reply.ok is not None:
                return True, json.loads(reply.ok.payload.to_bytes())
            assert reply.err is not None
            return False, json.loads(reply.err.payload.to_bytes())
        raise AssertionError(f"no reply from {key}")

    def command(self, name: str) -> dict[str, object]:
        ok, reply = self.get(self.keys.command, {"command": name})
        assert ok
        return reply

    def state(self) -> str:
        return str(self.command("marker")["state"])

    def param(self, name: str) -> float:
        _, params = self.get(self.keys.params)
        value = params[name]
        assert isinstance(value, dict)
        return float(value["value"])

    def latest_kappa(self) -> float:
        samples = self.telemetry.snapshot()
        return float(str(samples[-1]["kappa"])) if samples else -1.0


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    port, http_port = free_port(), free_port()
    sessions = tmp_path_factory.mktemp("sessions")
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = [
        sys.executable, "-m", "biartic", "up", "--rig", "browser", "--port", str(http_port),
        *WALKING_STALL_LIMIT,
        "--endpoint", endpoint, "--record", "--out", str(sessions),
    ]  # fmt: skip
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    keys = RigKeys("browser")
    telemetry, status = Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.telemetry, telemetry.add_json),
        session.declare_subscriber(keys.status, status.add_json),
    ]
    try:
        url = f"http://127.0.0.1:{http_port}"
        wait_http(url, process)
        wait_until(lambda: len(status.snapshot()) > 0, START_TIMEOUT_S)
        yield Bench(process, session, keys, url, telemetry, status)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(process)
        session.close()  # type: ignore[no-untyped-call]


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        yield launched
        launched.close()


def _open(browser: Browser, url: str) -> Page:
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(url)
    page.get_by_text("Allocation κ").first.wait_for(timeout=60_000)
    return page


def _row(page: Page, label: str) -> Locator:
    """The GUI row of a labelled control (viser: a label, then the input or slider)."""
    return page.locator("label", has_text=label).first.locator("xpath=ancestor::div[2]")


def _input(page: Page, label: str) -> Locator:
    return _row(page, label).locator("input:not([type=hidden])").first


def _type_into(page: Page, label: str, value: str) -> None:
    box = _input(page, label)
    box.fill(value)
    box.press("Enter")


def test_page_renders_the_leg_and_the_plots(bench: Bench, browser: Browser, tmp_path: Path) -> None:
    page = _open(browser, bench.url)
    try:
        page.locator("canvas").first.wait_for(timeout=30_000)
        page.locator(".uplot").nth(4).wait_for(timeout=30_000)
        for title in ("Ankle torque [Nm]", "Ankle angle [deg]", "Bowden force [N]",
                      "Knee torque [Nm]", "Gait phase [-]"):  # fmt: skip
            assert page.get_by_text(title).count() >= 1
        for label in ("Start", "Stop", "E-STOP", "Reset", "Marker", "Calibrate"):
            assert page.get_by_role("button", name=label, exact=True).count() >= 1
        page.wait_for_timeout(2000)
        shot = tmp_path / "console.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 30_000  # a real picture, not a blank page
    finally:
        page.close()


def test_moving_kappa_changes_kappa_in_telemetry(bench: Bench, browser: Browser) -> None:
    page = _open(browser, bench.url)
    try:
        _type_into(page, "Allocation κ", "0.55")
        wait_until(lambda: abs(bench.latest_kappa() - 0.55) < 1e-9)
        assert bench.param("kappa") == 0.55
    finally:
        page.close()


def test_an_out_of_range_value_is_rejected_and_shown(bench: Bench, browser: Browser) -> None:
    page = _open(browser, bench.url)
    try:
        before = bench.param("user_mass_kg")
        _type_into(page, "User mass [kg]", "500")
        page.get_by_text("Rejected").first.wait_for(timeout=10_000)
        assert "user_mass_kg" in page.get_by_text("Rejected").first.inner_text()
        assert bench.param("user_mass_kg") == before
    finally:
        page.close()


def test_estop_between_slider_moves_is_never_lost(bench: Bench, browser: Browser) -> None:
    page = _open(browser, bench.url)
    slider = _row(page, "Allocation κ").get_by_role("slider")
    estop = page.get_by_role("button", name="E-STOP", exact=True)
    stopped = 0
    try:
        for attempt in range(20):
            bench.command("reset")
            assert bench.command("start")["state"] == "running", attempt
            slider.focus()
            slider.press("ArrowRight")
            page.wait_for_timeout(10)
            estop.click()
            page.wait_for_timeout(10)
            slider.press("ArrowLeft")
            try:
                wait_until(lambda: bench.state() == "estop", timeout_s=5.0)
                stopped += 1
            except AssertionError:
                pass
        assert stopped == 20
    finally:
        bench.command("reset")
        page.close()


def test_two_browsers_stay_in_sync(bench: Bench, browser: Browser) -> None:
    first, second = _open(browser, bench.url), _open(browser, bench.url)
    try:
        _type_into(first, "Ankle stiffness k_A [Nm/rad/kg]", "5.5")
        wait_until(lambda: bench.param("ankle_stiffness_Nm_per_rad_kg") == 5.5)
        box = _input(second, "Ankle stiffness k_A [Nm/rad/kg]")
        wait_until(lambda: box.input_value() in {"5.5", "5.50"}, timeout_s=10.0)
    finally:
        first.close()
        second.close()


def test_the_record_toggle_and_the_recorder_state_show_in_the_page(
    bench: Bench, browser: Browser
) -> None:
    page = _open(browser, bench.url)
    page.get_by_text("waiting for start").first.wait_for(timeout=20_000)
    record = page.get_by_role("checkbox", name="Record")
    assert record.is_checked()
    bench.command("start")
    page.get_by_text("Recording").first.wait_for(timeout=20_000)
    record.click()  # off: the session ends now, the file stays
    page.get_by_text("Recorder off").first.wait_for(timeout=20_000)
    assert not record.is_checked()
    record.click()  # on again while running: a new session starts at once
    page.get_by_text("Recording").first.wait_for(timeout=20_000)
    bench.command("stop")
    page.get_by_text("waiting for start").first.wait_for(timeout=20_000)
    page.close()


def test_the_calibrate_button_calibrates_the_idle_rig(bench: Bench, browser: Browser) -> None:
    events = Collector()
    subscriber = bench.session.declare_subscriber(bench.keys.events, events.add_json)
    page = _open(browser, bench.url)
    try:
        bench.command("stop")
        bench.command("reset")
        wait_until(lambda: bench.state() == "idle")
        page.get_by_role("button", name="Calibrate", exact=True).click()

        def done() -> list[str]:
            details = [str(e["detail"]) for e in events.snapshot() if e["kind"] == "calibration"]
            return [d for d in details if d.startswith(("calibration done", "calibration failed"))]

        wait_until(lambda: bool(done()), timeout_s=10.0)
        assert done() == ["calibration done: kept in memory only"]
        page.get_by_text("calibration done").first.wait_for(timeout=10_000)  # in the events
        wait_until(lambda: _calibration(bench).startswith("taken "), timeout_s=5.0)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        page.close()


def _calibration(bench: Bench) -> str:
    statuses = bench.status.snapshot()
    drivers = statuses[-1]["drivers"] if statuses else {}
    return str(drivers.get("calibration", "")) if isinstance(drivers, dict) else ""


@dataclass
class Observed:
    """A console on 127.0.0.2 whose operator PIN comes from the rig's config file."""

    url: str
    host: str
    port: int


@pytest.fixture(scope="module")
def observed(bench: Bench, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Observed]:
    config = tmp_path_factory.mktemp("rig") / "RIG.toml"
    config.write_text('[rig]\nname = "browser"\n[console]\noperator_pin = "4321"\n')
    http_port = free_port()
    argv = [
        sys.executable, "-m", "biartic", "console", "--config", str(config),
        "--connect", _endpoint_of(bench), "--host", "127.0.0.2", "--port", str(http_port),
    ]  # fmt: skip
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    try:
        url = f"http://127.0.0.2:{http_port}"
        wait_http(url, process)
        yield Observed(url, "127.0.0.2", http_port)
    finally:
        stop_process(process)


def _unlock(page: Page, pin: str) -> None:
    _type_into(page, "Operator PIN", pin)
    page.get_by_role("button", name="Unlock controls").click()


def test_an_observer_without_the_pin_cannot_control(observed: Observed, browser: Browser) -> None:
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(observed.url)
    page.get_by_text("Operator PIN").first.wait_for(timeout=60_000)
    assert page.get_by_text("Allocation κ").count() == 0
    assert page.get_by_role("button", name="E-STOP", exact=True).count() == 0
    _unlock(page, "0000")
    page.get_by_text("Wrong PIN").first.wait_for(timeout=10_000)
    assert page.get_by_text("Allocation κ").count() == 0
    _unlock(page, "4321")  # the PIN of the rig's config file
    page.get_by_text("Allocation κ").first.wait_for(timeout=10_000)
    page.close()


class _HandMadeClient:
    """A websocket client of viser written by hand: it sends whatever it likes."""

    def __init__(self, observed: Observed) -> None:
        import viser  # noqa: PLC0415
        from websockets.sync.client import connect  # noqa: PLC0415
        from websockets.typing import Subprotocol  # noqa: PLC0415

        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self.socket = connect(f"ws://{observed.host}:{observed.port}", subprotocols=[protocol])
        self.labels: dict[str, str] = {}
        """label -> uuid of every GUI component the console sent this client."""
        # viser counts a client as connected at its first camera message, as a page sends
        self._send({
            "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (0.0, -3.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
            "image_height": 900, "image_width": 1400, "look_at": (0.0, 0.0, 0.5),
            "up_direction": (0.0, 0.0, 1.0),
        })  # fmt: skip

    def read(self, seconds: float) -> bool:
        """Take what arrives for `seconds`; True (for waiting on it in one expression)."""
        from bench.viser_frames import decode_frame  # noqa: PLC0415

        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.socket.recv(timeout=left)
            except TimeoutError:
                return True
            if not isinstance(frame, bytes):
                continue
            for message in decode_frame(frame).messages:
                props = message.get("props")
                if "uuid" in message and isinstance(props, dict) and "label" in props:
                    self.labels[str(props["label"])] = str(message["uuid"])
        return True

    def send_value(self, uuid: str, value: object) -> None:
        self._send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def _send(self, message: dict[str, object]) -> None:
        import msgspec  # noqa: PLC0415

        self.socket.send(msgspec.msgpack.encode(message))

    def close(self) -> None:
        self.socket.close()


def test_a_hand_made_websocket_client_cannot_control_without_the_pin(
    bench: Bench, observed: Observed, browser: Browser
) -> None:
    operator = browser.new_page(viewport={"width": 1400, "height": 900})
    operator.goto(observed.url)
    operator.get_by_text("Operator PIN").first.wait_for(timeout=60_000)
    _unlock(operator, "4321")
    operator.get_by_text("Allocation κ").first.wait_for(timeout=10_000)
    label = operator.locator("label", has_text="Allocation κ").first
    operators_kappa = label.get_attribute("for")
    assert operators_kappa
    forged = _HandMadeClient(observed)
    try:
        forged.read(5.0)
        assert "Operator PIN" in forged.labels
        assert not {"Allocation κ", "Start", "E-STOP", "Record", "Rig"} & set(forged.labels)
        # the operator's own slider, by its id, from a client without the PIN
        forged.send_value(operators_kappa, 0.91)
        forged.send_value(forged.labels["Unlock controls"], True)  # no PIN typed
        forged.read(3.0)
        assert bench.param("kappa") != 0.91
        assert "Allocation κ" not in forged.labels
        # the same client with the PIN gets controls, and they work: the path is real
        forged.send_value(forged.labels["Operator PIN"], "4321")
        forged.send_value(forged.labels["Unlock controls"], True)
        wait_until(lambda: forged.read(0.5) and "Allocation κ" in forged.labels)
        forged.send_value(forged.labels["Allocation κ"], 0.91)
        wait_until(lambda: bench.param("kappa") == 0.91)
    finally:
        forged.close()
        operator.close()
        bench.get(bench.keys.params, {"kappa": 0.3})


def _endpoint_of(bench: Bench) -> str:
    argv = bench.process.args
    assert isinstance(argv, list)
    return str(argv[argv.index("--endpoint") + 1])


def _exact_input(page: Page, label: str) -> Locator:
    """The input of the control labelled exactly `label` ("Rig" is part of other labels)."""
    exact = re.compile(f"^{re.escape(label)}$")
    row = page.locator("label").filter(has_text=exact).first.locator("xpath=ancestor::div[2]")
    return row.locator("input:not([type=hidden])").first


def _pick_rig(page: Page, rig: str) -> None:
    _exact_input(page, "Rig").click()
    page.get_by_role("option", name=rig, exact=True).click()


def test_the_console_switches_to_a_replay_next_to_the_server_and_back(
    bench: Bench, browser: Browser, tmp_path: Path
) -> None:
    """Last in the file: it moves the shared console to another rig (and back)."""
    from tests.test_console_replay import write_constant  # noqa: PLC0415

    walk = write_constant(tmp_path / "walk.mcap", 5.0)
    # connected to the server and listening too: Zenoh peers do not pass on each other's
    # traffic, so the console reaches the replay at the address the server gossips
    argv = [
        sys.executable, "-m", "biartic", "replay", str(walk), "--paused",
        "--rig", "browser-replay", "--connect", _endpoint_of(bench),
        "--listen", f"tcp/127.0.0.1:{free_port()}",
    ]  # fmt: skip
    replay = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    page = _open(browser, bench.url)
    try:
        rig = _exact_input(page, "Rig")
        expect(rig).to_have_value("browser")
        rig.click()  # the replay, connected to the server only, is listed too
        page.get_by_role("option", name="browser-replay", exact=True).wait_for(timeout=60_000)
        page.keyboard.press("Escape")
        assert bench.command("start")["state"] == "running"
        _pick_rig(page, "browser-replay")  # refused while the rig runs
        page.get_by_text("rig browser is running: stop it before switching").wait_for()
        expect(rig).to_have_value("browser")
        bench.command("stop")
        wait_until(lambda: bench.state() == "idle")
        _pick_rig(page, "browser-replay")
        page.locator('[data-state="REPLAY"]').wait_for(timeout=20_000)
        page.get_by_text("walk.mcap · 0.0 / 20.0 s").first.wait_for()
        assert page.get_by_role("button", name="Start", exact=True).count() == 0
        _pick_rig(page, "browser")
        page.locator('[data-state="STOPPED"]').wait_for(timeout=20_000)
        page.get_by_role("button", name="Start", exact=True).wait_for()
        assert page.get_by_text("walk.mcap").count() == 0
    finally:
        page.close()
        bench.command("reset")
        replay.send_signal(signal.SIGINT)
        try:
            replay.wait(15.0)
        except subprocess.TimeoutExpired:
            replay.kill()
            replay.wait()
