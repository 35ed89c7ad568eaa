"""Telemetry from the loop process to the bus process, through shared memory.

One writer (the loop) and one reader (the publisher). Each tick the loop writes its
sample as a row of float64 into a ring of `capacity` rows, then advances the write
count in the header; the reader copies every row between its own count and the
writer's. Rows carry the TelemetrySample fields in declaration order plus the tick's
wake-up lateness and compute time for the status. If the reader falls a whole ring
behind, it skips to the newest rows and counts what it lost. The header also carries
the requests that must never wait in a queue: E-STOP and the deadman.
Dataflow position: `publish`, between the loop and the bus.
"""

from __future__ import annotations

import math
from multiprocessing import shared_memory

import msgspec
import numpy as np
from numpy.typing import NDArray

from contract.messages import TelemetrySample

SAMPLE_FIELDS: tuple[str, ...] = TelemetrySample.__struct_fields__
_INT_FIELDS = frozenset({"seq", "tick_monotonic_ns"})
_BOOL_FIELDS = frozenset({"touchdown"})
LATENESS_COLUMN = len(SAMPLE_FIELDS)
COMPUTE_COLUMN = LATENESS_COLUMN + 1
COLUMNS = COMPUTE_COLUMN + 1

# header slots (int64)
_WRITE_COUNT = 0
ESTOP_REQUESTS = 1
DEADMAN_REQUESTS = 2
SAMPLE_AGE_NS = 3
_CAPACITY = 4
_BUS_LATE_FRAMES = 5
_BUS_SHORT_CYCLES = 6
_BUS_BAD_FRAMES = 7
"""The backend's `BusCounts`, as the loop last copied them (`share_bus_counts`)."""
_HEADER_SLOTS = 8
# float64 slots after the int64 ones: the parameters as the loop applies them (slewed)
APPLIED_PARAMS: tuple[str, ...] = (
    "kappa",
    "ankle_stiffness_Nm_per_rad_kg",
    "user_mass_kg",
    "gait_speed_m_s",
)
_FLOAT_SLOTS = 8


class TelemetryRing:
    """The shared block: header of int64 slots, then `capacity` rows of float64."""

    def __init__(self, capacity: int = 8192, name: str | None = None) -> None:
        """A new ring of `capacity` rows, or (with `name`) the existing one of that name."""
        create = name is None
        header_bytes = 8 * (_HEADER_SLOTS + _FLOAT_SLOTS)
        size = header_bytes + 8 * COLUMNS * capacity
        self._shm = shared_memory.SharedMemory(name=name, create=create, size=size if create else 0)
        buffer = self._shm.buf
        self.header: NDArray[np.int64] = np.ndarray((_HEADER_SLOTS,), np.int64, buffer)
        if create:
            self.header[:] = 0
            self.header[_CAPACITY] = capacity
        capacity = int(self.header[_CAPACITY])
        self.applied: NDArray[np.float64] = np.ndarray(
            (_FLOAT_SLOTS,), np.float64, buffer, offset=8 * _HEADER_SLOTS
        )
        self.rows: NDArray[np.float64] = np.ndarray(
            (capacity, COLUMNS), np.float64, buffer, offset=header_bytes
        )
        self.capacity = capacity
        if create:
            self.applied[:] = np.nan
        self._owner = create
        self.read_count = int(self.header[_WRITE_COUNT])
        self.dropped = 0

    @property
    def name(self) -> str:
        return self._shm.name

    # writer side (the loop) ---------------------------------------------------------------

    def write(self, sample: TelemetrySample, lateness_ns: int, compute_ns: int) -> None:
        count = int(self.header[_WRITE_COUNT])
        row = self.rows[count % self.capacity]
        row[:LATENESS_COLUMN] = [float(getattr(sample, name)) for name in SAMPLE_FIELDS]
        row[LATENESS_COLUMN] = lateness_ns
        row[COMPUTE_COLUMN] = compute_ns
        self.header[_WRITE_COUNT] = count + 1  # publish the row only once it is whole

    def request(self, slot: int) -> None:
        self.header[slot] += 1

    def requests(self, slot: int) -> int:
        return int(self.header[slot])

    def set_slot(self, slot: int, value: int) -> None:
        self.header[slot] = value

    def share_bus_counts(self, late_frames: int, short_cycles: int, bad_frames: int) -> None:
        """The loop's copy of its backend's `BusCounts`, each tick."""
        header = self.header
        header[_BUS_LATE_FRAMES] = late_frames
        header[_BUS_SHORT_CYCLES] = short_cycles
        header[_BUS_BAD_FRAMES] = bad_frames

    def bus_counts(self) -> dict[str, str]:
        """The bus's counts as the status shows them (decimal strings)."""
        header = self.header
        return {
            "late_frames": str(int(header[_BUS_LATE_FRAMES])),
            "short_cycles": str(int(header[_BUS_SHORT_CYCLES])),
            "bad_frames": str(int(header[_BUS_BAD_FRAMES])),
        }

    def write_applied(self, values: dict[str, float]) -> None:
        for i, name in enumerate(APPLIED_PARAMS):
            self.applied[i] = values[name]

    def read_applied(self) -> dict[str, float]:
        """The loop's applied parameters; empty before its first tick."""
        out = {name: float(self.applied[i]) for i, name in enumerate(APPLIED_PARAMS)}
        return {} if any(math.isnan(v) for v in out.values()) else out

    # reader side (the publisher) ----------------------------------------------------------

    def read_new(self) -> NDArray[np.float64]:
        """A copy of every row written since the last call (oldest first)."""
        written = int(self.header[_WRITE_COUNT])
        start = self.read_count
        if written - start > self.capacity - 1:
            self.dropped += written - start - (self.capacity - 1)
            start = written - (self.capacity - 1)
        self.read_count = written
        if written == start:
            return self.rows[:0].copy()
        first, last = start % self.capacity, written % self.capacity
        if first < last:
            return self.rows[first:last].copy()
        return np.concatenate((self.rows[first:], self.rows[:last]))

    def close(self) -> None:
        del self.header, self.applied, self.rows
        self._shm.close()
        if self._owner:
            self._shm.unlink()


def samples_of_rows(rows: NDArray[np.float64]) -> list[TelemetrySample]:
    """TelemetrySample of each row, with the integer and boolean fields restored."""
    out: list[TelemetrySample] = []
    for row in rows.tolist():
        values: dict[str, object] = {}
        for name, value in zip(SAMPLE_FIELDS, row, strict=False):
            if name in _INT_FIELDS:
                values[name] = int(value)
            elif name in _BOOL_FIELDS:
                values[name] = value != 0.0
            else:
                values[name] = value
        out.append(msgspec.convert(values, TelemetrySample))
    return out
