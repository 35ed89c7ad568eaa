"""The device emulator's record: every frame of every channel, and when each fault struck.

Frames go to a candump log (`candump -L` format, python-can's `CanutilsLogWriter`, read
back by `can.LogReader`): one line per frame, `(seconds) channel id#data R|T`, the
channel being the bus channel's name (the hub's, e.g. `emulated-drives`), R for a frame
the emulator received and T for one it sent. The seconds are CLOCK_MONOTONIC
(`time.monotonic()`): when the emulator received a frame (the transport stamps it), or
when it handed its own to the bus. The server's CAN backend stamps what it receives on
the same clock, so the two compare on one machine. Frames are buffered and written
after each cycle's answers went out, flushed at least every `flush_interval_s`.

The candump format has no comment line that `can.LogReader` would skip, so faults go to
a sidecar JSON file next to the log (`run.log` -> `run.faults.json`), rewritten whole
(write and rename) at each fault, at the first SYNC and at close:

    {"clock": "CLOCK_MONOTONIC", "first_sync_monotonic_s": 12345.678901,
     "faults": [{"node": "imu", "kind": "silent", "after_first_sync_s": 0.2,
                 "effect_monotonic_s": 12345.879112, "effect_t_s": 0.200211}]}

`effect_monotonic_s` is taken just before the node is told: none of its frames after it
shows the old behaviour. Dataflow position: beside the emulator's bus, for tests.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import can

CLOCK = "CLOCK_MONOTONIC"


@dataclass(frozen=True, slots=True)
class FaultRecord:
    node: str
    kind: str
    after_first_sync_s: float
    """When it was scheduled, counted from the first SYNC."""
    effect_monotonic_s: float
    effect_t_s: float
    """`effect_monotonic_s` counted from the first SYNC."""


def sidecar_path(log_path: Path) -> Path:
    """`run.log` -> `run.faults.json`."""
    return log_path.with_name(log_path.stem + ".faults.json")


class FrameLog:
    """A candump log and its fault sidecar; a context manager that closes both."""

    def __init__(self, path: Path, flush_interval_s: float = 0.5) -> None:
        self.path = path
        self.sidecar = sidecar_path(path)
        self._writer = can.CanutilsLogWriter(path)
        self._pending: list[can.Message] = []
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = time.monotonic()
        self._first_sync_s: float | None = None
        self._faults: list[FaultRecord] = []
        self.frames = 0
        self._write_sidecar()

    def add(self, msg: can.Message) -> None:
        """A frame to write at the next `write_pending`; its timestamp, channel and
        direction (`is_rx`) are set."""
        self._pending.append(msg)

    def write_pending(self, now_s: float) -> None:
        """Write the buffered frames; flush if the last flush is `flush_interval_s` old."""
        if self._pending:
            on_message = self._writer.on_message_received
            for msg in self._pending:
                on_message(msg)
            self.frames += len(self._pending)
            self._pending.clear()
        if now_s - self._last_flush_s >= self._flush_interval_s:
            self._writer.file.flush()
            self._last_flush_s = now_s

    def first_sync(self, monotonic_s: float) -> None:
        self._first_sync_s = monotonic_s
        self._write_sidecar()

    def fault(self, record: FaultRecord) -> None:
        self._faults.append(record)
        self._write_sidecar()

    def close(self) -> None:
        if self._writer.file.closed:
            return
        self.write_pending(time.monotonic())
        self._writer.stop()  # flushes and closes the file
        self._write_sidecar()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _write_sidecar(self) -> None:
        document = {
            "clock": CLOCK,
            "log": self.path.name,
            "first_sync_monotonic_s": self._first_sync_s,
            "faults": [asdict(record) for record in self._faults],
        }
        temporary = self.sidecar.with_name(self.sidecar.name + ".tmp")
        temporary.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
        os.replace(temporary, self.sidecar)
