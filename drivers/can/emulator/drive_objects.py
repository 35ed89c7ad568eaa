"""The object dictionary of the emulated EPOS4-class drive: the objects of NOTES.md with
the values and write rules of a drive, and its PDOs with their factory mapping.

Factory state (what a master finds after power-on or NMT reset): heartbeat producer and
consumer off (0x1017 = 0, 0x1016:01 = 0), 0x6007 = 1 (fault on a lost connection), no
mode of operation (0x6060 = 0), PDOs enabled on their predefined COB-IDs but mapped as
the EPOS4 ships them, not as the rig needs them (RPDO1: controlword; TPDO1: statusword;
TPDO2: statusword and mode display), so a master has to remap. Only CST (mode 10) is
emulated; 0x6060 refuses every other mode. Motor data (0x3001) may not change while
operation is enabled. Dataflow position: the emulated drive's memory.
"""

from __future__ import annotations

from typing import Protocol

from drivers.can.config import DriveConfig
from drivers.can.emulator.drive_states import (
    SW_FOLLOWS_COMMAND,
    SW_INTERNAL_LIMIT,
    SW_REMOTE,
    DriveState,
    state_bits,
)
from drivers.can.emulator.object_dictionary import (
    Access,
    DataType,
    Entry,
    ObjectDictionary,
    SdoAbortCode,
    SdoAbortError,
)
from drivers.can.emulator.pdo_channels import PdoChannel

DEVICE_TYPE = 0x0002_0192
"""0x1000: CiA 402 (0x192), servo drive (0x0002)."""
VENDOR_ID = 0x0000_00FB
"""0x1018:01: maxon motor's CiA vendor ID."""
DEVICE_NAME = b"EPOS4 (emulated)"
"""0x1008, longer than 4 bytes, so reading it takes a segmented upload."""
SUPPORTED_MODES = 1 << 9
"""0x6502: bit 9, cyclic synchronous torque."""
MODE_CST = 10

CONTROLWORD = 0x6040_0010
TARGET_TORQUE = 0x6071_0010
STATUSWORD = 0x6041_0010
MODE_DISPLAY = 0x6061_0008
POSITION_ACTUAL = 0x6064_0020
VELOCITY_ACTUAL = 0x606C_0020
CURRENT_ACTUAL = 0x30D1_0220
"""PDO mapping entries: index << 16 | sub-index << 8 | bits."""


class DriveHooks(Protocol):
    """What the objects read from, and report to, the drive that holds them."""

    @property
    def state(self) -> DriveState: ...
    @property
    def saturated(self) -> bool: ...
    @property
    def error_register(self) -> int: ...
    def position_counts(self) -> int: ...
    def velocity_rpm(self) -> int: ...
    def current_mA(self) -> int: ...
    def on_controlword(self, controlword: int) -> None: ...
    def on_heartbeat_written(self, value: int) -> None: ...


class DriveObjects:
    """The dictionary and PDOs of one drive; live objects read the drive through hooks."""

    def __init__(
        self,
        drive: DriveHooks,
        config: DriveConfig,
        current_limit_A: float,
        torque_constant_Nm_per_A: float,
    ) -> None:
        self._drive = drive
        od = self.od = ObjectDictionary()
        u8, u16, u32 = DataType.UNSIGNED8, DataType.UNSIGNED16, DataType.UNSIGNED32
        i8, i16, i32 = DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32
        ro, rw, const = Access.RO, Access.RW, Access.CONST
        limit_mA = round(current_limit_A * 1000.0)

        od.add(Entry(0x1000, 0, "device type", u32, const, DEVICE_TYPE))
        od.add(Entry(0x1001, 0, "error register", u8, ro, getter=lambda: drive.error_register))
        name = Entry(0x1008, 0, "device name", DataType.VISIBLE_STRING, const, text=DEVICE_NAME)
        od.add(name)
        od.add(Entry(0x1016, 0, "consumer heartbeat entries", u8, const, 1))
        od.add(
            Entry(
                0x1016,
                1,
                "consumer heartbeat time",
                u32,
                rw,
                check=self._check_consumer,
                on_write=drive.on_heartbeat_written,
            )
        )
        od.add(
            Entry(
                0x1017, 0, "producer heartbeat time", u16, rw, on_write=drive.on_heartbeat_written
            )
        )
        od.add(Entry(0x1018, 0, "identity entries", u8, const, 4))
        od.add(Entry(0x1018, 1, "vendor ID", u32, ro, VENDOR_ID))
        od.add(Entry(0x1018, 2, "product code", u32, ro, config.product_code))
        od.add(Entry(0x1018, 3, "revision number", u32, ro, 0x0001_0000))
        od.add(Entry(0x1018, 4, "serial number", u32, ro, 0x4000_0000 | config.node_id))

        od.add(Entry(0x3001, 0, "motor data entries", u8, const, 5))
        for sub, what, default, high in (
            (1, "nominal current (mA)", round(config.rated_current_A * 1000.0), limit_mA),
            (2, "output current limit (mA)", limit_mA, limit_mA),
            (5, "torque constant (uNm/A)", round(torque_constant_Nm_per_A * 1e6), None),
        ):
            od.add(
                Entry(
                    0x3001,
                    sub,
                    what,
                    u32,
                    rw,
                    default,
                    low=1,
                    high=high,
                    check=self._refuse_while_enabled(f"0x3001:{sub:02X}"),
                )
            )
        od.add(Entry(0x30D1, 0, "current actual entries", u8, const, 2))
        od.add(Entry(0x30D1, 1, "current actual averaged (mA)", i32, ro, mappable=True,
                     getter=drive.current_mA))  # fmt: skip
        od.add(Entry(0x30D1, 2, "current actual (mA)", i32, ro, mappable=True,
                     getter=drive.current_mA))  # fmt: skip

        od.add(Entry(0x6007, 0, "abort connection option code", i16, rw, 1,
                     check=_one_of(0x6007, (0, 1, 2, 3))))  # fmt: skip
        od.add(Entry(0x6040, 0, "controlword", u16, rw, mappable=True,
                     on_write=drive.on_controlword))  # fmt: skip
        od.add(Entry(0x6041, 0, "statusword", u16, ro, mappable=True, getter=self.statusword))
        od.add(Entry(0x6060, 0, "modes of operation", i8, rw, 0, mappable=True,
                     check=_one_of(0x6060, (MODE_CST,))))  # fmt: skip
        od.add(Entry(0x6061, 0, "modes of operation display", i8, ro, mappable=True,
                     getter=lambda: od.value(0x6060)))  # fmt: skip
        od.add(Entry(0x6064, 0, "position actual value", i32, ro, mappable=True,
                     getter=drive.position_counts))  # fmt: skip
        od.add(Entry(0x606C, 0, "velocity actual value (rpm)", i32, ro, mappable=True,
                     getter=drive.velocity_rpm))  # fmt: skip
        od.add(Entry(0x6071, 0, "target torque (per mille)", i16, rw, mappable=True))
        od.add(Entry(0x6076, 0, "motor rated torque (uNm)", u32, ro,
                     getter=lambda: od.value(0x3001, 1) * od.value(0x3001, 5) // 1000))  # fmt: skip
        od.add(Entry(0x60B2, 0, "torque offset (per mille)", i16, rw, mappable=True))
        od.add(Entry(0x60C2, 0, "interpolation time period entries", u8, const, 2))
        od.add(Entry(0x60C2, 1, "interpolation time period value", u8, rw, 1))
        od.add(Entry(0x60C2, 2, "interpolation time index", i8, rw, -3, low=-6, high=0))
        od.add(Entry(0x6502, 0, "supported drive modes", u32, ro, SUPPORTED_MODES))

        node = config.node_id
        self.rpdos = (PdoChannel(od, False, 1, 0x200 + node, (CONTROLWORD,)),)
        self.tpdos = (
            PdoChannel(od, True, 1, 0x180 + node, (STATUSWORD,)),
            PdoChannel(od, True, 2, 0x280 + node, (STATUSWORD, MODE_DISPLAY)),
        )

    def statusword(self) -> int:
        drive = self._drive
        word = state_bits(drive.state) | SW_REMOTE
        if drive.state is DriveState.OPERATION_ENABLED and self.od.value(0x6060) == MODE_CST:
            word |= SW_FOLLOWS_COMMAND
            if drive.saturated:
                word |= SW_INTERNAL_LIMIT
        return word

    def _check_consumer(self, value: int) -> None:
        node, time_ms = value >> 16, value & 0xFFFF
        if value >> 24 or (time_ms and not 1 <= node <= 127):
            raise SdoAbortError(SdoAbortCode.INVALID_VALUE, f"0x1016:01: node {node}")

    def _refuse_while_enabled(self, where: str) -> _Check:
        def check(_value: int) -> None:
            if self._drive.state is DriveState.OPERATION_ENABLED:
                raise SdoAbortError(SdoAbortCode.DEVICE_STATE, f"{where}: operation is enabled")

        return check


class _Check(Protocol):
    def __call__(self, value: int, /) -> None: ...


def _one_of(index: int, allowed: tuple[int, ...]) -> _Check:
    def check(value: int) -> None:
        if value not in allowed:
            raise SdoAbortError(
                SdoAbortCode.INVALID_VALUE, f"0x{index:04X}: {value} is not supported"
            )

    return check
