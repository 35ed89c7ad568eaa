"""A small CANopen object dictionary with the checks a real drive makes on SDO access.

The emulated drive keeps its objects here; the SDO server reads and writes them as
bytes, PDOs read and write them as integers. A write that a real drive would refuse
raises `SdoAbortError` with the CiA 301 abort code it would answer. Dataflow position: the
emulated drive's memory, behind its SDO server and PDOs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, IntEnum


class SdoAbortCode(IntEnum):
    """The CiA 301 SDO abort codes the emulated nodes answer."""

    TOGGLE_BIT = 0x0503_0000
    TIMEOUT = 0x0504_0000
    COMMAND_UNKNOWN = 0x0504_0001
    UNSUPPORTED_ACCESS = 0x0601_0000
    WRITE_ONLY = 0x0601_0001
    READ_ONLY = 0x0601_0002
    NO_OBJECT = 0x0602_0000
    NOT_MAPPABLE = 0x0604_0041
    PDO_TOO_LONG = 0x0604_0042
    LENGTH_MISMATCH = 0x0607_0010
    LENGTH_TOO_HIGH = 0x0607_0012
    LENGTH_TOO_LOW = 0x0607_0013
    NO_SUBINDEX = 0x0609_0011
    INVALID_VALUE = 0x0609_0030
    VALUE_TOO_HIGH = 0x0609_0031
    VALUE_TOO_LOW = 0x0609_0032
    GENERAL = 0x0800_0000
    DEVICE_STATE = 0x0800_0022


class SdoAbortError(Exception):
    """An access the node refuses, with the abort code it answers."""

    def __init__(self, code: SdoAbortCode, what: str) -> None:
        super().__init__(f"{what}: {code.name} (0x{code.value:08X})")
        self.code = code


class DataType(Enum):
    """CiA 301 basic data types, by (size in bytes, signed); strings have no fixed size."""

    UNSIGNED8 = (1, False)
    UNSIGNED16 = (2, False)
    UNSIGNED32 = (4, False)
    INTEGER8 = (1, True)
    INTEGER16 = (2, True)
    INTEGER32 = (4, True)
    VISIBLE_STRING = (0, False)

    @property
    def size(self) -> int:
        return self.value[0]

    @property
    def signed(self) -> bool:
        return self.value[1]

    @property
    def low(self) -> int:
        return -(1 << (8 * self.size - 1)) if self.signed else 0

    @property
    def high(self) -> int:
        bits = 8 * self.size
        return (1 << (bits - 1)) - 1 if self.signed else (1 << bits) - 1


class Access(Enum):
    RO = "ro"
    RW = "rw"
    WO = "wo"
    CONST = "const"

    @property
    def readable(self) -> bool:
        return self is not Access.WO

    @property
    def writable(self) -> bool:
        return self in (Access.RW, Access.WO)


Check = Callable[[int], None]
"""Raises SdoAbortError when a value may not be written now (the device's own rules)."""


@dataclass(slots=True)
class Entry:
    """One sub-index. `getter` makes it live (read from the drive at each access);
    `on_write` runs after a write has passed every check."""

    index: int
    subindex: int
    name: str
    dtype: DataType
    access: Access
    default: int = 0
    text: bytes = b""
    """The value of a VISIBLE_STRING (read-only here)."""
    low: int | None = None
    high: int | None = None
    mappable: bool = False
    getter: Callable[[], int] | None = None
    check: Check | None = None
    on_write: Callable[[int], None] | None = None
    value: int = 0

    def __post_init__(self) -> None:
        self.value = self.default

    @property
    def bits(self) -> int:
        return 8 * self.dtype.size

    def read(self) -> int:
        return self.getter() if self.getter is not None else self.value


COMMUNICATION_AREA = range(0x1000, 0x2000)
"""CiA 301's communication profile area: identity, heartbeat, SDO and PDO objects."""


class ObjectDictionary:
    """The objects of one node, by (index, sub-index)."""

    def __init__(self) -> None:
        self._entries: dict[tuple[int, int], Entry] = {}
        self._indices: set[int] = set()
        self.communication_writes = 0
        """Counts writes and resets in the communication area (COMMUNICATION_AREA): what
        is derived from those objects, a PDO's layout say, is stale when it changed."""

    def add(self, entry: Entry) -> Entry:
        key = (entry.index, entry.subindex)
        if key in self._entries:
            raise ValueError(f"0x{entry.index:04X}:{entry.subindex:02X} is declared twice")
        self._entries[key] = entry
        self._indices.add(entry.index)
        return entry

    def entry(self, index: int, subindex: int) -> Entry:
        """The entry, or SdoAbortError with the code a drive answers for a missing one."""
        found = self._entries.get((index, subindex))
        if found is None:
            code = SdoAbortCode.NO_SUBINDEX if index in self._indices else SdoAbortCode.NO_OBJECT
            raise SdoAbortError(code, f"0x{index:04X}:{subindex:02X}")
        return found

    def value(self, index: int, subindex: int = 0) -> int:
        return self.entry(index, subindex).read()

    def set(self, index: int, subindex: int, value: int) -> None:
        """Set a value from inside the device: no access or range checks."""
        self.entry(index, subindex).value = value
        if index in COMMUNICATION_AREA:
            self.communication_writes += 1

    def upload(self, index: int, subindex: int) -> bytes:
        """The bytes an SDO upload returns."""
        entry = self.entry(index, subindex)
        if not entry.access.readable:
            raise SdoAbortError(SdoAbortCode.WRITE_ONLY, f"0x{index:04X}:{subindex:02X}")
        if entry.dtype is DataType.VISIBLE_STRING:
            return entry.text
        return entry.read().to_bytes(entry.dtype.size, "little", signed=entry.dtype.signed)

    def download(self, index: int, subindex: int, data: bytes) -> None:
        """An SDO download: access, length, range and the device's own checks, then write."""
        entry = self.entry(index, subindex)
        where = f"0x{index:04X}:{subindex:02X}"
        if not entry.access.writable:
            raise SdoAbortError(SdoAbortCode.READ_ONLY, where)
        size = entry.dtype.size
        if len(data) > size:
            raise SdoAbortError(SdoAbortCode.LENGTH_TOO_HIGH, where)
        if len(data) < size:
            raise SdoAbortError(SdoAbortCode.LENGTH_TOO_LOW, where)
        self.write(entry, int.from_bytes(data, "little", signed=entry.dtype.signed))

    def write(self, entry: Entry, value: int) -> None:
        """Write a decoded value (from an SDO or an RPDO) through the range and device checks."""
        where = f"0x{entry.index:04X}:{entry.subindex:02X}"
        if entry.high is not None and value > entry.high:
            raise SdoAbortError(SdoAbortCode.VALUE_TOO_HIGH, where)
        if entry.low is not None and value < entry.low:
            raise SdoAbortError(SdoAbortCode.VALUE_TOO_LOW, where)
        if entry.check is not None:
            entry.check(value)
        entry.value = value
        if entry.index in COMMUNICATION_AREA:
            self.communication_writes += 1
        if entry.on_write is not None:
            entry.on_write(value)

    def reset(self, first_index: int, last_index: int) -> None:
        """Every object in [first_index, last_index] back to its default (an NMT reset)."""
        if first_index < COMMUNICATION_AREA.stop and last_index >= COMMUNICATION_AREA.start:
            self.communication_writes += 1
        for entry in self._entries.values():
            if first_index <= entry.index <= last_index:
                entry.value = entry.default
