"""The process data of one CiA 402 drive, as drivers/can/config.py maps it, in SI units.

    RPDO1 (0x200 + node)  controlword u16 | target torque i16, per mille of rated torque
    TPDO1 (0x180 + node)  statusword u16  | position actual i32, encoder counts
    TPDO2 (0x280 + node)  velocity actual i32, rpm | current actual i32, mA

All little-endian, as CANopen is. In CST the target torque is per mille of the rated
torque (0x6076 = nominal current x torque constant), so per mille of `rated_current_A`
is the same command in amperes. Each direction is a precompiled `struct.Struct`; the
tick encodes with `pack_into` into a buffer it owns and decodes with `unpack_from`, so a
frame costs one small tuple and nothing else. The master encodes RPDOs and decodes
TPDOs; the device emulator does the converse with the same codec.
Dataflow position: `write commands` (RPDO1) and `read sensors` (TPDO1, TPDO2).
"""

from __future__ import annotations

import math
import struct

from drivers.can.config import DriveConfig

RPDO1 = struct.Struct("<Hh")
TPDO1 = struct.Struct("<Hi")
TPDO2 = struct.Struct("<ii")

_pack_rpdo1 = RPDO1.pack_into

I16_MIN, I16_MAX = -(1 << 15), (1 << 15) - 1
I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1
_TWO_PI = 2.0 * math.pi
_RAD_S_PER_RPM = _TWO_PI / 60.0


def _saturate_i32(value: float) -> int:
    """Round to the nearest whole number inside INTEGER32; NaN is 0."""
    if math.isnan(value):
        return 0
    if value >= I32_MAX:
        return I32_MAX
    if value <= I32_MIN:
        return I32_MIN
    return round(value)


def _wrap_i32(value: int) -> int:
    """A counter that overflows as a drive's position actual does."""
    return (value + (1 << 31)) % (1 << 32) - (1 << 31)


class DrivePdoCodec:
    """RPDO1, TPDO1 and TPDO2 of one drive, converting to and from SI units.

    `current_limit_A` is the most current a target torque may ask for: commands beyond
    it saturate there (and always inside INTEGER16), and NaN commands zero torque, so no
    value the tick computes can put an out-of-range torque on the wire.
    """

    __slots__ = (
        "_A_per_per_mille",
        "_counts_per_rad",
        "_per_mille_high",
        "_per_mille_low",
        "_per_mille_per_A",
        "_rad_per_count",
        "current_limit_A",
        "rated_current_A",
    )

    def __init__(self, drive: DriveConfig, current_limit_A: float | None = None) -> None:
        if current_limit_A is not None and not current_limit_A >= 0.0:
            raise ValueError(f"{drive.name}: current limit {current_limit_A} A is not >= 0")
        self.rated_current_A = drive.rated_current_A
        self._per_mille_per_A = 1000.0 / drive.rated_current_A
        self._A_per_per_mille = drive.rated_current_A / 1000.0
        high = I16_MAX
        if current_limit_A is not None:
            # floor, so that the decoded command never exceeds the limit
            high = min(high, math.floor(current_limit_A * self._per_mille_per_A + 1e-9))
        self._per_mille_high = high
        self._per_mille_low = -high if current_limit_A is not None else I16_MIN
        self.current_limit_A = high * self._A_per_per_mille
        """The limit as the wire can say it: a whole number of per mille."""
        self._rad_per_count = _TWO_PI / drive.encoder_counts_per_rev
        self._counts_per_rad = drive.encoder_counts_per_rev / _TWO_PI

    # -- master side: RPDO1 out, TPDO1 and TPDO2 in --

    def target_torque_per_mille(self, current_A: float) -> int:
        """The 0x6071 value of a current: rounded, saturated, NaN -> 0."""
        per_mille = current_A * self._per_mille_per_A
        if math.isnan(per_mille):
            return 0
        if per_mille >= self._per_mille_high:
            return self._per_mille_high
        if per_mille <= self._per_mille_low:
            return self._per_mille_low
        return round(per_mille)

    def encode_rpdo1_into(self, buffer: bytearray, controlword: int, current_A: float) -> int:
        """Write RPDO1 into `buffer` (4 bytes or more); returns the per mille sent."""
        # target_torque_per_mille inlined: this runs for each drive in every tick
        per_mille = current_A * self._per_mille_per_A
        if math.isnan(per_mille):
            result = 0
        elif per_mille >= self._per_mille_high:
            result = self._per_mille_high
        elif per_mille <= self._per_mille_low:
            result = self._per_mille_low
        else:
            result = round(per_mille)
        _pack_rpdo1(buffer, 0, controlword, result)
        return result

    def encode_rpdo1(self, controlword: int, current_A: float) -> bytes:
        return RPDO1.pack(controlword, self.target_torque_per_mille(current_A))

    def decode_tpdo1(self, data: bytes | bytearray) -> tuple[int, float]:
        """(statusword, motor position in rad)."""
        statusword, counts = TPDO1.unpack_from(data)
        return statusword, counts * self._rad_per_count

    def decode_tpdo2(self, data: bytes | bytearray) -> tuple[float, float]:
        """(motor velocity in rad/s, motor current in A)."""
        rpm, current_mA = TPDO2.unpack_from(data)
        return rpm * _RAD_S_PER_RPM, current_mA * 1e-3

    # -- drive side (the device emulator): RPDO1 in, TPDO1 and TPDO2 out --

    def decode_rpdo1(self, data: bytes | bytearray) -> tuple[int, float]:
        """(controlword, commanded current in A)."""
        controlword, per_mille = RPDO1.unpack_from(data)
        return controlword, per_mille * self._A_per_per_mille

    def position_counts(self, position_rad: float) -> int:
        """Encoder counts of a motor angle, wrapping at INTEGER32 as a drive's counter."""
        counts = position_rad * self._counts_per_rad
        if not math.isfinite(counts):
            return 0
        return _wrap_i32(round(counts))

    def encode_tpdo1_into(self, buffer: bytearray, statusword: int, position_rad: float) -> None:
        TPDO1.pack_into(buffer, 0, statusword, self.position_counts(position_rad))

    def encode_tpdo2_into(self, buffer: bytearray, velocity_rad_s: float, current_A: float) -> None:
        TPDO2.pack_into(
            buffer,
            0,
            _saturate_i32(velocity_rad_s / _RAD_S_PER_RPM),
            _saturate_i32(current_A * 1e3),
        )

    def encode_tpdo1(self, statusword: int, position_rad: float) -> bytes:
        return TPDO1.pack(statusword, self.position_counts(position_rad))

    def encode_tpdo2(self, velocity_rad_s: float, current_A: float) -> bytes:
        buffer = bytearray(TPDO2.size)
        self.encode_tpdo2_into(buffer, velocity_rad_s, current_A)
        return bytes(buffer)
