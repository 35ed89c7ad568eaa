"""The sensor nodes' frames, from the rig's DBC to precompiled codecs for the tick.

cantools reads the DBC once, at start-up; what it finds for each configured message
becomes a `struct.Struct` (byte order, signedness and width of every signal) plus a scale
and an offset per reading field, so the tick decodes a frame in one `unpack_from` and a
multiply-add per field: 0.4-0.6 us a frame here, where cantools 45 takes 1.5-2 us
(docs/can-transport.md). What a Struct cannot say is refused here, naming the message
and the signal: a signal that does not start on a byte or is not 8, 16, 32 or 64 bits
wide, a multiplexed one, a configured message or signal the DBC lacks. A signal's
[min|max] in the DBC is what a reading may be: a value outside it (a sensor's error
code, a corrupt frame) is no reading and decodes to NaN, which the safety gate latches
as `non_finite_sensor`. The device emulator uses the same codecs the other way
(`encode_into`: SI -> frame, saturated at [min|max]; `invalid_frame`: what `nan` sends).
Dataflow position: start-up (`load_sensor_codecs`), then `read sensors` in the tick.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.errors import UnsupportedDatabaseFormatError

from drivers.can.config import SENSOR_FIELDS, CanConfig, CanConfigError, SensorConfig

_INT_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}
_FLOAT_CODES = {32: "f", 64: "d"}


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """Where one signal sits in its frame and how its raw value becomes SI."""

    field: str
    """The reading field (`SENSOR_FIELDS`) it gives."""
    signal: str
    byte_offset: int
    width_bytes: int
    big_endian: bool
    code: str
    """Its `struct` format character."""
    scale: float
    offset: float
    raw_min: float
    raw_max: float
    is_float: bool
    minimum: float = -math.inf
    """The DBC's [min|max] in SI units (unbounded where it gives none)."""
    maximum: float = math.inf


@dataclass(frozen=True, slots=True)
class _Group:
    """Signals of one byte order that one Struct unpacks, in the order of `layouts`."""

    codec: struct.Struct
    byte_offset: int
    layouts: tuple[SignalLayout, ...]


class SensorCodec:
    """One sensor role's frame: decode to SI reading fields, encode from them.

    `decode` returns the fields in the order of `fields` (the order of
    drivers.can.config.SENSOR_FIELDS for the role).
    """

    __slots__ = (
        "_encode_steps",
        "_groups",
        "_maxima",
        "_minima",
        "_offsets",
        "_positions",
        "_scales",
        "_single",
        "_steps",
        "fields",
        "frame_id",
        "is_extended_id",
        "length",
        "message",
        "role",
    )

    def __init__(
        self,
        role: str,
        message: str,
        frame_id: int,
        is_extended_id: bool,
        length: int,
        layouts: Sequence[SignalLayout],
    ) -> None:
        self.role = role
        self.message = message
        self.frame_id = frame_id
        self.is_extended_id = is_extended_id
        self.length = length
        self.fields = tuple(layout.field for layout in layouts)
        self._groups = _groups(layouts)
        # (group, position in its tuple, scale, offset) for each field, in field order
        where = {
            layout.field: (g, p) for g, group in enumerate(self._groups)
            for p, layout in enumerate(group.layouts)
        }  # fmt: skip
        steps = []
        for layout in layouts:
            g, p = where[layout.field]
            steps.append((g, p, layout.scale, layout.offset))
        self._steps = tuple(steps)
        self._single = self._groups[0] if len(self._groups) == 1 else None
        self._positions = tuple(p for _, p, _, _ in steps)
        self._scales = tuple(k for _, _, k, _ in steps)
        self._offsets = tuple(o for _, _, _, o in steps)
        self._encode_steps = tuple(
            (layout, struct.Struct((">" if layout.big_endian else "<") + layout.code))
            for layout in layouts
        )
        self._minima = tuple(layout.minimum for layout in layouts)
        self._maxima = tuple(layout.maximum for layout in layouts)

    def __repr__(self) -> str:
        return f"SensorCodec({self.role!r}, {self.message!r}, 0x{self.frame_id:X})"

    def decode(self, data: bytes | bytearray) -> tuple[float, ...]:
        """The reading fields of one frame, in SI units, NaN for a value outside its
        signal's [min|max]; the frame must have `length` bytes (a driver counts other
        lengths as bad frames before it calls this)."""
        if len(data) != self.length:
            raise ValueError(f"{self.message}: {len(data)} data bytes, the DBC says {self.length}")
        values = self._scaled(data)
        lo, hi = self._minima, self._maxima
        # unrolled for the rig's messages, as `_scaled` is
        n = len(values)
        if n == 1:
            if lo[0] <= values[0] <= hi[0]:
                return values
        elif n == 3:
            a, b, c = values
            if lo[0] <= a <= hi[0] and lo[1] <= b <= hi[1] and lo[2] <= c <= hi[2]:
                return values
        elif all(a <= v <= b for v, a, b in zip(values, lo, hi, strict=True)):
            return values
        return tuple(
            [v if a <= v <= b else math.nan for v, a, b in zip(values, lo, hi, strict=True)]
        )

    def _scaled(self, data: bytes | bytearray) -> tuple[float, ...]:
        single = self._single
        if single is not None:
            raw = single.codec.unpack_from(data, single.byte_offset)
            p, k, o = self._positions, self._scales, self._offsets
            # unrolled for the rig's messages: half the time of a comprehension
            n = len(p)
            if n == 1:
                return (raw[p[0]] * k[0] + o[0],)
            if n == 3:
                return (raw[p[0]] * k[0] + o[0], raw[p[1]] * k[1] + o[1], raw[p[2]] * k[2] + o[2])
            return tuple(
                [raw[i] * scale + offset for i, scale, offset in zip(p, k, o, strict=True)]
            )
        raws = [g.codec.unpack_from(data, g.byte_offset) for g in self._groups]
        return tuple([raws[g][p] * k + o for g, p, k, o in self._steps])

    def encode_into(self, buffer: bytearray, values: Sequence[float]) -> None:
        """Write the fields' values (SI, in `fields` order) into `buffer`, rounded to the
        signals' resolution and saturated at their raw range; NaN is sent as 0. Bytes
        of the frame that no configured signal covers are left as they are."""
        if len(values) != len(self._encode_steps):
            raise ValueError(f"{self.message}: {len(values)} values for fields {self.fields}")
        for (layout, codec), value in zip(self._encode_steps, values, strict=True):
            codec.pack_into(buffer, layout.byte_offset, _raw(layout, value))

    def encode(self, values: Sequence[float]) -> bytes:
        buffer = bytearray(self.length)
        self.encode_into(buffer, values)
        return bytes(buffer)

    def invalid_frame(self) -> bytes:
        """A frame whose every signal is at a raw value outside its [min|max], which
        decodes to NaN: what a sensor sends for "no valid reading". ValueError naming the
        signal when its [min|max] leaves no raw value outside it."""
        buffer = bytearray(self.length)
        for layout, codec in self._encode_steps:
            if layout.is_float:
                codec.pack_into(buffer, layout.byte_offset, math.nan)
                continue
            outside = [
                raw for raw in (layout.raw_max, layout.raw_min)
                if not layout.minimum <= raw * layout.scale + layout.offset <= layout.maximum
            ]  # fmt: skip
            if not outside:
                raise ValueError(
                    f"{self.message}: signal {layout.signal!r} has no raw value outside "
                    f"[{layout.minimum:g}|{layout.maximum:g}]: no invalid frame to send"
                )
            codec.pack_into(buffer, layout.byte_offset, int(outside[0]))
        return bytes(buffer)


def _raw(layout: SignalLayout, value: float) -> float | int:
    value = min(max(value, layout.minimum), layout.maximum)  # NaN passes
    raw = (value - layout.offset) / layout.scale
    if math.isnan(raw):
        return 0
    if layout.is_float:
        return raw
    if raw >= layout.raw_max:
        return int(layout.raw_max)
    if raw <= layout.raw_min:
        return int(layout.raw_min)
    return round(raw)


def _groups(layouts: Sequence[SignalLayout]) -> tuple[_Group, ...]:
    """As few Structs as cover the signals: one per byte order, more if they overlap."""
    groups: list[list[SignalLayout]] = []
    for layout in sorted(layouts, key=lambda s: (s.big_endian, s.byte_offset)):
        for members in groups:
            last = members[-1]
            if (
                last.big_endian == layout.big_endian
                and last.byte_offset + last.width_bytes <= layout.byte_offset
            ):
                members.append(layout)
                break
        else:
            groups.append([layout])
    result = []
    for members in groups:
        fmt = ">" if members[0].big_endian else "<"
        cursor = members[0].byte_offset
        for layout in members:
            fmt += "x" * (layout.byte_offset - cursor) + layout.code
            cursor = layout.byte_offset + layout.width_bytes
        result.append(_Group(struct.Struct(fmt), members[0].byte_offset, tuple(members)))
    return tuple(result)


def signal_layout(field: str, message: Message, signal: Signal, where: str) -> SignalLayout:
    """The precompiled layout of one DBC signal; CanConfigError at `where` when a
    Struct cannot decode it."""
    name = f"signal {signal.name!r} of message {message.name!r}"
    big_endian = signal.byte_order == "big_endian"
    # cantools gives the least significant bit of a little-endian signal, and the most
    # significant bit (DBC numbering: bit 7 of a byte is its first) of a big-endian one.
    aligned = signal.start % 8 == (7 if big_endian else 0)
    codes = _FLOAT_CODES if signal.is_float else _INT_CODES
    if not aligned or signal.length not in codes:
        raise CanConfigError(
            where,
            f"{name} has {signal.length} bits from bit {signal.start} ({signal.byte_order}): "
            "the tick's codecs need a signal of 8, 16, 32 or 64 bits that starts on a byte",
        )
    if signal.is_multiplexer or signal.multiplexer_ids is not None:
        raise CanConfigError(where, f"{name} is multiplexed: the tick's codecs cannot follow")
    byte_offset = signal.start // 8
    width_bytes = signal.length // 8
    if byte_offset + width_bytes > message.length:
        raise CanConfigError(where, f"{name} ends past the message's {message.length} bytes")
    scale = float(signal.scale)
    if scale == 0.0 or not math.isfinite(scale):
        raise CanConfigError(where, f"{name} has a scale of {signal.scale}")
    code = codes[signal.length]
    if not signal.is_float and not signal.is_signed:
        code = code.upper()
    if signal.is_signed or signal.is_float:
        raw_min, raw_max = -(2.0 ** (signal.length - 1)), 2.0 ** (signal.length - 1) - 1
    else:
        raw_min, raw_max = 0.0, 2.0**signal.length - 1
    return SignalLayout(
        field=field,
        signal=signal.name,
        byte_offset=byte_offset,
        width_bytes=width_bytes,
        big_endian=big_endian,
        code=code,
        scale=scale,
        offset=float(signal.offset),
        raw_min=raw_min,
        raw_max=raw_max,
        is_float=bool(signal.is_float),
        minimum=-math.inf if signal.minimum is None else float(signal.minimum),
        maximum=math.inf if signal.maximum is None else float(signal.maximum),
    )


def compile_sensor_codecs(
    database: Database, sensors: Mapping[str, SensorConfig], dbc_name: str = "the DBC"
) -> dict[str, SensorCodec]:
    """A codec for each configured sensor role, by role; CanConfigError naming the
    field, the message and the signal when the DBC does not give what is configured."""
    by_name = {message.name: message for message in database.messages}
    taken: dict[str, str] = {}
    codecs = {}
    for role, sensor in sensors.items():
        where = f"can.sensors.{role}.message"
        message = by_name.get(sensor.message)
        if message is None:
            known = ", ".join(sorted(by_name)) or "none"
            raise CanConfigError(
                where, f"no message {sensor.message!r} in {dbc_name} (it has: {known})"
            )
        if sensor.message in taken:
            raise CanConfigError(where, f"{sensor.message!r} is already {taken[sensor.message]}'s")
        taken[sensor.message] = role
        signals = {signal.name: signal for signal in message.signals}
        layouts = []
        for field in SENSOR_FIELDS.get(role, tuple(sensor.signals)):
            signal_where = f"can.sensors.{role}.signals.{field}"
            signal_name = sensor.signals.get(field)
            if signal_name is None:
                raise CanConfigError(signal_where, "missing")
            signal = signals.get(signal_name)
            if signal is None:
                known = ", ".join(sorted(signals)) or "none"
                raise CanConfigError(
                    signal_where,
                    f"no signal {signal_name!r} in message {message.name!r} of {dbc_name} "
                    f"(it has: {known})",
                )
            layouts.append(signal_layout(field, message, signal, signal_where))
        codecs[role] = SensorCodec(
            role,
            message.name,
            message.frame_id,
            bool(message.is_extended_frame),
            message.length,
            layouts,
        )
    return codecs


def load_dbc(path: Path, where: str = "can.sensors.dbc") -> Database:
    """The DBC at `path`, parsed by cantools; CanConfigError naming the file otherwise."""
    try:
        database = cantools.database.load_file(path, database_format="dbc")
    except (OSError, UnsupportedDatabaseFormatError) as error:
        raise CanConfigError(where, f"{path}: {error}") from error
    if not isinstance(database, Database):
        raise CanConfigError(where, f"{path}: not a CAN database")
    return database


def load_sensor_codecs(config: CanConfig) -> dict[str, SensorCodec]:
    """The codecs of the `[can.sensors]` of a RIG.toml, from its DBC."""
    return compile_sensor_codecs(load_dbc(config.dbc), config.sensors, config.dbc.name)
