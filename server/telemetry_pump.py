"""The telemetry publisher: from the loop's shared ring onto the bus, twice.

Wakes on the loop process's byte per tick (raw bytes on a pipe, no pickling), reads
every row the loop wrote since, adds their timing to the loop statistics and publishes:
- on `telemetry`, at once and express, every new sample (normally one per message), for
  clients that want each tick as soon as it exists;
- on `telemetry_batch`, the same samples gathered until `TELEMETRY_BATCH_TICKS`
  consecutive ticks (10 ms at 1 kHz) are waiting, for displays and recorders, which
  then wake a hundred times a second instead of a thousand. What is waiting when the loop
  ends is published before the pump returns.
Dataflow position: the server process, between the loop's ring and the bus.
"""

from __future__ import annotations

import os

import msgspec
import zenoh

from contract.bus import TELEMETRY_BATCH_TICKS
from server.loop_stats import LoopStats
from server.telemetry_ring import TelemetryRing, samples_of_rows


class TelemetryPump:
    """`run()` until the loop process closes its end of the pipe or the session closes."""

    def __init__(
        self,
        ring: TelemetryRing,
        notify_fd: int,
        stats: LoopStats,
        every_tick: zenoh.Publisher,
        batched: zenoh.Publisher,
    ) -> None:
        self._ring = ring
        self._fd = notify_fd
        self._stats = stats
        self._every_tick = every_tick
        self._batched = batched
        self._waiting: list[bytes] = []
        """Encoded samples for the next batch, from `_waiting_from_seq` on."""
        self._waiting_from_seq = 0
        self.seq = 0
        """The newest seq published."""

    def run(self) -> None:
        ring, encode = self._ring, msgspec.json.encode
        while True:
            try:
                if not os.read(self._fd, 4096):
                    break  # the loop process closed its end: it has exited
            except OSError:
                break
            rows = ring.read_new()
            if not len(rows):
                continue
            layout = ring.layout
            self._stats.add(rows[:, layout.lateness_column], rows[:, layout.compute_column])
            samples = samples_of_rows(rows, layout)
            self.seq = samples[-1].seq
            encoded = [encode(sample) for sample in samples]  # once, for both streams
            waiting = self._waiting
            if not waiting:
                self._waiting_from_seq = samples[0].seq
            waiting.extend(encoded)
            try:
                self._every_tick.put(_json_array(encoded))
                if samples[-1].seq - self._waiting_from_seq >= TELEMETRY_BATCH_TICKS - 1:
                    self._batched.put(_json_array(waiting))
                    waiting.clear()
            except zenoh.ZError:
                return  # the session closed under us: shutting down
        self._flush()

    def _flush(self) -> None:
        if self._waiting:
            try:
                self._batched.put(_json_array(self._waiting))
            except zenoh.ZError:
                return
            self._waiting.clear()


def _json_array(encoded: list[bytes]) -> bytes:
    return b"[" + b",".join(encoded) + b"]"
