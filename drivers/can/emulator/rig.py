"""The emulated CAN rig: the simulated world behind its six CAN nodes, paced by SYNC.

The world is the simulated backend's (drivers/sim: the same plant, wearer and devices
as `drivers = "sim"`, made from the same `SimSettings`); in front of it stand the two
CiA 402 drives (drive_node.py), whose device side is the world's simulated motor drives,
and the four sensor nodes (sensor_node.py) with the rig's DBC codecs.

Time: the world runs one period per SYNC cycle, not on a clock, so the emulated rig
runs at the master's pace and stands still without it. At its k-th SYNC a node answers
with the world as of k-1 periods (TPDOs and sensor frames), a drive applies the RPDOs
received since its last SYNC, and once every channel with a drive has seen its k-th
SYNC the world runs its k-th period with the currents just applied: one cycle of
command delay, as on the rig. A sensor node on a channel of its own answers from a
short history by its own channel's SYNC count, so the order in which the two channels'
SYNCs are handled does not matter. The drives' timers (heartbeats, the master's
heartbeat timeout) run on the owner's clock (`tick(now_ns)`), SYNC or not.
The object owns no socket and no clock: the emulator process feeds it frames and time.
Dataflow position: the world, behind the bus.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Protocol

import can

from drivers.backends import SimSettings
from drivers.can.config import DRIVE_ROLES, SENSOR_FIELDS, CanConfig, CanConfigError
from drivers.can.emulator.drive_node import SYNC_COB_ID, EmulatedDrive
from drivers.can.emulator.node_faults import NodeFault
from drivers.can.emulator.sensor_node import (
    EmulatedSensor,
    Encode,
    Readings,
    angle_readings,
    force_readings,
    imu_readings,
)
from drivers.can.sensor_codecs import SensorCodec
from drivers.interfaces import WearerGait
from drivers.sim.backend import SimulatedBackend
from drivers.sim.rig import SimulatedRig

ChannelSend = Callable[[str, can.Message], None]
"""(channel name of the config, frame): how a node's frame reaches its bus."""
_HISTORY_STEPS = 4
"""Periods of sensor readings kept for a channel whose SYNC is handled late."""


class Node(Protocol):
    def on_frame(self, msg: can.Message, now_ns: int) -> None: ...

    def tick(self, now_ns: int) -> None: ...

    def inject(self, fault: NodeFault) -> None: ...


class EmulatedRig:
    """The world and its nodes; frames in by channel, frames out through `send`."""

    def __init__(
        self,
        config: CanConfig,
        codecs: Mapping[str, SensorCodec],
        sim: SimSettings,
        gait: WearerGait,
        send: ChannelSend,
        on_bus_off: Callable[[str, str], None] | None = None,
        stand_until_driven: bool = False,
    ) -> None:
        """`on_bus_off(node, channel)` is called when a node goes bus-off.
        `stand_until_driven`: the wearer stands in the reference pose of a calibration
        (knee extended, shank still, foot neutral and unloaded, cable slack) until a
        drive first carries a current, then walks on, as a person on the rig would:
        the operator can calibrate, and the walk begins with the start."""
        self.config = config
        self._send = send
        self._on_bus_off = on_bus_off
        self._backend = SimulatedBackend(sim, gait)
        self._backend.open()
        self.world: SimulatedRig = self._backend.rig
        self.standing = stand_until_driven
        """The wearer stands in the reference pose, waiting for the first current."""
        if stand_until_driven:
            self.world.hold_reference_pose(True)
        self.steps = 0
        """Periods the world has run."""
        self._syncs = dict.fromkeys(config.channels, 0)
        self._drive_channels = tuple(sorted({config.drives[r].channel for r in DRIVE_ROLES}))
        self._live: dict[str, Callable[[], Readings]] = {
            "ankle_encoder": angle_readings(self.world.ankle_encoder),
            "knee_encoder": angle_readings(self.world.knee_encoder),
            "load_cell": force_readings(self.world.force_sensor),
            "imu": imu_readings(self.world.imu),
        }
        self._history: dict[int, dict[str, Readings]] = {0: self._sample()}
        self.drives = {role: self._drive(role) for role in DRIVE_ROLES}
        self.sensors = {role: self._sensor(role, codecs) for role in SENSOR_FIELDS}
        self.nodes: dict[str, Node] = {**self.drives, **self.sensors}
        self._by_channel: dict[str, list[Node]] = {name: [] for name in config.channels}
        for name, node in self.nodes.items():
            self._by_channel[config.channel_of(name).name].append(node)
        self._powered: set[str] = set()

    # what the emulator process calls --------------------------------------------------

    def power_on(self, channel: str, now_ns: int) -> None:
        """Switch on the drives of a channel: each sends its boot-up message. Once."""
        if channel in self._powered:
            return
        self._powered.add(channel)
        for drive in self.drives.values():
            if drive.config.channel == channel:
                drive.power_on(now_ns)

    def on_frame(self, channel: str, msg: can.Message, now_ns: int) -> bool:
        """Hand a received frame to the channel's nodes; whether it was a SYNC."""
        is_sync = msg.arbitration_id == SYNC_COB_ID and not (
            msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame
        )
        if is_sync:
            self.advance_due()  # a late world catches up before anyone answers
            self._syncs[channel] += 1
        for node in self._by_channel[channel]:
            node.on_frame(msg, now_ns)
        return is_sync

    def advance_due(self) -> int:
        """Run the periods whose SYNC every drive channel has seen; how many ran."""
        due = min(self._syncs[c] for c in self._drive_channels) - self.steps
        period_s = self._backend.config.period_s
        world = self.world
        for _ in range(due):
            if self.standing and (
                world.ankle_drive.commanded_current_A or world.bowden_drive.commanded_current_A
            ):
                self.standing = False
                world.hold_reference_pose(False)
            world.advance(period_s)
            self.steps += 1
            self._history[self.steps] = self._sample()
            self._history.pop(self.steps - _HISTORY_STEPS, None)
        return max(due, 0)

    def take_pose(self, pose: str) -> None:
        """The wearer does what the operator was asked for an experiment (`SimulatedRig.
        take_pose`); from then on it no longer waits for a first current to walk."""
        self.standing = False
        self.world.take_pose(pose)

    def tick(self, now_ns: int) -> None:
        """The nodes' timers, on the owner's clock."""
        for node in self.nodes.values():
            node.tick(now_ns)

    def next_timer_ns(self) -> int | None:
        """The earliest heartbeat timeout a drive watches for, if any."""
        due = [t for drive in self.drives.values() if (t := drive.next_timer_ns()) is not None]
        return min(due, default=None)

    def inject(self, node: str, fault: NodeFault) -> None:
        self.nodes[node].inject(fault)

    def syncs(self, channel: str) -> int:
        return self._syncs[channel]

    def close(self) -> None:
        """The world's drives at zero current."""
        self._backend.close()

    # building ---------------------------------------------------------------------------

    def _drive(self, role: str) -> EmulatedDrive:
        drive = self.config.drives[role]
        backend = self._backend
        params = backend.ankle if role == "ankle_drive" else backend.bowden
        motor = self.world.ankle_drive if role == "ankle_drive" else self.world.bowden_drive
        return EmulatedDrive(
            drive,
            motor,
            self._sender(drive.channel),
            current_limit_A=params.current_limit_A,
            torque_constant_Nm_per_A=params.torque_constant_Nm_per_A,
            on_bus_off=self._bus_off_hook(role, drive.channel),
        )

    def _sensor(self, role: str, codecs: Mapping[str, SensorCodec]) -> EmulatedSensor:
        codec = codecs[role]
        if codec.is_extended_id:
            raise CanConfigError(
                f"can.sensors.{role}.message",
                f"{codec.message} has an extended id: the emulated sensor nodes send 11-bit ids",
            )
        channel = self.config.sensor_channel
        return EmulatedSensor(
            role,
            codec.frame_id,
            lambda: self._reading(role, channel),
            _encoder(codec),
            self._sender(channel),
            # every signal outside the DBC's [min|max]: decodes to NaN
            nan_frame=codec.invalid_frame(),
            on_bus_off=self._bus_off_hook(role, channel),
        )

    def _sender(self, channel: str) -> Callable[[can.Message], None]:
        send = self._send
        return lambda msg: send(channel, msg)

    def _bus_off_hook(self, node: str, channel: str) -> Callable[[], None]:
        def hook() -> None:
            if self._on_bus_off is not None:
                self._on_bus_off(node, channel)

        return hook

    def _sample(self) -> dict[str, Readings]:
        return {role: read() for role, read in self._live.items()}

    def _reading(self, role: str, channel: str) -> Readings:
        """The world as of the channel's last SYNC, or the newest if that is gone."""
        wanted = self._syncs[channel] - 1
        readings = self._history.get(wanted) or self._history[self.steps]
        return readings[role]


def _encoder(codec: SensorCodec) -> Encode:
    """A sensor node's codec: readings in SI -> the DBC frame. NaN raises ValueError, so
    the node sends its `nan_frame` (the codec itself would send NaN as 0)."""
    fields = codec.fields

    def encode(readings: Readings) -> bytes:
        values = [readings[name] for name in fields]
        if any(math.isnan(value) for value in values):
            raise ValueError(f"{codec.message}: NaN is sent as the out-of-range frame")
        return codec.encode(values)

    return encode
