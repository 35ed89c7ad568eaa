"""A deterministic CAN wire for tests of the CAN backend: emulated nodes behind python-can.

`WireBus` is a python-can `virtual` bus whose `send` returns only after the emulated
nodes on its channel have handled the frame, so every answer (SDO responses, TPDOs,
sensor frames) is queued before the backend drains: no thread, no sleep, no race. It
is registered as the python-can interface "biartic-test-wire" by `register_wire`, so
the backend opens it as it would open any interface. `EmulatedCanRig` owns
the nodes: the CiA 402 drives and sensor nodes of drivers/can/emulator in front of a
simulated world (drivers/sim), which runs one period per SYNC of the drives' channel
before the nodes sample it. Time for the nodes is the world's time.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import tomllib
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import can
import pytest
from can.interfaces.virtual import VirtualBus

from drivers.can.config import CanConfig, load_can_config
from drivers.can.emulator.drive_node import EmulatedDrive
from drivers.can.emulator.sensor_node import (
    EmulatedSensor,
    Encode,
    angle_readings,
    force_readings,
    imu_readings,
)
from drivers.can.sensor_codecs import SensorCodec, load_sensor_codecs
from drivers.sim.rig import SimRigConfig, SimulatedRig
from server.normative import normative_curves

INTERFACE = "biartic-test-wire"
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rig-emulated.toml"
SYNC_COB_ID = 0x080
PERIOD_S = 0.001

_WIRES: dict[str, EmulatedCanRig] = {}
"""Bus channel -> the rig whose nodes are on it."""
_counter = itertools.count()


def register_wire(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make "biartic-test-wire" a python-can interface for one test, in python-can's own
    registry, as a package's `can.interface` entry point would."""
    monkeypatch.setitem(can.interfaces.BACKENDS, INTERFACE, ("tests.can_wire", "WireBus"))
    valid = can.interfaces.VALID_INTERFACES | {INTERFACE}
    monkeypatch.setattr("can.util.VALID_INTERFACES", valid)


def wire_config() -> CanConfig:
    """examples/rig-emulated.toml's [can] on channels of this test's own."""
    document = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))
    config = load_can_config(document["can"], EXAMPLE.parent)
    n = next(_counter)
    channels = {
        name: dataclasses.replace(ch, interface=INTERFACE, channel=f"can-test-{n}-{name}")
        for name, ch in config.channels.items()
    }
    return dataclasses.replace(config, channels=channels)


def with_drives(config: CanConfig, **changes: Any) -> CanConfig:
    """`config` with both drives changed as the master sees them (e.g. product_code)."""
    drives = {name: dataclasses.replace(d, **changes) for name, d in config.drives.items()}
    return dataclasses.replace(config, drives=drives)


class WireBus(VirtualBus):
    """The master's side of a test channel: a send is handled by the nodes before it
    returns. `fail_sends` makes it refuse as a full transmit queue does; `bus_state` is
    what `state` reports."""

    def __init__(self, channel: Any, **kwargs: Any) -> None:
        kwargs.pop("bitrate", None)
        super().__init__(channel=channel, **kwargs)
        self.name = str(channel)
        self.rig = _WIRES[self.name]
        self.rig.master_buses[self.name] = self
        self.fail_sends = False
        self.bus_state = can.BusState.ACTIVE

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_sends:
            raise can.CanOperationError("Transmit buffer full")
        super().send(msg, timeout)
        self.rig.deliver(self.name)

    @property
    def state(self) -> can.BusState:
        return self.bus_state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.bus_state = new_state


class EmulatedCanRig:
    """The two drives and four sensor nodes of `config`, with a simulated world."""

    def __init__(
        self,
        config: CanConfig,
        seed: int = 1,
        drives: tuple[str, ...] | None = None,
        mismatch: float = 0.0,
    ) -> None:
        """`drives`: the drives that are on the bus (None: all configured); `mismatch`:
        of the world's plant (SimRigConfig)."""
        self.config = config
        world_config = SimRigConfig(seed=seed, mismatch=mismatch)
        self.world = SimulatedRig(world_config, normative_curves(1.0))
        self.codecs = load_sensor_codecs(config)
        self.master_buses: dict[str, WireBus] = {}
        self.node_buses: dict[str, can.BusABC] = {}
        self._lock = threading.RLock()
        self._nodes: dict[str, list[EmulatedDrive | EmulatedSensor]] = {}
        for ch in config.channels.values():
            _WIRES[ch.channel] = self
            self.node_buses[ch.channel] = can.Bus(interface="virtual", channel=ch.channel)
            self._nodes[ch.channel] = []
        world = self.world
        motors = {"ankle_drive": world.ankle_drive, "bowden_drive": world.bowden_drive}
        a, b = world.config.ankle, world.config.bowden
        params = {
            "ankle_drive": (a.current_limit_A, a.torque_constant_Nm_per_A),
            "bowden_drive": (b.current_limit_A, b.torque_constant_Nm_per_A),
        }
        self.drives: dict[str, EmulatedDrive] = {}
        self.drives_channel = config.channel_of("ankle_drive").channel
        for name in tuple(config.drives) if drives is None else drives:
            drive_config = config.drives[name]
            channel = config.channel_of(name).channel
            limit_A, kt = params[name]
            drive = EmulatedDrive(
                drive_config,
                motors[name],
                self.node_buses[channel].send,
                current_limit_A=limit_A,
                torque_constant_Nm_per_A=kt,
            )
            drive.power_on(world.time_ns)
            self.drives[name] = drive
            self._nodes[channel].append(drive)
        readings = {
            "ankle_encoder": angle_readings(world.ankle_encoder),
            "knee_encoder": angle_readings(world.knee_encoder),
            "load_cell": force_readings(world.force_sensor),
            "imu": imu_readings(world.imu),
        }
        self.sensors: dict[str, EmulatedSensor] = {}
        sensor_channel = config.channels[config.sensor_channel].channel
        for role, read in readings.items():
            codec = self.codecs[role]
            sensor = EmulatedSensor(
                role, codec.frame_id, read, _encoder(codec), self.node_buses[sensor_channel].send
            )
            self.sensors[role] = sensor
            self._nodes[sensor_channel].append(sensor)
        self.syncs = 0

    def deliver(self, channel: str) -> None:
        """Every frame the nodes of `channel` have not yet handled, in order."""
        with self._lock:
            bus = self.node_buses[channel]
            while (msg := bus.recv(0.0)) is not None:
                if msg.arbitration_id == SYNC_COB_ID and channel == self.drives_channel:
                    self.world.advance(PERIOD_S)  # with the currents applied at the last SYNC
                    self.syncs += 1
                    self.tick_nodes(self.world.time_ns)
                for node in self._nodes[channel]:
                    node.on_frame(msg, self.world.time_ns)

    def tick_nodes(self, now_ns: int) -> None:
        """The nodes' timers at `now_ns` (heartbeats, the master's heartbeat timeout)."""
        with self._lock:
            for nodes in self._nodes.values():
                for node in nodes:
                    node.tick(now_ns)

    def send_from_node(self, channel_name: str, msg: can.Message) -> None:
        """A frame on a channel (by its config name) from the nodes' side."""
        self.node_buses[self.config.channels[channel_name].channel].send(msg)

    def sniffer(self, channel_name: str) -> can.BusABC:
        """A bus that sees every frame on a channel (by its config name)."""
        return can.Bus(interface="virtual", channel=self.config.channels[channel_name].channel)

    def close(self) -> None:
        for channel, bus in self.node_buses.items():
            bus.shutdown()
            _WIRES.pop(channel, None)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _encoder(codec: SensorCodec) -> Encode:
    return lambda readings: codec.encode([readings[field] for field in codec.fields])
