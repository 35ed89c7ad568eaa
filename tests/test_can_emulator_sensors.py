"""The emulated sensor nodes as a master sees them on the bus: the world's readings on
each SYNC, and their faults (silent, stuck, nan), over the deterministic wire of
tests/emulated_wire.py.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator

import pytest

from drivers.can.emulator.node_faults import NodeFault
from drivers.can.emulator.sensor_node import (
    DEFAULT_CODECS,
    EmulatedSensor,
    angle_readings,
    force_readings,
    imu_readings,
)
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.devices import (
    SimulatedAngleEncoder,
    SimulatedForceSensor,
    SimulatedShankImu,
)
from tests.emulated_wire import (
    MS,
    Wire,
    open_wire,
)


@pytest.fixture
def wire() -> Iterator[Wire]:
    with open_wire() as w:
        yield w


# sensor nodes ----------------------------------------------------------------------------


def _sensors(wire: Wire) -> tuple[SimulatedAngleEncoder, SimulatedForceSensor, SimulatedShankImu]:
    encoder = SimulatedAngleEncoder(16384)
    force = SimulatedForceSensor(0.0, random.Random(2))
    imu = SimulatedShankImu(ShankImuParams(), random.Random(3))
    encoder.sample(0.25, 0)
    force.sample(812.5, 0)
    for name, can_id, read in (
        ("ankle_encoder", 0x101, angle_readings(encoder)),
        ("load_cell", 0x102, force_readings(force)),
        ("imu", 0x103, imu_readings(imu)),
    ):
        codec = DEFAULT_CODECS[name]
        wire.nodes.append(
            EmulatedSensor(
                name,
                can_id,
                read,
                codec.encode,
                wire.nodes_bus.send,
                nan_frame=codec.out_of_range_frame(),
                on_bus_off=wire.report_bus_off,
            )
        )
    return encoder, force, imu


def test_sensor_nodes_send_the_world_reading_on_each_sync(wire: Wire) -> None:
    encoder, _, imu = _sensors(wire)
    frames = wire.sync()
    assert DEFAULT_CODECS["ankle_encoder"].decode(frames[0x101])["angle_rad"] == pytest.approx(
        encoder.read().angle_rad, abs=1e-6
    )
    assert DEFAULT_CODECS["load_cell"].decode(frames[0x102])["force_N"] == pytest.approx(812.5)
    along = DEFAULT_CODECS["imu"].decode(frames[0x103])["accel_along_shank_m_s2"]
    assert along == pytest.approx(imu.read().accel_along_shank_m_s2, abs=0.01)
    encoder.sample(-0.5, 1 * MS)
    assert DEFAULT_CODECS["ankle_encoder"].decode(wire.sync()[0x101])["angle_rad"] < 0.0


def test_sensor_faults(wire: Wire) -> None:
    encoder, _, _ = _sensors(wire)
    ankle, load, imu = wire.nodes
    assert isinstance(ankle, EmulatedSensor)
    first = wire.sync()
    ankle.inject(NodeFault.STUCK)
    encoder.sample(0.75, 1 * MS)
    assert wire.sync()[0x101] == first[0x101]
    ankle.inject(NodeFault.NAN)
    nan_frame = wire.sync()[0x101]
    assert nan_frame == b"\xff\xff\xff\x7f"  # the largest raw value: 2147 rad
    ankle.inject(NodeFault.SILENT)
    assert 0x101 not in wire.sync()
    load.inject(NodeFault.EMCY)
    (error,) = wire.take()
    assert error.is_error_frame
    assert set(wire.sync()) == {0x103}
    imu.inject(NodeFault.BUS_OFF)
    assert wire.bus_off_reports == 1
    assert wire.sync() == {}
    ankle.inject(NodeFault.NONE)
    assert DEFAULT_CODECS["ankle_encoder"].decode(wire.sync()[0x101])["angle_rad"] == (
        pytest.approx(encoder.read().angle_rad, abs=1e-6)
    )


def test_a_codec_that_encodes_nan_sends_it(wire: Wire) -> None:
    sensor = EmulatedSensor(
        "load_cell",
        0x102,
        lambda: {"force_N": 1.0},
        lambda r: struct.pack("<f", r["force_N"]),
        wire.nodes_bus.send,
    )
    wire.nodes.append(sensor)
    sensor.inject(NodeFault.NAN)
    assert math.isnan(struct.unpack("<f", wire.sync()[0x102])[0])


def test_a_codec_without_nan_needs_a_nan_frame() -> None:
    codec = DEFAULT_CODECS["load_cell"]
    with pytest.raises(ValueError, match="nan_frame"):
        EmulatedSensor("load_cell", 0x102, lambda: {"force_N": 1.0}, codec.encode, print)
