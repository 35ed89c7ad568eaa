"""The PDOs of an emulated node: their communication and mapping objects, and the rules
a drive enforces when a master remaps them.

A PDO's mapping may change only while the PDO is disabled (bit 31 of its COB-ID set)
and, entry by entry, only while its sub-index 0 is 0; its CAN-ID may change only while
it is disabled. That is the COB-ID "bit 31 dance" of every CANopen bring-up. Only the
synchronous transmission types are emulated: TPDOs go out on every n-th SYNC (1..240),
RPDOs are applied at the next SYNC (0..240) or on reception (254, 255).
The SYNC path reads a PDO through its `layout()`: CAN-ID, transmission type, mapped
objects and one precompiled struct, built again only after a write to the communication
area (a remap, an NMT reset), never per frame.
Dataflow position: between the bus and the drive's object dictionary.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from drivers.can.emulator.object_dictionary import (
    Access,
    DataType,
    Entry,
    ObjectDictionary,
    SdoAbortCode,
    SdoAbortError,
)

PDO_INVALID = 1 << 31
"""COB-ID bit 31: the PDO does not exist (is disabled)."""
RTR_NOT_ALLOWED = 1 << 30
EXTENDED_ID = 1 << 29
MAX_MAPPED = 8
MAX_PDO_BITS = 64

_RESTRICTED_IDS = (
    range(0x000, 0x080),
    range(0x101, 0x181),
    range(0x581, 0x600),
    range(0x601, 0x680),
    range(0x6E0, 0x700),
    range(0x701, 0x800),
)
"""CAN-IDs CiA 301 reserves for NMT, SDO and error control; no PDO may take them."""


_STRUCT_CODES = {(1, False): "B", (2, False): "H", (4, False): "I",
                 (1, True): "b", (2, True): "h", (4, True): "i"}  # fmt: skip


@dataclass(frozen=True, slots=True)
class PdoLayout:
    """A PDO as its communication and mapping objects are now."""

    valid: bool
    cob_id: int
    trans_type: int
    entries: tuple[Entry, ...]
    """The mapped objects, in frame order."""
    codec: struct.Struct
    """Their values, little-endian, back to back."""

    @property
    def synchronous(self) -> bool:
        return self.trans_type <= 240

    def pack(self) -> bytes:
        """A TPDO's data from the present values of its objects."""
        return self.codec.pack(*[entry.read() for entry in self.entries])

    def unpack(self, data: bytes) -> tuple[int, ...] | None:
        """An RPDO's values, in `entries` order; None when the frame's length is not the
        mapping's."""
        if len(data) != self.codec.size:
            return None
        return self.codec.unpack(data)


@dataclass(slots=True)
class PdoChannel:
    """One PDO: its objects in the dictionary, and packing of its data."""

    od: ObjectDictionary
    transmit: bool
    number: int
    """1 for RPDO1 / TPDO1, ..."""
    default_cob_id: int
    default_mapping: tuple[int, ...]
    """Mapping entries, index << 16 | sub-index << 8 | bits."""
    default_trans_type: int = 1
    syncs_since_sent: int = field(default=0)
    _layout: PdoLayout | None = field(default=None, repr=False)
    _layout_stamp: int = field(default=-1, repr=False)
    """The dictionary's `communication_writes` when `_layout` was built."""

    def __post_init__(self) -> None:
        od = self.od
        com, mapping = self.com_index, self.map_index
        highest = 5 if self.transmit else 2
        od.add(
            Entry(com, 0, "highest sub-index supported", DataType.UNSIGNED8, Access.CONST, highest)
        )
        default_id = self.default_cob_id | (RTR_NOT_ALLOWED if self.transmit else 0)
        od.add(
            Entry(
                com,
                1,
                "COB-ID",
                DataType.UNSIGNED32,
                Access.RW,
                default_id,
                check=self._check_cob_id,
            )
        )
        od.add(
            Entry(
                com,
                2,
                "transmission type",
                DataType.UNSIGNED8,
                Access.RW,
                self.default_trans_type,
                check=self._check_trans_type,
                on_write=self._restart_count,
            )
        )
        if self.transmit:  # present, as on a drive, but unused by synchronous PDOs
            od.add(Entry(com, 3, "inhibit time", DataType.UNSIGNED16, Access.RW, 0))
            od.add(Entry(com, 5, "event timer", DataType.UNSIGNED16, Access.RW, 0))
        od.add(
            Entry(
                mapping,
                0,
                "number of mapped objects",
                DataType.UNSIGNED8,
                Access.RW,
                len(self.default_mapping),
                high=MAX_MAPPED,
                check=self._check_count,
            )
        )
        for sub in range(1, MAX_MAPPED + 1):
            default = self.default_mapping[sub - 1] if sub <= len(self.default_mapping) else 0
            od.add(
                Entry(
                    mapping,
                    sub,
                    f"mapped object {sub}",
                    DataType.UNSIGNED32,
                    Access.RW,
                    default,
                    check=self._check_mapping,
                )
            )

    @property
    def com_index(self) -> int:
        return (0x1800 if self.transmit else 0x1400) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1A00 if self.transmit else 0x1600) + self.number - 1

    @property
    def valid(self) -> bool:
        return not self.od.value(self.com_index, 1) & PDO_INVALID

    @property
    def cob_id(self) -> int:
        return self.od.value(self.com_index, 1) & 0x7FF

    @property
    def trans_type(self) -> int:
        return self.od.value(self.com_index, 2)

    def mapped(self) -> list[Entry]:
        """The mapped objects, in frame order."""
        count = self.od.value(self.map_index, 0)
        return [self._target(self.od.value(self.map_index, sub)) for sub in range(1, count + 1)]

    def layout(self) -> PdoLayout:
        """What the SYNC path needs of this PDO, rebuilt only after the communication area
        changed."""
        stamp = self.od.communication_writes
        layout = self._layout
        if layout is None or self._layout_stamp != stamp:
            entries = tuple(self.mapped())
            codes = "".join(_STRUCT_CODES[e.dtype.size, e.dtype.signed] for e in entries)
            layout = PdoLayout(
                self.valid, self.cob_id, self.trans_type, entries, struct.Struct("<" + codes)
            )
            self._layout, self._layout_stamp = layout, stamp
        return layout

    def due(self, trans_type: int) -> bool:
        """Count one SYNC; True when this TPDO (of that transmission type) goes out on it."""
        self.syncs_since_sent += 1
        if self.syncs_since_sent >= trans_type:
            self.syncs_since_sent = 0
            return True
        return False

    # the drive's rules for remapping --------------------------------------------------

    def _where(self, index: int) -> str:
        kind = "TPDO" if self.transmit else "RPDO"
        return f"{kind}{self.number} 0x{index:04X}"

    def _check_cob_id(self, value: int) -> None:
        where = self._where(self.com_index)
        can_id = value & 0x1FFF_FFFF
        if value & EXTENDED_ID or can_id > 0x7FF:
            raise SdoAbortError(
                SdoAbortCode.INVALID_VALUE, f"{where}: 29-bit CAN-IDs are not supported"
            )
        if any(can_id in ids for ids in _RESTRICTED_IDS):
            raise SdoAbortError(
                SdoAbortCode.INVALID_VALUE, f"{where}: CAN-ID 0x{can_id:03X} is reserved"
            )
        if self.valid and not value & PDO_INVALID and can_id != self.cob_id:
            raise SdoAbortError(
                SdoAbortCode.INVALID_VALUE, f"{where}: disable the PDO to change its CAN-ID"
            )

    def _check_trans_type(self, value: int) -> None:
        allowed = 1 <= value <= 240 if self.transmit else value <= 240 or value >= 254
        if not allowed:
            raise SdoAbortError(
                SdoAbortCode.INVALID_VALUE,
                f"{self._where(self.com_index)}: transmission type {value}",
            )

    def _restart_count(self, _value: int) -> None:
        self.syncs_since_sent = 0

    def _check_count(self, value: int) -> None:
        where = self._where(self.map_index)
        if self.valid:
            raise SdoAbortError(SdoAbortCode.UNSUPPORTED_ACCESS, f"{where}: disable the PDO first")
        entries = [self._target(self.od.value(self.map_index, sub)) for sub in range(1, value + 1)]
        if sum(e.bits for e in entries) > MAX_PDO_BITS:
            raise SdoAbortError(SdoAbortCode.PDO_TOO_LONG, where)

    def _check_mapping(self, value: int) -> None:
        where = self._where(self.map_index)
        if self.valid or self.od.value(self.map_index, 0) != 0:
            raise SdoAbortError(
                SdoAbortCode.UNSUPPORTED_ACCESS,
                f"{where}: disable the PDO and set sub-index 0 to 0",
            )
        if value != 0:
            self._target(value)

    def _target(self, mapping: int) -> Entry:
        """The object a mapping entry names, if this PDO may carry it."""
        index, sub, bits = mapping >> 16, (mapping >> 8) & 0xFF, mapping & 0xFF
        where = f"{self._where(self.map_index)}: 0x{index:04X}:{sub:02X}"
        try:
            entry = self.od.entry(index, sub)
        except SdoAbortError:
            raise SdoAbortError(SdoAbortCode.NOT_MAPPABLE, f"{where} does not exist") from None
        direction_ok = entry.access.readable if self.transmit else entry.access.writable
        if not (entry.mappable and direction_ok and entry.bits == bits):
            raise SdoAbortError(SdoAbortCode.NOT_MAPPABLE, f"{where} of {bits} bits")
        return entry
