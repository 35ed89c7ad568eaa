"""What a bus client in another process sees of the server: telemetry seq gaps and latency.

The Zenoh callbacks of `bench.server_loop`'s subscriptions. Each telemetry payload is
stamped with `time.monotonic_ns()` as the callback starts, before it is decoded, and every
sample in it gets latency = that stamp - its `tick_monotonic_ns` (CLOCK_MONOTONIC is one
clock for the whole machine on Linux, so the two processes' readings compare). The server
publishes what the loop wrote since its publisher last woke, so a payload holds one or
more consecutive samples, and all but the newest have also waited for the batch.
"""

from __future__ import annotations

import threading
import time
from array import array
from dataclasses import dataclass

import msgspec
import zenoh

from contract.messages import LoopTiming, Status


class _Stamp(msgspec.Struct, frozen=True):
    """The two fields of a telemetry sample this client reads; msgspec skips the others."""

    seq: int
    tick_monotonic_ns: int


@dataclass(slots=True)
class SeqGaps:
    """Breaks in a stream of consecutive seq numbers, and the ticks they left out."""

    last_seq: int | None = None
    gaps: int = 0
    missing: int = 0
    """Seq numbers skipped over by the gaps."""
    out_of_order: int = 0
    """Seq numbers at or below one already seen (repeats or reordering)."""

    def add(self, seq: int) -> None:
        last = self.last_seq
        if last is not None:
            if seq <= last:
                self.out_of_order += 1
                return
            if seq != last + 1:
                self.gaps += 1
                self.missing += seq - last - 1
        self.last_seq = seq


class TelemetryWatch:
    """Counts every sample for seq gaps; keeps latencies of payloads that arrive in a window.

    The window opens at `open_window(start_ns)` and closes at `close_window()`.
    """

    def __init__(self) -> None:
        self.seq = SeqGaps()
        self.samples = 0
        self.payloads = 0
        self.largest_payload = 0
        """Most samples in one payload."""
        self.every_ns = array("q")
        """Latency of every sample of the payloads that arrived in the window."""
        self.newest_ns = array("q")
        """Latency of the newest sample of each payload in the window."""
        self._window_start_ns: int | None = None
        self._open = False
        self._decode = msgspec.json.Decoder(list[_Stamp]).decode

    def open_window(self, start_ns: int) -> None:
        self._window_start_ns = start_ns
        self._open = True

    def close_window(self) -> None:
        self._open = False

    def on_sample(self, sample: zenoh.Sample) -> None:
        received_ns = time.monotonic_ns()
        stamps = self._decode(sample.payload.to_bytes())
        self.payloads += 1
        self.samples += len(stamps)
        self.largest_payload = max(self.largest_payload, len(stamps))
        for stamp in stamps:
            self.seq.add(stamp.seq)
        start_ns = self._window_start_ns
        if not self._open or start_ns is None or received_ns < start_ns or not stamps:
            return
        self.every_ns.extend(received_ns - stamp.tick_monotonic_ns for stamp in stamps)
        self.newest_ns.append(received_ns - stamps[-1].tick_monotonic_ns)


class StatusWatch:
    """The statuses as they arrive, for a thread waiting for the next one."""

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._latest: Status | None = None
        self.received = 0
        self.history: list[tuple[int, Status]] = []
        """(time.monotonic_ns() on arrival, status) of every status, about two a second."""
        self._decode = msgspec.json.Decoder(Status).decode

    def on_sample(self, sample: zenoh.Sample) -> None:
        received_ns = time.monotonic_ns()
        status = self._decode(sample.payload.to_bytes())
        with self._changed:
            self._latest = status
            self.received += 1
            self.history.append((received_ns, status))
            self._changed.notify_all()

    def latest(self) -> Status:
        with self._changed:
            if self._latest is None:
                raise RuntimeError("no status has arrived")
            return self._latest

    def first_in_state(self, state: str, since_ns: int) -> int | None:
        """Arrival of the first status from `since_ns` on that says `state`."""
        with self._changed:
            return next((t for t, s in self.history if t >= since_ns and s.state == state), None)

    def worst_second(self) -> tuple[int, LoopTiming] | None:
        """(arrival, `loop_last_second`) of the status whose last second woke latest."""
        with self._changed:
            timed = [(t, status.loop_last_second) for t, status in self.history]
        return max(timed, key=lambda pair: pair[1].lateness_max_us, default=None)

    def wait_after(self, received: int, timeout_s: float) -> Status | None:
        """The newest status once more than `received` have arrived; None if not in time."""
        with self._changed:
            self._changed.wait_for(lambda: self.received > received, timeout_s)
            return self._latest if self.received > received else None
