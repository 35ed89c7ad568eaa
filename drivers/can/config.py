"""The CAN rig as a RIG.toml declares it: channels, the CiA 402 drives, the sensor nodes.

    [can.master]
    node_id = 127                 # the master's own id: its heartbeat is 0x700 + node_id
    heartbeat_period_ms = 10      # the loop produces it; the drives consume it
    drain_budget_us = 500         # how long a tick may poll for this cycle's frames
    max_bad_frames = 10           # wrong length or unexpected ID: a fault past this many

    [can.channels.drives]         # one python-can bus per channel
    interface = "socketcan"       # any python-can interface: socketcan, pcan, kvaser, ...
    channel = "can0"
    bitrate = 1000000

    [can.drives.ankle_drive]      # a CiA 402 drive (maxon EPOS4 class), CST mode
    channel = "drives"
    node_id = 1
    product_code = 0x1234         # 0x1018:02, checked at bring-up
    rated_current_A = 8.0         # the current of 1000 per mille of 0x6071 / 0x6076
    encoder_counts_per_rev = 4096 # motor encoder, quadrature counts
    heartbeat_timeout_ms = 50     # 0x1016: the drive disables after this without ours
    heartbeat_period_ms = 10      # 0x1017: the drive's own heartbeat

    [can.sensors]
    channel = "sensors"
    dbc = "rig-sensors.dbc"       # relative to the RIG.toml
    [can.sensors.ankle_encoder]   # role -> DBC message and the signal of each reading field
    message = "AnkleEncoder"
    signals = { angle_rad = "AnkleAngle" }

    [can.wearer]                  # optional: the wearer's leg, for drawing and reports
    thigh_length_m = 0.45
    shank_length_m = 0.45

Every error names the field (`can.drives.ankle_drive.node_id`). Roles are the names of
`drivers.interfaces.RigDevices` that a CAN node serves. Dataflow position: start-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

DRIVE_ROLES = ("ankle_drive", "bowden_drive")
SENSOR_FIELDS: dict[str, tuple[str, ...]] = {
    "ankle_encoder": ("angle_rad",),
    "knee_encoder": ("angle_rad",),
    "load_cell": ("force_N",),
    "imu": ("angular_velocity_rad_s", "accel_forward_m_s2", "accel_along_shank_m_s2"),
}
"""Each sensor role and the reading fields its DBC signals give, in SI units."""
NODE_NAMES = (*DRIVE_ROLES, *SENSOR_FIELDS)
"""The names `biartic emulate --fault NODE:KIND@SECONDS` takes."""


class CanConfigError(ValueError):
    """A `[can]` table that does not describe a rig; `field` is its dotted path."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


@dataclass(frozen=True, slots=True)
class ChannelConfig:
    name: str
    interface: str
    """A python-can interface name; the drivers never look at which one."""
    channel: str
    bitrate: int


@dataclass(frozen=True, slots=True)
class MasterConfig:
    node_id: int = 127
    heartbeat_period_ms: int = 10
    drain_budget_us: int = 500
    max_bad_frames: int = 10


@dataclass(frozen=True, slots=True)
class DriveConfig:
    name: str
    channel: str
    node_id: int
    product_code: int
    rated_current_A: float
    encoder_counts_per_rev: int
    heartbeat_timeout_ms: int = 50
    heartbeat_period_ms: int = 10

    @property
    def rpdo1_cob_id(self) -> int:
        """Controlword (u16) and target torque (i16), little-endian, in that order."""
        return 0x200 + self.node_id

    @property
    def tpdo1_cob_id(self) -> int:
        """Statusword (u16) and position actual (i32)."""
        return 0x180 + self.node_id

    @property
    def tpdo2_cob_id(self) -> int:
        """Velocity actual (i32, rpm) and current actual (i32, mA, 0x30D1:02)."""
        return 0x280 + self.node_id

    @property
    def emcy_cob_id(self) -> int:
        return 0x080 + self.node_id

    @property
    def heartbeat_cob_id(self) -> int:
        return 0x700 + self.node_id

    @property
    def sdo_request_cob_id(self) -> int:
        return 0x600 + self.node_id

    @property
    def sdo_response_cob_id(self) -> int:
        return 0x580 + self.node_id


@dataclass(frozen=True, slots=True)
class SensorConfig:
    name: str
    message: str
    """The DBC message that carries this sensor's readings."""
    signals: dict[str, str]
    """Reading field (SENSOR_FIELDS) -> DBC signal name, already in SI units by the DBC."""


@dataclass(frozen=True, slots=True)
class WearerConfig:
    """The wearer's leg in the rig (`RigBackend.segments`); the defaults are those of
    the simulated wearer."""

    thigh_length_m: float = 0.45
    shank_length_m: float = 0.45


@dataclass(frozen=True, slots=True)
class CanConfig:
    master: MasterConfig
    channels: dict[str, ChannelConfig]
    drives: dict[str, DriveConfig]
    sensor_channel: str
    dbc: Path
    sensors: dict[str, SensorConfig]
    wearer: WearerConfig = field(default_factory=WearerConfig)

    def channel_of(self, node: str) -> ChannelConfig:
        """The channel a node (drive or sensor role) is on."""
        name = self.drives[node].channel if node in self.drives else self.sensor_channel
        return self.channels[name]


def load_can_config(table: dict[str, object], base_dir: Path) -> CanConfig:
    """A CanConfig from the `[can]` table of a RIG.toml; `dbc` is resolved against
    `base_dir` (the RIG.toml's directory). Raises CanConfigError naming the field."""
    root = _Table(table, "can")
    master = _master(root.table("master", required=False))
    channels = {name: _channel(name, t) for name, t in root.table("channels").tables()}
    if not channels:
        raise CanConfigError("can.channels", "declare at least one channel")
    drives_table = root.table("drives")
    drives = {name: _drive(name, t, channels) for name, t in drives_table.tables()}
    for role in DRIVE_ROLES:
        if role not in drives:
            raise CanConfigError(f"can.drives.{role}", "missing: the rig has two drives")
    for name in drives:
        if name not in DRIVE_ROLES:
            raise CanConfigError(f"can.drives.{name}", f"not a drive ({', '.join(DRIVE_ROLES)})")
    _unique_node_ids(drives, master)
    sensors_table = root.table("sensors")
    sensor_channel = sensors_table.string("channel")
    if sensor_channel not in channels:
        raise CanConfigError(
            "can.sensors.channel", f"{sensor_channel!r} is not a channel ({', '.join(channels)})"
        )
    dbc = base_dir / sensors_table.string("dbc")
    sensors = {}
    for role, fields in SENSOR_FIELDS.items():
        sensors[role] = _sensor(role, sensors_table.table(role), fields)
    sensors_table.no_other(("channel", "dbc", *SENSOR_FIELDS))
    wearer = _wearer(root.table("wearer", required=False))
    root.no_other(("master", "channels", "drives", "sensors", "wearer"))
    return CanConfig(master, channels, drives, sensor_channel, dbc, sensors, wearer)


class _Table:
    """One TOML table with its dotted path, for errors that name the field."""

    def __init__(self, values: object, path: str) -> None:
        if not isinstance(values, dict):
            raise CanConfigError(path, "must be a table")
        self.values: dict[str, object] = values
        self.path = path

    def table(self, key: str, required: bool = True) -> _Table:
        value = self.values.get(key)
        if value is None:
            if required:
                raise CanConfigError(f"{self.path}.{key}", "missing")
            value = {}
        return _Table(value, f"{self.path}.{key}")

    def tables(self) -> list[tuple[str, _Table]]:
        return [(key, _Table(value, f"{self.path}.{key}")) for key, value in self.values.items()]

    def string(self, key: str) -> str:
        value = self.values.get(key)
        if not isinstance(value, str) or not value:
            raise CanConfigError(f"{self.path}.{key}", "must be a non-empty string")
        return value

    def integer(self, key: str, low: int, high: int, default: int | None = None) -> int:
        value = self.values.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise CanConfigError(f"{self.path}.{key}", f"must be a whole number in [{low}, {high}]")
        return value

    def number(self, key: str) -> float:
        value = self.values.get(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not (math.isfinite(value) and value > 0.0)
        ):
            raise CanConfigError(f"{self.path}.{key}", "must be a positive number")
        return float(value)

    def no_other(self, known: tuple[str, ...]) -> None:
        for key in self.values:
            if key not in known:
                raise CanConfigError(
                    f"{self.path}.{key}", f"unknown field (known: {', '.join(known)})"
                )


def _master(t: _Table) -> MasterConfig:
    defaults = MasterConfig()
    t.no_other(("node_id", "heartbeat_period_ms", "drain_budget_us", "max_bad_frames"))
    return MasterConfig(
        node_id=t.integer("node_id", 1, 127, defaults.node_id),
        heartbeat_period_ms=t.integer("heartbeat_period_ms", 1, 1000, defaults.heartbeat_period_ms),
        drain_budget_us=t.integer("drain_budget_us", 50, 900, defaults.drain_budget_us),
        max_bad_frames=t.integer("max_bad_frames", 0, 1_000_000, defaults.max_bad_frames),
    )


def _wearer(t: _Table) -> WearerConfig:
    defaults = WearerConfig()
    t.no_other(("thigh_length_m", "shank_length_m"))
    lengths = []
    for key in ("thigh_length_m", "shank_length_m"):
        length = t.number(key) if key in t.values else getattr(defaults, key)
        if not 0.2 <= length <= 0.8:
            raise CanConfigError(f"{t.path}.{key}", f"{length} m is not in [0.2, 0.8] m")
        lengths.append(length)
    return WearerConfig(*lengths)


def _channel(name: str, t: _Table) -> ChannelConfig:
    t.no_other(("interface", "channel", "bitrate"))
    return ChannelConfig(
        name=name,
        interface=t.string("interface"),
        channel=t.string("channel"),
        bitrate=t.integer("bitrate", 10_000, 1_000_000, 1_000_000),
    )


def _drive(name: str, t: _Table, channels: dict[str, ChannelConfig]) -> DriveConfig:
    t.no_other(
        (
            "channel",
            "node_id",
            "product_code",
            "rated_current_A",
            "encoder_counts_per_rev",
            "heartbeat_timeout_ms",
            "heartbeat_period_ms",
        )
    )
    channel = t.string("channel")
    if channel not in channels:
        raise CanConfigError(
            f"{t.path}.channel", f"{channel!r} is not a channel ({', '.join(channels)})"
        )
    return DriveConfig(
        name=name,
        channel=channel,
        node_id=t.integer("node_id", 1, 127),
        product_code=t.integer("product_code", 0, 0xFFFF_FFFF),
        rated_current_A=t.number("rated_current_A"),
        encoder_counts_per_rev=t.integer("encoder_counts_per_rev", 4, 1 << 24),
        heartbeat_timeout_ms=t.integer("heartbeat_timeout_ms", 1, 65_535, 50),
        heartbeat_period_ms=t.integer("heartbeat_period_ms", 1, 65_535, 10),
    )


def _unique_node_ids(drives: dict[str, DriveConfig], master: MasterConfig) -> None:
    seen: dict[tuple[str, int], str] = {("*", master.node_id): "the master"}
    for name, drive in drives.items():
        for key in ((drive.channel, drive.node_id), ("*", drive.node_id)):
            other = seen.get(key)
            if other is not None and other != name:
                raise CanConfigError(
                    f"can.drives.{name}.node_id", f"{drive.node_id} is taken by {other}"
                )
        seen[(drive.channel, drive.node_id)] = name
        seen[("*", drive.node_id)] = name


def _sensor(role: str, t: _Table, fields: tuple[str, ...]) -> SensorConfig:
    t.no_other(("message", "signals"))
    signals_table = t.table("signals")
    signals = {}
    for reading in fields:
        signals[reading] = signals_table.string(reading)
    signals_table.no_other(fields)
    return SensorConfig(name=role, message=t.string("message"), signals=signals)
