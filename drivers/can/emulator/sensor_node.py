"""Emulated sensor nodes of the rig: on each SYNC, one frame with the world's reading.

A node reads its simulated device (ankle or knee encoder, load cell, shank IMU) as a
dict of the reading fields of `drivers.can.config.SENSOR_FIELDS`, in SI units, and
encodes it with a codec callable: the DBC codec of the rig (rig-sensors.dbc) plugs in
there; `StructCodec` is a plain default. The node answers SYNC only; it has no SDO, NMT
or EMCY of its own, being no CANopen device. Faults (node_faults.py): `nan` sends the
codec's encoding of NaN in every field; a codec that cannot encode NaN (integer
signals) raises ValueError on it, and the node sends `nan_frame` instead: for
`StructCodec`, every field at its largest raw value (0x7FFF..., far outside any reading
of the rig). Dataflow position: the world's sensors, behind the sensor bus.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping

import can

from drivers.can.emulator.node_faults import NodeFault
from drivers.interfaces import AngleSensor, ForceSensor, Imu

SYNC_COB_ID = 0x080

Readings = Mapping[str, float]
"""Reading field -> value in SI units (`SENSOR_FIELDS`)."""
Encode = Callable[[Readings], bytes]
"""Readings -> the frame's data bytes; raises ValueError for what it cannot encode."""
Send = Callable[[can.Message], None]


class StructCodec:
    """Fixed-point little-endian integers, one per reading field: value = raw x scale."""

    def __init__(self, fields: tuple[str, ...], formats: str, scales: tuple[float, ...]) -> None:
        if not (len(fields) == len(formats) == len(scales)):
            raise ValueError("one format character and one scale per field")
        self.fields = fields
        self._struct = struct.Struct("<" + formats)
        self._scales = scales
        self._limits = [_int_range(code) for code in formats]

    @property
    def size(self) -> int:
        return self._struct.size

    def encode(self, readings: Readings) -> bytes:
        """Saturates at the integer range, as a sensor's output does; NaN: ValueError."""
        raws = []
        for name, scale, (low, high) in zip(self.fields, self._scales, self._limits, strict=True):
            value = readings[name]
            if math.isnan(value):
                raise ValueError(f"{name}: an integer signal has no NaN")
            raw = value / scale
            raws.append(high if raw >= high else low if raw <= low else round(raw))
        return self._struct.pack(*raws)

    def decode(self, data: bytes) -> dict[str, float]:
        raws = self._struct.unpack(data)
        return {n: r * s for n, r, s in zip(self.fields, raws, self._scales, strict=True)}

    def out_of_range_frame(self) -> bytes:
        """Every field at its largest raw value: what `nan` sends with this codec."""
        return self._struct.pack(*(high for _, high in self._limits))


def _int_range(code: str) -> tuple[int, int]:
    bits = 8 * struct.calcsize("<" + code)
    if code.islower():
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


DEFAULT_CODECS: dict[str, StructCodec] = {
    "ankle_encoder": StructCodec(("angle_rad",), "i", (1e-6,)),
    "knee_encoder": StructCodec(("angle_rad",), "i", (1e-6,)),
    "load_cell": StructCodec(("force_N",), "i", (0.01,)),
    "imu": StructCodec(
        ("angular_velocity_rad_s", "accel_forward_m_s2", "accel_along_shank_m_s2"),
        "hhh",
        (1e-3, 0.01, 0.01),
    ),
}
"""Plain codecs by sensor role: 4-byte encoder and load-cell frames, a 6-byte IMU frame."""


def angle_readings(sensor: AngleSensor) -> Callable[[], Readings]:
    return lambda: {"angle_rad": sensor.read().angle_rad}


def force_readings(sensor: ForceSensor) -> Callable[[], Readings]:
    return lambda: {"force_N": sensor.read().force_N}


def imu_readings(imu: Imu) -> Callable[[], Readings]:
    def read() -> Readings:
        sample = imu.read()
        return {
            "angular_velocity_rad_s": sample.angular_velocity_rad_s,
            "accel_forward_m_s2": sample.accel_forward_m_s2,
            "accel_along_shank_m_s2": sample.accel_along_shank_m_s2,
        }

    return read


class EmulatedSensor:
    """One sensor node: its frame on `can_id` at each SYNC."""

    def __init__(
        self,
        name: str,
        can_id: int,
        read: Callable[[], Readings],
        encode: Encode,
        send: Send,
        *,
        nan_frame: bytes | None = None,
        on_bus_off: Callable[[], None] | None = None,
    ) -> None:
        self.name = name
        self.can_id = can_id
        self._read = read
        self._encode = encode
        self._send_frame = send
        self._on_bus_off = on_bus_off
        self.fault = NodeFault.NONE
        self._last: bytes | None = None
        fields = tuple(read())
        try:
            self._nan_frame = encode(dict.fromkeys(fields, math.nan))
        except (ValueError, OverflowError):
            if nan_frame is None:
                raise ValueError(
                    f"sensor {name}: its codec cannot encode NaN; give a nan_frame"
                ) from None
            self._nan_frame = nan_frame

    def on_frame(self, msg: can.Message, now_ns: int) -> None:
        if msg.arbitration_id == SYNC_COB_ID and not (msg.is_extended_id or msg.is_error_frame):
            self._on_sync()

    def tick(self, now_ns: int) -> None:
        """No timers: a sensor node sends on SYNC only."""

    def inject(self, fault: NodeFault) -> None:
        """Show a fault from now on (NONE clears it); see node_faults.py."""
        self.fault = fault
        if fault is NodeFault.EMCY:
            self._send_frame(can.Message(is_error_frame=True, is_extended_id=False))
        elif fault is NodeFault.BUS_OFF and self._on_bus_off is not None:
            self._on_bus_off()

    def _on_sync(self) -> None:
        fault = self.fault
        if fault in (NodeFault.SILENT, NodeFault.EMCY, NodeFault.BUS_OFF):
            return
        if fault is NodeFault.NAN:
            data = self._nan_frame
        elif fault is NodeFault.STUCK and self._last is not None:
            data = self._last
        else:
            data = self._encode(self._read())
        self._last = data
        self._send_frame(can.Message(arbitration_id=self.can_id, data=data, is_extended_id=False))
