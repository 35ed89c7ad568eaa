"""The console bench's pure helpers: viser's frames decoded, ticks matched, /proc read, verdicts.

The frames come from a real `viser.ViserServer` through a plain websocket client, so the
decoder is checked against viser's own encoder, not against a copy of its layout. No
timings here: those are bench/console_cost.py's to measure.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from hypothesis import given
from hypothesis import strategies as st
from websockets.sync.client import ClientConnection, connect
from websockets.sync.connection import Connection

from bench.console_cost import (
    ConsoleCost,
    CpuWindow,
    PageTraffic,
    child_running,
    cpu_s,
    plot_delays_ns,
    thread_cpu_s,
    tick_key,
)
from bench.report_console import target_lines
from bench.stats import Percentiles
from bench.viser_frames import PLOT_KIND, FrameContents, FrameReader, decode_frame
from tests.bus_helpers import free_port


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    served = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield served
    finally:
        served.stop()


def _client(server: viser.ViserServer) -> ClientConnection:
    subprotocol = f"viser-v{viser.__version__}"
    return connect(
        f"ws://127.0.0.1:{server.get_port()}",
        subprotocols=[subprotocol],  # type: ignore[list-item]
        max_size=None,
    )


def _frames_until(
    client: Connection, reader: FrameReader, done: object
) -> tuple[bytes, FrameContents]:
    """Frames through `reader` until `done(contents)`; that frame and its contents."""
    assert callable(done)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        frame = client.recv(timeout=20.0)
        assert isinstance(frame, bytes)
        contents = reader.read(frame)
        if done(contents):
            return frame, contents
    raise AssertionError("no such frame in 20 s")


def test_a_uplot_update_from_viser_gives_its_newest_tick_time(server: viser.ViserServer) -> None:
    empty = np.zeros(2)
    handle = server.gui.add_uplot(
        data=(empty, empty), series=(viser.uplot.Series(label="t"), viser.uplot.Series(label="y"))
    )
    reader = FrameReader()
    with _client(server) as client:
        _frames_until(client, reader, lambda _: handle._impl.uuid in reader.components)
        assert reader.components[handle._impl.uuid] == "GuiUplotMessage"
        t_s = np.array([12.001, 12.002, 12.500, 12.003])  # the largest is not the last
        handle.data = (t_s, np.array([1.0, -2.0, 3.0, 4.0], np.float32))
        frame, contents = _frames_until(client, reader, lambda c: bool(c.plot_t_s))
    assert contents.plot_t_s == [12.5]
    assert contents.plot_dtypes == {"<f8"}  # viser casts uplot data to float64
    assert PLOT_KIND in [kind for kind, _ in contents.kinds]
    assert sum(share for _, share in contents.kinds) == pytest.approx(len(frame))
    decoded = decode_frame(frame)
    update = next(m for m in decoded.messages if m.get("type") == "GuiUpdateMessage")
    np.testing.assert_array_equal(update["updates"]["data"][0], t_s)
    np.testing.assert_array_equal(update["updates"]["data"][1], [1.0, -2.0, 3.0, 4.0])


def test_other_gui_updates_are_named_by_their_component(server: viser.ViserServer) -> None:
    markdown = server.gui.add_markdown("before")
    reader = FrameReader()
    with _client(server) as client:
        _frames_until(client, reader, lambda _: markdown._impl.uuid in reader.components)
        markdown.content = "after"
        _, contents = _frames_until(client, reader, lambda c: bool(c.kinds))
    kinds = [kind for kind, _ in contents.kinds]
    assert any(k.startswith("GuiUpdateMessage `") and "GuiMarkdownMessage" in k for k in kinds)
    assert contents.plot_t_s == []


def test_a_cut_or_foreign_frame_is_refused(server: viser.ViserServer) -> None:
    handle = server.gui.add_uplot(
        data=(np.arange(4.0), np.arange(4.0)),
        series=(viser.uplot.Series(label="t"), viser.uplot.Series(label="y")),
    )
    reader = FrameReader()
    with _client(server) as client:
        frame, _ = _frames_until(client, reader, lambda _: handle._impl.uuid in reader.components)
    decode_frame(frame)
    with pytest.raises(ValueError, match="runs past the frame's end"):
        decode_frame(frame[:-1])
    with pytest.raises(ValueError, match="after the last binary buffer"):
        decode_frame(frame + bytes(8))
    with pytest.raises(ValueError, match="shorter than its header"):
        decode_frame(frame[:10])
    with pytest.raises(ValueError, match="after the frame's"):
        decode_frame(frame[:16])
    garbage = b"not zstd at all"
    with pytest.raises(ValueError, match="not a viser frame"):
        decode_frame((100).to_bytes(8, "little") + len(garbage).to_bytes(8, "little") + garbage)


@given(st.integers(min_value=0, max_value=10**10))
def test_a_tick_time_names_its_ms_through_json_and_float64(seq: int) -> None:
    t_s = seq * 0.001
    assert tick_key(t_s) == seq
    assert tick_key(json.loads(json.dumps(t_s))) == seq
    assert tick_key(float(np.float64(t_s))) == seq


def test_delays_are_from_the_tick_of_the_newest_point() -> None:
    ticks = {tick_key(seq * 0.001): 1_000_000 * seq + 7 for seq in range(100, 200)}
    updates = [(200_000_000, 0.150), (300_000_000, 0.199), (5, 0.250)]
    delays, unmatched = plot_delays_ns(updates, ticks)
    assert delays == [200_000_000 - 150_000_007, 300_000_000 - 199_000_007]
    assert unmatched == 1


def test_a_child_is_found_by_an_argument_and_cpu_time_is_read() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", "marker"])
    try:
        deadline = time.monotonic() + 10.0
        while child_running(os.getpid(), "marker") is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert child_running(os.getpid(), "marker") == child.pid
        assert child_running(os.getpid(), "no-such-argument") is None
    finally:
        child.kill()
        child.wait()
    before = cpu_s([os.getpid()])[os.getpid()]
    spin_until = time.process_time() + 0.2
    while time.process_time() < spin_until:
        pass
    assert cpu_s([os.getpid()])[os.getpid()] - before >= 0.1  # 0.2 s, to a clock tick
    assert cpu_s([child.pid]) == {}  # an ended process has no reading
    assert any(name == "main" and tid == os.getpid() for tid, name in thread_cpu_s(os.getpid()))


def _cost(console_percent: float, bytes_per_s: float, delays_ms: list[float]) -> ConsoleCost:
    def window(percent: float) -> CpuWindow:
        groups = {"console": percent, "server": 50.0, "browser": 80.0, "bench": 5.0}
        return CpuWindow(10.0, groups, (("main", 1, percent),), (1.0, 1.0))

    delay = Percentiles.of_ns([round(ms * 1e6) for ms in delays_ms], 100_000_000)
    traffic = PageTraffic(
        frames=250,
        bytes_per_s=bytes_per_s,
        by_kind=(),
        plot_updates=len(delays_ms),
        redraws=len(delays_ms),
        plot_dtypes=("<f8",),
        unmatched_updates=0,
        delay=delay,
        to_send=delay,
        from_send=delay,
    )
    return ConsoleCost(True, 15.0, 5.0, window(console_percent), window(console_percent), traffic)


def test_each_target_is_met_or_not_by_its_own_number() -> None:
    good = target_lines(_cost(10.0, 250_000.0, [20.0] * 99 + [90.0]))
    assert all("**met**" in line for line in good)
    bad = target_lines(_cost(20.0, 350_000.0, [20.0] * 98 + [150.0, 160.0]))
    assert all("**not met**" in line for line in bad)
    mixed = target_lines(_cost(14.9, 300_000.0, [20.0] * 100))
    assert ["**met**" in line for line in mixed] == [True, False, True]
