"""A console that holds an observer's certificate, on a real lab on loopback.

`biartic lab init` into a temporary directory, its router (`biartic router`, TLS and the
lab's access control), the rig's server from its file, and two real console processes
connected to the router: one with `--zenoh-config observer.json5`, one with
`operator.json5`. In headless Chromium (Debian's `chromium`, Playwright) the observer's
console, served on 127.0.0.1 where every browser of an operator's console gets the
controls, shows the observer note and neither the PIN box nor a control; its E-STOP
stops a rig an operator started; the server's `Status.consoles` counts the operator's
console only; and the router, whose stderr reports every refusal, reports none for the
observer's console (it sends no heartbeat the router would drop).
Skips where no `chromium` is on PATH (`.ci/run` installs it).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

import pytest
import zenoh

from console.observer_view import OBSERVER_NOTE
from contract.bus import RigKeys
from tests.bus_helpers import Collector, free_port
from tests.child_stderr import StderrLines
from tests.lab_processes import START_TIMEOUT_S, Lab, make_lab, running_lab_server, running_router
from tests.process_helpers import stop_process, wait_http, wait_until

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip("no chromium on PATH (.ci/run installs it)", allow_module_level=True)

from playwright.sync_api import Browser, Page, sync_playwright  # noqa: E402

RIG = "demo"
QUIET_WINDOW_S = 3.0
"""How long the observer's console runs before the router's refusals are read: a
console that sent heartbeats would have sent a dozen (one every 0.25 s)."""
WAIT_MS = 30_000
STATES = ", ".join(f'[data-state="{s}"]' for s in ("STOPPED", "RUNNING", "E-STOP"))
"""The status badge once the page shows the rig's status."""


@dataclass
class ObservedLab:
    """The lab's router and server, the two consoles, and an operator's Zenoh session."""

    lab: Lab
    router: StderrLines
    observer_url: str
    observer_ready_s: float
    """time.monotonic() when the observer's console served its page with the rig alive."""
    operator: zenoh.Session
    statuses: Collector

    def command(self, name: str) -> dict[str, object]:
        body = json.dumps({"command": name}).encode()
        replies = self.operator.get(
            RigKeys(RIG).command, payload=body, attachment=b"test", timeout=10.0
        )
        for reply in replies:
            assert reply.ok is not None, "the operator's command was answered with an error"
            decoded = json.loads(reply.ok.payload.to_bytes())
            assert isinstance(decoded, dict)
            return decoded
        raise AssertionError(f"no reply to {name}")

    def statuses_since(self, count: int) -> list[dict[str, object]]:
        return self.statuses.snapshot()[count:]

    def state(self) -> str:
        statuses = self.statuses.snapshot()
        return str(statuses[-1]["state"]) if statuses else ""


@contextmanager
def running_console(lab: Lab, role: str, port: int) -> Iterator[StderrLines]:
    """`biartic console --zenoh-config <role>.json5` on 127.0.0.1:`port`."""
    argv = [
        sys.executable, "-m", "biartic", "console", "--rig", RIG,
        "--zenoh-config", str(lab.client_file(role)), "--port", str(port),
    ]  # fmt: skip
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    process = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    try:
        yield StderrLines(process, START_TIMEOUT_S)
    finally:
        stop_process(process)


@pytest.fixture(scope="module")
def observed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ObservedLab]:
    lab = make_lab(tmp_path_factory.mktemp("lab") / "lab")
    observer_port, operator_port = free_port(), free_port()
    with ExitStack() as stack:
        router = stack.enter_context(running_router(lab))
        # the consoles load viser while the server designs its controllers
        observer = stack.enter_context(running_console(lab, "observer", observer_port))
        stack.enter_context(running_console(lab, "operator", operator_port))
        stack.enter_context(running_lab_server(lab, RIG))
        operator = lab.session("operator")
        stack.callback(operator.close)
        statuses = Collector()
        subscriber = operator.declare_subscriber(RigKeys(RIG).status, statuses.add_json)
        stack.callback(subscriber.undeclare)
        observer.wait_line(r"biartic console: http://127\.0\.0\.1")
        url = f"http://127.0.0.1:{observer_port}"
        wait_http(url, observer.process)
        wait_until(statuses.snapshot, START_TIMEOUT_S, "the rig's status")
        yield ObservedLab(lab, router, url, time.monotonic(), operator, statuses)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        yield launched
        launched.close()


def _open(browser: Browser, url: str) -> Page:
    """The observer console's page, once it shows the rig's status (and so would show an
    operator's controls, which are built from it)."""
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(url)
    page.locator(STATES).first.wait_for(timeout=WAIT_MS)
    return page


def test_the_page_says_observer_and_offers_no_pin_box_and_no_controls(
    observed: ObservedLab, browser: Browser
) -> None:
    page = _open(browser, observed.observer_url)
    try:
        page.get_by_text("Observer's certificate.").first.wait_for(timeout=WAIT_MS)
        assert "watch the rig and E-STOP it, nothing else" in OBSERVER_NOTE
        page.get_by_text("watch the rig and E-STOP it, nothing else").first.wait_for()
        page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=WAIT_MS)
        assert page.get_by_text("Operator PIN").count() == 0
        assert page.get_by_role("button", name="Unlock controls").count() == 0
        for button in ("Start", "Stop", "Reset", "Marker", "Calibrate"):
            assert page.get_by_role("button", name=button, exact=True).count() == 0, button
        assert page.get_by_text("Allocation κ").count() == 0
        assert page.get_by_role("checkbox", name="Record").count() == 0
    finally:
        page.close()


def test_its_estop_stops_a_rig_an_operator_started(observed: ObservedLab, browser: Browser) -> None:
    page = _open(browser, observed.observer_url)
    try:
        observed.command("reset")
        assert observed.command("start")["state"] == "running"
        page.locator('[data-state="RUNNING"]').wait_for(timeout=WAIT_MS)
        page.get_by_role("button", name="E-STOP", exact=True).click()
        wait_until(lambda: observed.state() == "estop", 20.0, "the rig in estop")
        page.locator('[data-state="E-STOP"]').wait_for(timeout=WAIT_MS)
        assert observed.command("marker")["state"] == "estop"  # latched until a reset
    finally:
        observed.command("reset")
        page.close()


def test_only_the_operators_console_counts_as_a_console(observed: ObservedLab) -> None:
    wait_until(
        lambda: observed.statuses.snapshot()[-1]["consoles"] == 1,
        20.0,
        "the operator's console counted",
    )  # the fixture waited for a first status
    seen = len(observed.statuses.snapshot())
    wait_until(lambda: len(observed.statuses_since(seen)) >= 4, 10.0, "four more statuses")
    assert [s["consoles"] for s in observed.statuses_since(seen)][:4] == [1, 1, 1, 1]


def test_the_router_reports_no_refusal_of_the_observers_heartbeat(
    observed: ObservedLab,
) -> None:
    remaining_s = QUIET_WINDOW_S - (time.monotonic() - observed.observer_ready_s)
    if remaining_s > 0:
        time.sleep(remaining_s)  # an absence: nothing to wait for but the window
    lines = observed.router.refresh()
    assert any("biartic router: listening on" in line for line in lines)
    # only the observer's: Zenoh's access control also judges every kind of message on a
    # key a client merely declares, and the router reports those verdicts too (the
    # operator's console's own heartbeat key among them, for the replies it never sends)
    observers_heartbeat = re.compile(r"refused .* on biartic/\S+/heartbeat/\S+: .* for observer")
    assert [line for line in lines if observers_heartbeat.search(line)] == []
