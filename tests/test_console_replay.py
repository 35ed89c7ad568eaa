"""The console and replays: the REPLAY badge, play, pause, seek, markers, rig switching.

The pure parts (the badge's wording, the rig list, seek detection, the replay folder's
entries) are checked as functions. The rest runs real processes: `biartic replay` of
MCAP files written here with SessionWriter from synthetic samples (so every value is
known), `biartic console` connected to it, and headless Chromium (Debian's `chromium`,
driven by Playwright) on the page. What the page plots is read from the websocket
frames viser sends it (bench/viser_frames.py), and compared with the file's samples.
The browser tests skip where no `chromium` is on PATH.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import zenoh
from playwright.sync_api import Browser, Locator, Page, WebSocket, expect, sync_playwright

from bench.viser_frames import decode_frame
from console.replay_panel import NO_MARKERS, marker_options, markers_markdown, speed_options
from console.rig_client import events_up_to, is_discontinuity
from console.rig_list import rig_choices
from console.status_view import REPLAY_LOOK, details_markdown, status_view
from contract.bus import RigKeys, zenoh_config
from contract.messages import (
    Event,
    ReplayInfo,
    Status,
    TelemetrySample,
    decode_telemetry,
)
from contract.states import EventKind
from recordings.session_reader import read_session
from tests.bus_helpers import free_port
from tests.process_helpers import START_TIMEOUT_S, stop_process, wait_until
from tests.session_files import new_writer, recorded_status, sample

CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH")
WAIT_S = 30.0
"""How long a test waits for something that normally takes a second or two."""
TICKS = 30_000
"""30 s at 1 kHz: long enough that a test never plays to the end at 1x."""
MARKERS = ((5.0, "heel strike trial"), (12.5, "new shoe"))
TORQUE_PLOT = "Ankle torque [Nm]"
M_ANKLE = 2
"""The series of M_ankle in that plot's data: t, M_ref, M_ankle, M_P, M_B."""


# --- files --------------------------------------------------------------------------------


def write_walk(path: Path, ticks: int = TICKS) -> Path:
    """A walk of `ticks` samples, a status every 0.5 s, and the two markers."""
    writer = new_writer(path)
    for first in range(0, ticks, 1000):
        writer.add_samples([sample(seq) for seq in range(first, min(first + 1000, ticks))])
        writer.add_status(recorded_status(first))
        writer.add_status(recorded_status(first + 500))
    for t_s, text in MARKERS:
        seq = round(t_s * 1000)
        writer.add_event(Event(seq=seq, kind=EventKind.MARKER, detail=text, t_s=t_s, who="test"))
    writer.close("stopped")
    return path


def write_constant(path: Path, torque_Nm: float, ticks: int = 20_000) -> Path:
    """A file without statuses or events whose ankle torque is `torque_Nm` throughout."""
    writer = new_writer(path, start_params={})
    writer.add_samples([sample(seq, torque_Nm) for seq in range(ticks)])
    writer.close("stopped")
    return path


# --- pure: the badge, the rig list, seeks, the folder's entries -------------------------


def _info(position_s: float, playing: bool = True) -> ReplayInfo:
    return ReplayInfo(
        file="walk.mcap", position_s=position_s, start_t_s=100.0, end_t_s=140.0,
        duration_s=40.0, speed=2.0, playing=playing, markers=[(105.0, "trial 3")],
    )  # fmt: skip


def test_a_replay_shows_the_replay_badge_instead_of_the_live_state() -> None:
    status = msgspec.structs.replace(recorded_status(12_300), replay=_info(112.3))
    view = status_view(status, True, 0.1, False)
    assert (view.headline, view.colour) == REPLAY_LOOK
    assert view.detail == "walk.mcap · 12.3 / 40.0 s · playing at 2× · recorded: RUNNING"
    live = status_view(recorded_status(12_300), True, 0.1, False)
    assert live.headline == "RUNNING"
    assert live.colour != REPLAY_LOOK[1]


def test_a_paused_replay_is_not_stale_but_a_playing_one_can_be() -> None:
    paused = msgspec.structs.replace(recorded_status(0), replay=_info(100.0, playing=False))
    assert status_view(paused, True, float("inf"), False).warning == ""
    assert "paused" in status_view(paused, True, float("inf"), False).detail
    playing = msgspec.structs.replace(paused, replay=_info(100.0, playing=True))
    assert "STALE" in status_view(playing, True, 3.0, False).warning
    assert "not running" in status_view(paused, False, 0.0, False).warning


def test_the_details_name_the_rig_being_waited_for() -> None:
    assert "replay-a" in details_markdown(None, None, None, "replay-a")


def test_the_rig_list_always_holds_the_current_rig_once() -> None:
    assert rig_choices({"b", "a"}, "demo") == ("a", "b", "demo")
    assert rig_choices({"demo", "a"}, "demo") == ("a", "demo")
    assert rig_choices(set(), "demo") == ("demo",)


def test_a_seek_is_told_from_the_next_batch() -> None:
    after = sample(1001)
    assert not is_discontinuity(1000, 1.0, after, 5.0)
    assert is_discontinuity(3000, 3.0, after, 5.0)  # backwards
    assert is_discontinuity(1000, 1.0, sample(1000), 5.0)  # a repeat
    assert is_discontinuity(1000, 1.0, sample(6002), 5.0)  # forward by more than the window
    assert not is_discontinuity(1000, 1.0, sample(5000), 5.0)  # a gap within it


def test_after_a_seek_the_events_after_the_position_go_and_repeats_too() -> None:
    def event(seq: int) -> Event:
        return Event(seq=seq, kind=EventKind.MARKER, detail=f"at {seq}", t_s=seq * 0.001)

    newest_first = [event(2005), event(9000), event(5000), event(2005), event(100)]
    assert events_up_to(newest_first, 2009) == [event(2005), event(100)]


def test_the_replay_folder_offers_log_steps_and_numbered_markers() -> None:
    assert speed_options(1.0) == ("0.1", "0.25", "0.5", "1", "2", "4", "10")
    assert "1.5" in speed_options(1.5)
    assert marker_options([]) == (NO_MARKERS,)
    markers = [(5.0, "a"), (5.0, "a")]
    assert marker_options(markers) == ("1. 5.000 s · a", "2. 5.000 s · a")
    assert "**5.000 s** a" in markers_markdown(markers)
    assert "&lt;b&gt;" in markers_markdown([(1.0, "<b>")])


# --- processes ----------------------------------------------------------------------------


def _argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "biartic", *args]


@dataclass
class Listener:
    """A plain Zenoh client of one replay: its telemetry and statuses, as they come."""

    keys: RigKeys
    samples: dict[int, TelemetrySample] = field(default_factory=dict)
    statuses: list[Status] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_telemetry(self, sample: zenoh.Sample) -> None:
        decoded = decode_telemetry(sample.payload.to_bytes())
        with self.lock:
            self.samples.update((s.seq, s) for s in decoded)

    def on_status(self, sample: zenoh.Sample) -> None:
        status = msgspec.json.decode(sample.payload.to_bytes(), type=Status)
        with self.lock:
            self.statuses.append(status)

    def replay(self) -> ReplayInfo | None:
        with self.lock:
            return self.statuses[-1].replay if self.statuses else None

    def position_s(self) -> float:
        info = self.replay()
        return math.nan if info is None else info.position_s

    def playing(self) -> bool:
        info = self.replay()
        return info is not None and info.playing

    def speed(self) -> float:
        info = self.replay()
        return math.nan if info is None else info.speed


@contextmanager
def replay_process(
    path: Path, rig: str, session: zenoh.Session, port: int
) -> Iterator[tuple[subprocess.Popen[bytes], Listener]]:
    """`biartic replay --paused` listening on `port`, and a listener declared before it plays."""
    endpoint = f"tcp/127.0.0.1:{port}"
    argv = _argv("replay", str(path), "--paused", "--listen", endpoint, "--rig", rig)
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    listener = Listener(RigKeys(rig))
    declared = [
        session.declare_subscriber(listener.keys.telemetry_batch, listener.on_telemetry),
        session.declare_subscriber(listener.keys.status, listener.on_status),
    ]
    try:
        wait_until(
            lambda: process.poll() is None and listener.replay() is not None,
            START_TIMEOUT_S,
            f"a status of the replay of {path.name}",
        )
        yield process, listener
    finally:
        for subscriber in declared:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(process)


@contextmanager
def console_process(rig: str, endpoints: list[str]) -> Iterator[str]:
    http_port = free_port()
    connect = [arg for endpoint in endpoints for arg in ("--connect", endpoint)]
    argv = _argv("console", "--rig", rig, *connect, "--port", str(http_port))
    process = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    url = f"http://127.0.0.1:{http_port}"

    def answers() -> bool:
        assert process.poll() is None, f"the console exited with {process.returncode}"
        try:
            with urllib.request.urlopen(url, timeout=1.0):
                return True
        except OSError:
            return False

    try:
        wait_until(answers, START_TIMEOUT_S, f"the console's page at {url}")
        yield url
    finally:
        stop_process(process)


@contextmanager
def client_session(ports: list[int]) -> Iterator[zenoh.Session]:
    """The test's own Zenoh session, connected where the replays will listen."""
    opened = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}" for port in ports]))
    try:
        yield opened
    finally:
        opened.close()  # type: ignore[no-untyped-call]


# --- the page -----------------------------------------------------------------------------


class PlotLog:
    """Every update of the ankle torque plot the page received: (t_s, M_ankle) arrays."""

    def __init__(self) -> None:
        self.titles: dict[str, str] = {}
        self.updates: list[tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]] = []

    def on_websocket(self, socket: WebSocket) -> None:
        socket.on("framereceived", self.on_frame)

    def on_frame(self, payload: bytes | str) -> None:
        if isinstance(payload, str):
            return
        for message in decode_frame(payload).messages:
            uuid, kind = str(message.get("uuid")), message.get("type")
            if kind == "GuiUplotMessage":
                self.titles[uuid] = str(message["props"]["title"])
            elif kind == "GuiUpdateMessage" and self.titles.get(uuid) == TORQUE_PLOT:
                data = message["updates"].get("data")
                if data is not None:
                    self.updates.append((np.asarray(data[0]), np.asarray(data[M_ANKLE])))

    def newest(self) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
        return self.updates[-1] if self.updates else (np.zeros(0), np.zeros(0))


def assert_plotted_from(
    t_s: np.ndarray[Any, Any], torque_Nm: np.ndarray[Any, Any], file: dict[int, TelemetrySample]
) -> None:
    """The plotted points are the file's: each x a sample's t_s, each pair of points the
    minimum and maximum of M_ankle over the samples from its first x to its second (the
    console's min/max decimation; a short window passes every sample, pairs alike)."""
    assert len(t_s) >= 2
    assert len(t_s) == len(torque_Nm)
    seqs = [round(float(t) * 1000.0) for t in t_s]
    for t, seq in zip(t_s, seqs, strict=True):
        assert file[seq].t_s == float(t)
    for k in range(0, len(seqs) - 1, 2):
        values = [file[seq].ankle_torque_Nm for seq in range(seqs[k], seqs[k + 1] + 1)]
        pair = sorted((float(torque_Nm[k]), float(torque_Nm[k + 1])))
        assert pair == [min(values), max(values)], (seqs[k], seqs[k + 1])
    if len(seqs) % 2:
        assert float(torque_Nm[-1]) == file[seqs[-1]].ankle_torque_Nm


def page_until(page: Page, predicate: Callable[[], bool], what: str) -> None:
    """Wait inside Playwright, which hands over the page's websocket frames only there."""
    deadline = time.monotonic() + WAIT_S
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not reached in {WAIT_S:g} s")
        page.wait_for_timeout(50)


def _input(page: Page, label: str) -> Locator:
    """The input of a labelled control (viser: a label, then the input or slider)."""
    exact = re.compile(f"^{re.escape(label)}$")
    row = page.locator("label").filter(has_text=exact).first.locator("xpath=ancestor::div[2]")
    return row.locator("input:not([type=hidden])").first


def _type_into(page: Page, label: str, value: str) -> None:
    box = _input(page, label)
    box.fill(value)
    box.press("Enter")


def _choose(page: Page, label: str, option: str) -> None:
    _input(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def _open(browser: Browser, url: str, log: PlotLog | None = None) -> Page:
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    if log is not None:
        page.on("websocket", log.on_websocket)  # before goto: every frame is heard
    page.goto(url)
    page.get_by_role("button", name="E-STOP", exact=True).first.wait_for(timeout=60_000)
    return page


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


def _since(log: PlotLog, start: int) -> list[tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]]:
    return [update for update in log.updates[start:] if len(update[0])]


# --- the console on a replay --------------------------------------------------------------


@pytest.mark.slow
@needs_chromium
def test_the_console_plays_seeks_and_lists_the_markers_of_a_replay(
    browser: Browser, tmp_path: Path
) -> None:
    walk = write_walk(tmp_path / "walk.mcap")
    file = {s.seq: s for s in read_session(walk).samples}
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with (
        client_session([port]) as session,
        replay_process(walk, "replay", session, port) as (_, listener),
        console_process("replay", [endpoint]) as url,
    ):
        log = PlotLog()
        page = _open(browser, url, log)
        try:
            # the badge, the file, and no live controls but E-STOP
            page.locator('[data-state="REPLAY"]').wait_for(timeout=WAIT_S * 1000)
            page.get_by_text("walk.mcap · 0.0 / 30.0 s").first.wait_for()
            page.get_by_text("Replay: controls of the live rig are off").wait_for()
            for label in ("Start", "Stop", "Reset", "Marker"):
                assert page.get_by_role("button", name=label, exact=True).count() == 0
            assert page.get_by_role("checkbox", name="Record").count() == 0
            assert page.get_by_role("button", name="E-STOP", exact=True).count() == 1
            for t_s, text in MARKERS:
                page.get_by_text(f"{t_s:.3f} s").first.wait_for()
                page.get_by_text(text).first.wait_for()

            # play: the plot shows the file's values, as the bus carries them
            page.get_by_role("button", name="Play", exact=True).click()
            page_until(page, listener.playing, "play")
            page_until(page, lambda: len(log.newest()[0]) >= 100, "a plot of the replay")
            assert_plotted_from(*log.newest(), file)
            page_until(page, lambda: len(listener.samples) >= 1000, "telemetry on the bus")
            with listener.lock:
                heard = dict(listener.samples)
            assert all(sample == file[seq] for seq, sample in heard.items())

            # seek forward by typing a position: the replay jumps, the plot moves with it
            _type_into(page, "Position [s]", "20")
            page_until(
                page,
                lambda: 20.0 <= listener.position_s() < 25.0,
                "the replay at 20 s",
            )
            before = len(log.updates)
            page_until(
                page,
                lambda: any(x.min() >= 20.0 for x, _ in _since(log, before)),
                "a plot from 20 s on",
            )
            first = next(i for i, (x, _) in enumerate(_since(log, before)) if x.min() >= 20.0)
            page_until(page, lambda: len(_since(log, before)) >= first + 4, "more plots")
            for x, y in _since(log, before)[first:]:  # only the new position's data from then
                assert x.min() >= 20.0
                assert_plotted_from(x, y, file)

            # back to a marker: seq goes backwards, the plot holds nothing from 20 s
            _choose(page, "Markers", "2. 12.500 s · new shoe")
            page.get_by_role("button", name="Go to marker", exact=True).click()
            page_until(
                page,
                lambda: 12.5 <= listener.position_s() < 19.0,
                "the replay at the marker",
            )
            before = len(log.updates)
            page_until(
                page,
                lambda: any(x.min() >= 12.5 and x.max() < 20.0 for x, _ in _since(log, before)),
                "a plot from the marker on",
            )
            assert_plotted_from(*log.newest(), file)
            assert log.newest()[0].min() >= 12.5

            # speed and pause
            _choose(page, "Speed ×", "2")
            page_until(page, lambda: listener.speed() == 2.0, "2x")
            page.get_by_role("button", name="Pause", exact=True).click()
            page_until(page, lambda: not listener.playing(), "pause")

            # E-STOP on a replay: the replay refuses, the page says why and moves on
            page.get_by_role("button", name="E-STOP", exact=True).click()
            page.get_by_text("is a replay of walk.mcap").first.wait_for(timeout=WAIT_S * 1000)
            page.locator('[data-state="REPLAY"]').wait_for(timeout=WAIT_S * 1000)
        finally:
            page.close()


@pytest.mark.slow
@needs_chromium
def test_switching_the_rig_retargets_every_browser(browser: Browser, tmp_path: Path) -> None:
    a = write_constant(tmp_path / "a.mcap", 11.0)
    b = write_constant(tmp_path / "b.mcap", -77.0)
    port_a, port_b = free_port(), free_port()
    endpoints = [f"tcp/127.0.0.1:{port_a}", f"tcp/127.0.0.1:{port_b}"]
    with (
        client_session([port_a, port_b]) as session,
        replay_process(a, "replay-a", session, port_a),
        replay_process(b, "replay-b", session, port_b) as (_, listener_b),
        console_process("replay-a", endpoints) as url,
    ):
        log = PlotLog()
        first, second = _open(browser, url, log), _open(browser, url)
        try:
            first.get_by_text("a.mcap · 0.0 / 20.0 s").first.wait_for(timeout=WAIT_S * 1000)
            first.get_by_role("button", name="Play", exact=True).click()
            page_until(
                first,
                lambda: len(log.newest()[1]) >= 100 and bool(np.all(log.newest()[1] == 11.0)),
                "a plot of replay-a",
            )
            # both replays are listed; the switch in one browser shows in both
            _input(first, "Rig").click()
            first.get_by_role("option", name="replay-a", exact=True).wait_for()
            first.get_by_role("option", name="replay-b", exact=True).click()
            switched = len(log.updates)
            for page in (first, second):
                page.get_by_text("b.mcap · 0.0 / 20.0 s").first.wait_for(timeout=WAIT_S * 1000)
                expect(_input(page, "Rig")).to_have_value("replay-b")
            assert first.get_by_text("a.mcap").count() == 0
            first.get_by_role("button", name="Play", exact=True).click()
            page_until(first, listener_b.playing, "play replay-b")
            page_until(
                first,
                lambda: any(
                    len(y) >= 100 and np.all(y == -77.0) for _, y in log.updates[switched:]
                ),
                "a plot of replay-b",
            )
            # the plot was cleared: no picture mixes the rigs, none of replay-a comes after
            after = log.updates[switched:]
            b_from = next(i for i, (_, y) in enumerate(after) if len(y) and np.all(y == -77.0))
            assert not any(np.any(y == 11.0) and np.any(y == -77.0) for _, y in after)
            assert not any(np.any(y == 11.0) for _, y in after[b_from:])
        finally:
            first.close()
            second.close()
