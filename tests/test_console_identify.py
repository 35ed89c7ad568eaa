"""The console's "Identify" folder: an experiment chosen, confirmed, watched and fitted.

Against a real simulated `biartic up` in headless Chromium (Debian's `chromium`; the
browser tests skip without it): bowden-steps runs after "Yes, run", its progress shows,
and its fitted values show when it ends; an amplitude beyond the server's maximum shows
the server's refusal and the rig stays idle; "Cancel" sends nothing. Without a browser:
how the capture keeps an experiment's samples and what the page says of its events.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh
from playwright.sync_api import Browser, Page, sync_playwright

from console.experiment_capture import (
    PREROLL_TICKS,
    ExperimentCapture,
    pose_request,
    progress_line,
)
from console.identify_panel import question_markdown
from contract.bus import RigKeys, zenoh_config
from contract.experiments import ExperimentName, ExperimentPhase, Pose, experiment_detail
from contract.messages import Event
from contract.states import EventKind
from server.experiments.catalogue import EXPERIMENTS
from tests.bus_helpers import Collector, free_port
from tests.process_helpers import (
    START_TIMEOUT_S,
    WALKING_STALL_LIMIT,
    stop_process,
    wait_http,
    wait_until,
)
from tests.session_files import sample

CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH")
BOWDEN = ExperimentName.BOWDEN_STEPS


# --- what the page says, and what the capture keeps --------------------------------------


def _event(seq: int, phase: ExperimentPhase, text: str, name: str = BOWDEN) -> Event:
    detail = experiment_detail(phase, ExperimentName(name), text)
    return Event(seq=seq, kind=EventKind.EXPERIMENT, detail=detail, t_s=seq / 1000.0)


def test_the_progress_line_names_the_experiment_and_its_step() -> None:
    step = experiment_detail(ExperimentPhase.STEP, BOWDEN, " 3 of 6: +0.450 A for 1 s")
    assert progress_line(step) == "bowden-steps: step 3 of 6: +0.450 A for 1 s"
    begin = experiment_detail(ExperimentPhase.BEGIN, BOWDEN, ": 0.6 A: With the cable...")
    assert progress_line(begin) == "bowden-steps: started at 0.6 A"
    end = experiment_detail(ExperimentPhase.END, BOWDEN, ": stopped by console-1")
    assert progress_line(end) == "bowden-steps: ended: stopped by console-1"
    assert progress_line("idle -> running") == "idle -> running"


def test_a_pose_request_is_told_apart_from_a_pose_taken() -> None:
    name = ExperimentName.CABLE_SPRING
    asked = experiment_detail(
        ExperimentPhase.POSE, name, " 2 of 2: standing-knee-bent: stand still; confirm when ready"
    )
    assert pose_request(asked) == "part 2 of 2: standing-knee-bent: stand still"
    taken = experiment_detail(ExperimentPhase.POSE, name, ": standing-knee-bent taken (console)")
    assert pose_request(taken) == ""
    assert pose_request(experiment_detail(ExperimentPhase.STEP, name, " 1 of 6: x")) == ""


def test_the_question_names_the_amplitude_and_every_pose() -> None:
    text = question_markdown(EXPERIMENTS[ExperimentName.CABLE_SPRING], 250.0)
    assert "Run cable-spring at 250 N? The rig will move: poses standing-knee-straight" in text
    assert str(Pose.STANDING_KNEE_BENT) in text


def test_the_capture_keeps_every_sample_from_begin_to_end_once() -> None:
    now = [0.0]
    capture = ExperimentCapture(clock=lambda: now[0])
    capture.add_samples([sample(seq) for seq in range(0, 1000)])
    # the batch with the begin's tick beat the begin event here
    capture.add_samples([sample(seq) for seq in range(1000, 1010)])
    capture.add_event(_event(1005, ExperimentPhase.BEGIN, ": 0.6 A: ..."))
    assert capture.running == BOWDEN
    capture.add_samples([sample(seq) for seq in range(1005, 1500)])  # overlaps: kept once
    capture.add_event(_event(1600, ExperimentPhase.END, ": done"))
    assert capture.take_finished() is None  # the samples up to the end's tick are not in
    capture.add_samples([sample(seq) for seq in range(1500, 1610)])
    run = capture.take_finished()
    assert run is not None
    assert run.done
    assert run.seen_begin
    seqs = [s.seq for s in run.samples]
    assert seqs == list(range(1005 - PREROLL_TICKS, 1610))
    assert run.missing == 0
    assert run.events[0].detail.startswith("begin bowden-steps")
    assert capture.take_finished() is None  # handed over once


def test_the_capture_skips_pose_waits_and_gives_up_on_a_missing_tail() -> None:
    now = [0.0]
    capture = ExperimentCapture(clock=lambda: now[0])
    name = ExperimentName.CABLE_SPRING
    capture.add_event(_event(0, ExperimentPhase.BEGIN, ": 200 N: ...", name))
    capture.add_samples([sample(seq) for seq in range(0, 100)])
    capture.add_event(
        _event(100, ExperimentPhase.POSE, " 1 of 2: x: attach; confirm when ready", name)
    )
    capture.add_samples([sample(seq) for seq in range(100, 5000)])  # the operator takes it
    capture.add_event(_event(5000, ExperimentPhase.POSE, ": x taken (console)", name))
    capture.add_samples([sample(seq) for seq in range(5000, 5200)])
    capture.add_event(_event(5300, ExperimentPhase.END, ": aborted: overruns", name))
    assert capture.take_finished() is None  # ticks 5200-5300 may still come
    now[0] = 10.0
    run = capture.take_finished()
    assert run is not None
    assert run.outcome == "aborted: overruns"
    assert not run.done
    assert [s.seq for s in run.samples] == [*range(0, 100), *range(5000, 5200)]


def test_a_console_that_came_during_an_experiment_says_so() -> None:
    capture = ExperimentCapture()
    capture.add_event(_event(10, ExperimentPhase.STEP, " 2 of 6: -0.300 A for 1 s"))
    assert capture.running == BOWDEN
    capture.add_event(_event(20, ExperimentPhase.END, ": done"))
    run = capture.take_finished()
    assert run is not None
    assert run.done
    assert not run.seen_begin
    assert run.samples == ()


# --- in the browser ------------------------------------------------------------------------


@dataclass
class Rig:
    process: subprocess.Popen[bytes]
    session: zenoh.Session
    keys: RigKeys
    url: str
    events: Collector
    status: Collector

    def state(self) -> str:
        statuses = self.status.snapshot()
        return str(statuses[-1]["state"]) if statuses else ""

    def experiment_events(self) -> list[str]:
        return [str(e["detail"]) for e in self.events.snapshot() if e["kind"] == "experiment"]


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = [
        sys.executable, "-m", "biartic", "up", "--rig", "identify", "--port", str(http_port),
        *WALKING_STALL_LIMIT, "--endpoint", endpoint,
    ]  # fmt: skip
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    keys = RigKeys("identify")
    events, status = Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.events, events.add_json),
        session.declare_subscriber(keys.status, status.add_json),
    ]
    try:
        url = f"http://127.0.0.1:{http_port}"
        wait_http(url, process)
        wait_until(lambda: len(status.snapshot()) > 0, START_TIMEOUT_S)
        yield Rig(process, session, keys, url, events, status)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(process)
        session.close()  # type: ignore[no-untyped-call]


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if CHROMIUM is None:
        pytest.skip("no chromium on PATH")
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        yield launched
        launched.close()


def _open_identify(browser: Browser, url: str) -> Page:
    from tests.test_console_browser import _open  # noqa: PLC0415

    page = _open(browser, url)
    page.get_by_role("button", name="Run experiment", exact=True).wait_for(timeout=60_000)
    return page


def _choose(page: Page, name: str) -> None:
    from tests.test_console_browser import _exact_input  # noqa: PLC0415

    _exact_input(page, "Experiment").click()
    page.get_by_role("option", name=name, exact=True).click()


def _ask_and_answer(page: Page, question: str, answer: str) -> None:
    page.get_by_role("button", name="Run experiment", exact=True).click()
    page.get_by_text(question).first.wait_for(timeout=10_000)
    page.get_by_role("button", name=answer, exact=True).click()


@needs_chromium
def test_an_experiment_confirmed_runs_and_its_fit_shows(rig: Rig, browser: Browser) -> None:
    page = _open_identify(browser, rig.url)
    try:
        _choose(page, BOWDEN)
        page.get_by_text("Bowden actuator current steps.").first.wait_for(timeout=10_000)
        _ask_and_answer(page, "Run bowden-steps at 0.6 A? The rig will move", "Yes, run")
        wait_until(lambda: "begin bowden-steps: 0.6 A" in " ".join(rig.experiment_events()))
        page.get_by_text("bowden-steps: step").first.wait_for(timeout=30_000)
        page.get_by_role("button", name="Stop experiment", exact=True).wait_for()
        wait_until(lambda: "end bowden-steps: done" in rig.experiment_events(), timeout_s=90.0)
        values = page.get_by_text("motor_inertia_kg_m2").first
        values.wait_for(timeout=60_000)
        assert "+/-" in values.inner_text()
        assert "J/c" in page.locator("body").inner_text()
        assert page.get_by_text("no fit").count() == 0
        widths = "Array.from(document.images).map(i => i.naturalWidth)"
        wait_until(lambda: max(page.evaluate(widths), default=0) > 500, what="the fit's figure")
        assert rig.state() == "idle"
    finally:
        page.close()


@needs_chromium
def test_a_refused_experiment_shows_the_servers_reason(rig: Rig, browser: Browser) -> None:
    from tests.test_console_browser import _type_into  # noqa: PLC0415

    page = _open_identify(browser, rig.url)
    try:
        wait_until(lambda: rig.state() == "idle")
        _choose(page, BOWDEN)
        page.get_by_text("Bowden actuator current steps.").first.wait_for(timeout=10_000)
        before = len(rig.experiment_events())
        _ask_and_answer(page, "Run bowden-steps at 0.6 A?", "Cancel")
        page.get_by_role("button", name="Run experiment", exact=True).wait_for()
        _type_into(page, "Amplitude [A]", "99")  # the page does not clamp: the server does
        _ask_and_answer(page, "Run bowden-steps at 99 A?", "Yes, run")
        refusal = "bowden-steps refused: amplitude 99 A is outside (0, 2] A"
        page.get_by_text(refusal).first.wait_for(timeout=10_000)
        assert len(rig.experiment_events()) == before  # neither the cancel nor the refusal ran
        assert rig.state() == "idle"
    finally:
        page.close()
