"""The lab network across machines, with the real processes: a lab of network namespaces
(tests/netns_biartic.py) holding the control PC (A: `biartic server --config rig.toml`),
the router (B: `biartic router --config router.toml`) and the operator's laptop (C, this
machine's own namespace: `biartic console --zenoh-config operator.json5`, a recorder,
headless Chromium on the console's page, this test's sessions), every link TLS with the
certificates of `biartic lab init`.

- Who may do what holds across the links: an observer and a client without the lab's
  certificate are refused kappa and start, an operator is not.
- The console walks the rig for a minute and a recorder on the laptop loses no tick.
- With loss, then delay, then a partition on the operator's link: the page's E-STOP
  reaches the server under loss and delay, the partition shows LINK LOST and the deadman
  stops the rig, the page shows the rig again after each, and the server's loop ticked
  on through all of it with no fault but the deadman (seen from beside it, on A).
- Two rigs on the router: the page switches between them, and an observer's wildcard
  E-STOP stops both.

Outcomes only, no timing thresholds. Skipped without root (network namespaces need it);
the page's tests also without Debian's `chromium`.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from playwright.sync_api import Browser, Locator, Page, expect, sync_playwright
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

from contract.bus import RigKeys
from contract.messages import Status
from recordings.session_reader import read_session
from tests.bus_helpers import free_port
from tests.child_stderr import StderrLines
from tests.netns_biartic import (
    HOSTS,
    LINKS,
    LabNetwork,
    ask,
    command,
    kappa,
    stop,
)
from tests.netns_lab import Lab, lab_fixture
from tests.netns_rig_watch import RigWatch
from tests.process_helpers import wait_http

pytestmark = pytest.mark.slow

RIG = "demo"
SECOND = "second"
RUN_S = 60.0
"""How long the console walks the rig while the laptop's recorder records it."""
PARTITION_S = 5.0
WAIT_MS = 60_000
"""How long the page is given to show something; never reached when all is well."""
CHROMIUM = shutil.which("chromium")

lab = lab_fixture(HOSTS, LINKS)


@dataclass
class Site:
    """The lab with its router, the first rig's server, the laptop's console and sessions."""

    network: LabNetwork
    router: StderrLines
    server: StderrLines
    watch: RigWatch
    """The first rig as its control PC sees it."""
    console_url: str
    operator: zenoh.Session
    observer: zenoh.Session

    def idle(self, rig: str = RIG, watch: RigWatch | None = None) -> None:
        """The rig back to idle (from whatever a test left), confirmed from the control PC."""
        watch = watch or self.watch
        status = watch.latest()
        if status is not None and status.state in ("running", "stopping"):
            command(self.operator, rig, "stop")
        elif status is not None and status.state in ("estop", "fault"):
            command(self.operator, rig, "reset")
        watch.wait_state("idle", time.monotonic() - 0.5)


@pytest.fixture(scope="module")
def site(lab: Lab, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    network = LabNetwork.create(lab, tmp_path_factory.mktemp("lab") / "lab", (RIG, SECOND))
    router = network.start_router()
    port = free_port()
    # the console loads viser while the server designs its controllers
    server = network.start_server(RIG)
    console = network.start_console(RIG, port)
    url = f"http://127.0.0.1:{port}"
    wait_http(url, console.process)
    watch = network.watch(RIG)
    operator, observer = network.session("operator"), network.session("observer")
    try:
        yield Site(network, router, server, watch, url, operator, observer)
    finally:
        operator.close()  # type: ignore[no-untyped-call]
        observer.close()  # type: ignore[no-untyped-call]


@pytest.fixture(scope="module")
def page(site: Site) -> Iterator[Page]:
    """The console's page in headless Chromium on the laptop, once it shows the rig."""
    if CHROMIUM is None:
        pytest.skip("no chromium on PATH (.ci/run installs it)")
    with sync_playwright() as playwright:
        browser: Browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        opened = browser.new_page(viewport={"width": 1400, "height": 900})
        opened.goto(site.console_url)
        opened.get_by_role("button", name="Start", exact=True).wait_for(timeout=WAIT_MS)
        yield opened
        browser.close()


def _button(page: Page, label: str) -> Locator:
    return page.get_by_role("button", name=label, exact=True)


def _shows_the_rig(page: Page, headline: str) -> None:
    """The page shows the rig's state and no warning that its data are stale or its
    server gone: the console has the rig again."""
    page.locator(f'[data-state="{headline}"]').first.wait_for(timeout=WAIT_MS)
    expect(page.get_by_text("LINK LOST")).to_have_count(0, timeout=WAIT_MS)
    expect(page.get_by_text("server not running")).to_have_count(0, timeout=WAIT_MS)


@pytest.mark.timeout(300)  # with the lab's start-up
def test_an_observer_and_a_stranger_are_refused_across_the_lab_an_operator_is_not(
    site: Site, tmp_path: Path
) -> None:
    """Their requests cross the laptop's link and stop at the router; the rig stays idle
    with its kappa, and the operator's same requests go through."""
    site.idle()
    keys = RigKeys(RIG)
    before = kappa(site.operator, RIG)
    wanted = 0.42 if before != 0.42 else 0.43
    asked_s = time.monotonic()
    stranger = zenoh.open(_without_certificate(site.network, tmp_path))
    try:
        for refused in (site.observer, stranger):
            assert ask(refused, keys.params, {"kappa": wanted}) == []
            assert ask(refused, keys.command, {"command": "start"}) == []
    finally:
        stranger.close()  # type: ignore[no-untyped-call]
    site.router.wait_line(r"refused Query \(ingress\) on biartic/demo/params.*observer")
    site.router.wait_line(r"refused a TLS link")
    assert kappa(site.operator, RIG) == before
    checked_s = time.monotonic()
    site.watch.wait_status(lambda status: True, "a status", checked_s)
    assert {status.state for status in site.watch.statuses_since(asked_s)} == {"idle"}
    # the operator's file, on the same link
    assert len(ask(site.operator, keys.params, {"kappa": wanted})) == 1
    assert kappa(site.operator, RIG) == wanted
    assert command(site.operator, RIG, "start")["ok"] is True
    site.watch.wait_state("running", checked_s)
    site.idle()


def _without_certificate(network: LabNetwork, tmp_path: Path) -> zenoh.Config:
    """The operator's file without its certificate and key, as a peer: it opens, and tries
    the router again and again, never getting a link."""
    config = json.loads(network.client_file("operator").read_text())
    tls = config["transport"]["link"]["tls"]
    del tls["connect_certificate_base64"], tls["connect_private_key_base64"]
    tls["enable_mtls"] = False
    config["mode"] = "peer"
    config["listen"]["endpoints"] = []
    path = tmp_path / "stranger.json5"
    path.write_text(json.dumps(config))
    return zenoh.Config.from_file(str(path))


@pytest.mark.timeout(300)
def test_the_console_walks_the_rig_and_a_recorder_on_the_laptop_loses_nothing(
    site: Site, page: Page, tmp_path: Path
) -> None:
    site.idle()
    out = tmp_path / "recordings"
    recorder = site.network.start_recorder(RIG, out)
    try:
        # its status crossed the router to the console: the recorder is linked
        page.get_by_text("waiting for start").first.wait_for(timeout=WAIT_MS)
        started_s = time.monotonic()
        _button(page, "Start").click()
        page.locator('[data-state="RUNNING"]').first.wait_for(timeout=WAIT_MS)
        page.get_by_text("● Recording").first.wait_for(timeout=WAIT_MS)
        time.sleep(RUN_S)
        _faults(site.watch.statuses_since(started_s), set())
        _button(page, "Stop").click()
        site.watch.wait_state("idle", started_s + RUN_S)
        # the recorder closed the session: the page says which file it was
        page.get_by_text(re.compile(r"last: demo_.*\.mcap")).first.wait_for(timeout=WAIT_MS)
    finally:
        stop(recorder)
    (path,) = sorted(out.glob("*.mcap"))
    session = read_session(path)
    result = session.metadata["biartic.result"]
    assert session.complete
    assert (result["gaps"], result["missing_ticks"], result["ended"]) == ("0", "0", "stopped")
    seqs = [sample.seq for sample in session.samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # every tick from the start to the end of the stop, as the control PC saw them
    states = [e for e in site.watch.events_since(started_s) if e.kind == "state"]
    running = next(e.seq for e in states if e.state == "running")
    idle = next(e.seq for e in states if e.state == "idle")
    assert seqs[0] <= running
    assert seqs[-1] >= idle
    # the file spans the minute of walking (t_s: the ticks' deadlines, on the loop's clock)
    assert session.samples[-1].t_s - session.samples[0].t_s >= RUN_S


def _impair(site: Site, spec: str) -> None:
    for dev in site.network.operator_devs:
        site.network.lab.netem(dev, spec)


def _clear(site: Site) -> None:
    for dev in site.network.operator_devs:
        site.network.lab.netem_clear(dev)


def _start_from_the_page(site: Site, page: Page, headline: str) -> None:
    """Reset (when stopped by E-STOP or a fault) and Start, on the page."""
    since_s = time.monotonic()
    if headline != "STOPPED":
        _button(page, "Reset").click()
        site.watch.wait_state("idle", since_s)
    _button(page, "Start").click()
    site.watch.wait_state("running", since_s)
    _shows_the_rig(page, "RUNNING")


@pytest.mark.timeout(300)
def test_the_console_rides_out_loss_delay_and_a_partition(site: Site, page: Page) -> None:
    site.idle()
    _shows_the_rig(page, "STOPPED")
    first_s = time.monotonic()
    _start_from_the_page(site, page, "STOPPED")
    for spec in ("loss 10%", "delay 100ms 20ms"):
        _impair(site, spec)
        try:
            pressed_s = time.monotonic()
            _button(page, "E-STOP").click()
            at_s, _ = site.watch.wait_state("estop", pressed_s)
            page.locator('[data-state="E-STOP"]').first.wait_for(timeout=WAIT_MS)
        finally:
            cleared_s = time.monotonic()
            _clear(site)
        assert at_s < cleared_s, f"E-STOP reached the server only after {spec} ended"
        _shows_the_rig(page, "E-STOP")
        _start_from_the_page(site, page, "E-STOP")

    # the partition: the rig runs, watched from the laptop's page and from the control PC
    operator_dev, _ = site.network.operator_devs
    partitioned_s = time.monotonic()
    site.network.lab.partition(operator_dev)
    healing_s = partitioned_s + PARTITION_S
    try:
        link_lost_shown = _shown_before(page, "LINK LOST", healing_s)
        # the deadman, while the link is still cut (the wait ends when the partition does)
        _, faulted = site.watch.wait_state("fault", partitioned_s, healing_s - time.monotonic())
        time.sleep(max(0.0, healing_s - time.monotonic()))
    finally:
        healed_s = time.monotonic()
        site.network.lab.heal(operator_dev)
    assert link_lost_shown, "the page did not say LINK LOST while the link was cut"
    assert [fault.split(":")[0] for fault in faulted.faults] == ["deadman"]
    _shows_the_rig(page, "FAULT")
    page.get_by_text(re.compile("deadman")).first.wait_for(timeout=WAIT_MS)

    # the loop never noticed: it ticked on through all of it, faulted by the deadman only
    during = site.watch.statuses_since(partitioned_s, healed_s)
    seqs = [status.seq for status in during]
    assert len(seqs) >= 2, "no status from the server while the link was cut"
    assert seqs == sorted(set(seqs)), seqs
    assert seqs[-1] > seqs[0]
    assert during[-1].seq > faulted.seq, "no tick after the deadman while the link was cut"
    _faults(site.watch.statuses_since(first_s), {"deadman"})
    _start_from_the_page(site, page, "FAULT")
    site.idle()


def _shown_before(page: Page, text: str, until_s: float) -> bool:
    """Whether the page showed `text` before time.monotonic() `until_s`."""
    try:
        page.get_by_text(text).first.wait_for(timeout=max(0.0, until_s - time.monotonic()) * 1000)
    except PlaywrightTimeoutError:
        return False
    return True


def _faults(statuses: list[Status], allowed: set[str]) -> None:
    """No fault in these statuses but those `allowed` (their codes), each of which came.
    A stall of the machine (not the network) shows as a fault of its own, `overruns`, or
    the simulated wearer's, and the message then says how late the loop woke."""
    faults = {fault for status in statuses for fault in status.faults}
    latest = statuses[-1].loop_since_start if statuses else None
    assert {fault.split(":")[0] for fault in faults} == allowed, (
        f"faults {sorted(faults)}; the loop since its start: {latest}"
    )


@pytest.mark.timeout(300)
def test_a_console_switches_between_two_rigs_and_a_wildcard_estop_stops_both(
    site: Site, page: Page
) -> None:
    site.idle()
    second = site.network.start_server(SECOND)
    try:
        watch = site.network.watch(SECOND)
        for rig in (SECOND, RIG):
            _switch_to(page, rig)
            expect(_exact_input(page, "Rig")).to_have_value(rig)
            _shows_the_rig(page, "STOPPED")
        # the second rig's deadman, armed by the console's heartbeats while it looked there,
        # fires while idle and disarms (its check runs every 50 ms, a status every 0.5 s):
        # once a status counts no console, the next one comes after it fired
        left_s = time.monotonic()
        counted_s, _ = watch.wait_status(lambda status: status.consoles == 0, "no console", left_s)
        watch.wait_status(lambda status: True, "the next status", counted_s)
        started_s = time.monotonic()
        for rig, rig_watch in ((RIG, site.watch), (SECOND, watch)):
            assert command(site.operator, rig, "start")["ok"] is True
            rig_watch.wait_state("running", started_s)
        replies = ask(site.observer, "biartic/*/estop")
        assert sorted(str(reply["state"]) for reply in replies) == ["estop", "estop"]
        for rig_watch in (site.watch, watch):
            rig_watch.wait_state("estop", started_s)
            states = [s.state for s in rig_watch.statuses_since(started_s)]
            assert "fault" not in states
        _shows_the_rig(page, "E-STOP")
        site.idle(SECOND, watch)
    finally:
        stop(second)
    site.idle()


def _exact_input(page: Page, label: str) -> Locator:
    """The input of the control labelled exactly `label` ("Rig" is part of other labels)."""
    exact = re.compile(f"^{re.escape(label)}$")
    row = page.locator("label").filter(has_text=exact).first.locator("xpath=ancestor::div[2]")
    return row.locator("input:not([type=hidden])").first


def _switch_to(page: Page, rig: str) -> None:
    """Pick the rig and wait for its details. viser throttles a page's GUI messages and
    may drop one of a burst, so a pick whose details do not come is made once more, as
    an operator would."""
    details = page.get_by_text(re.compile(f"Rig {rig} · server")).first
    _pick_rig(page, rig)
    try:
        details.wait_for(timeout=WAIT_MS // 4)
    except PlaywrightTimeoutError:
        _pick_rig(page, rig)
        details.wait_for(timeout=WAIT_MS)


def _pick_rig(page: Page, rig: str) -> None:
    _exact_input(page, "Rig").click()
    page.get_by_role("option", name=rig, exact=True).click(timeout=WAIT_MS)
