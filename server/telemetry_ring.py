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
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from contract.messages import TelemetrySample


@dataclass(frozen=True, slots=True)
class RowLayout:
    """How one rig type's sample lies in a row: its fields in declaration order, then the
    tick's lateness and compute time; which fields are integers or booleans."""

    sample_type: type[Any]
    fields: tuple[str, ...]
    int_fields: frozenset[str]
    bool_fields: frozenset[str]

    @classmethod
    def of(cls, sample_type: type[Any]) -> RowLayout:
        info = msgspec.inspect.type_info(sample_type)
        if not isinstance(info, msgspec.inspect.StructType):
            raise TypeError(f"{sample_type!r} is not a msgspec Struct")
        kinds = {f.name: type(f.type) for f in info.fields}
        unsupported = [
            name
            for name, kind in kinds.items()
            if kind not in (msgspec.inspect.FloatType, msgspec.inspect.IntType,
                            msgspec.inspect.BoolType)
        ]  # fmt: skip
        if unsupported:
            raise TypeError(f"{sample_type.__name__}: fields {unsupported} are not numbers")
        return cls(
            sample_type,
            tuple(kinds),
            frozenset(n for n, k in kinds.items() if k is msgspec.inspect.IntType),
            frozenset(n for n, k in kinds.items() if k is msgspec.inspect.BoolType),
        )

    @property
    def lateness_column(self) -> int:
        return len(self.fields)

    @property
    def compute_column(self) -> int:
        return len(self.fields) + 1

    @property
    def columns(self) -> int:
        return len(self.fields) + 2


BYPASS_LAYOUT = RowLayout.of(TelemetrySample)
SAMPLE_FIELDS: tuple[str, ...] = BYPASS_LAYOUT.fields
LATENESS_COLUMN = BYPASS_LAYOUT.lateness_column
COMPUTE_COLUMN = BYPASS_LAYOUT.compute_column
"""The bypass rig's columns (a ring of another rig type: `TelemetryRing.layout`)."""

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
"""The bypass rig's parameters in those slots; another rig type names its own."""
_FLOAT_SLOTS = 8


class TelemetryRing:
    """The shared block: header of int64 slots, then `capacity` rows of float64."""

    def __init__(
        self,
        capacity: int = 8192,
        name: str | None = None,
        layout: RowLayout = BYPASS_LAYOUT,
        applied_names: tuple[str, ...] = APPLIED_PARAMS,
    ) -> None:
        """A new ring of `capacity` rows, or (with `name`) the existing one of that name;
        both sides give the same rig type's `layout` and parameter names."""
        if len(applied_names) > _FLOAT_SLOTS:
            raise ValueError(f"at most {_FLOAT_SLOTS} applied parameters, got {applied_names}")
        self.layout = layout
        self.applied_names = applied_names
        columns = layout.columns
        create = name is None
        header_bytes = 8 * (_HEADER_SLOTS + _FLOAT_SLOTS)
        size = header_bytes + 8 * columns * capacity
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
            (capacity, columns), np.float64, buffer, offset=header_bytes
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

    def write(self, sample: Any, lateness_ns: int, compute_ns: int) -> None:
        """One tick's sample (of the ring's rig type) and its timing."""
        count = int(self.header[_WRITE_COUNT])
        row = self.rows[count % self.capacity]
        layout = self.layout
        lateness = len(layout.fields)
        row[:lateness] = [float(getattr(sample, name)) for name in layout.fields]
        row[lateness] = lateness_ns
        row[lateness + 1] = compute_ns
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
        for i, name in enumerate(self.applied_names):
            self.applied[i] = values[name]

    def read_applied(self) -> dict[str, float]:
        """The loop's applied parameters; empty before its first tick."""
        out = {name: float(self.applied[i]) for i, name in enumerate(self.applied_names)}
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


def samples_of_rows(rows: NDArray[np.float64], layout: RowLayout = BYPASS_LAYOUT) -> list[Any]:
    """The sample of each row, with the integer and boolean fields restored."""
    out: list[Any] = []
    ints, bools, struct = layout.int_fields, layout.bool_fields, layout.sample_type
    for row in rows.tolist():
        values: dict[str, object] = {}
        for name, value in zip(layout.fields, row, strict=False):
            if name in ints:
                values[name] = int(value)
            elif name in bools:
                values[name] = value != 0.0
            else:
                values[name] = value
        out.append(msgspec.convert(values, struct))
    return out
