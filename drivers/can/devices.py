"""The CAN rig's devices as the control stack sees them: drives and sensors in SI units.

Each device holds the newest decoded reading of its node, stamped with CLOCK_MONOTONIC
when its frame was drained (`msg.timestamp` is wall-clock time on some interfaces); the
cyclic part (drivers/can/cycle.py) feeds it frames, `read` never waits. A node that
has not been heard from keeps its old reading and its old time, so the server's
per-device stale check sees it; nothing here makes up a fresh value. A drive's
`command_current` puts its RPDO1 on the wire at once: controlword "enable operation"
while the backend wants it enabled, the target torque per mille of the rated current,
saturated at the drive's limit, and zero whenever a fault is latched. A calibration's
offsets are applied here, as frames are decoded (`offset_rad`, `tare_N`,
`bias_offset_rad_s`, set by the backend): the readings the server sees are calibrated.

A stuck node (one that sends its last frame again and again) is fresh by its frames'
times. The load cell and the IMU are noisy against their resolution (a few N at
0.01 N; the gyroscope 0.02 rad/s at 1e-3 rad/s and the accelerometers 0.05 m/s^2 at
5e-3 m/s^2, drivers/params): two equal frames in a row come about once in 500 (load
cell) and once in 10^5 (IMU) frames, five in a row practically never. So a frame equal
bit for bit to the one before is no new sample: the reading keeps its time, and a node
stuck for `stale_after_s` goes stale like a silent one. The joint encoders and the
drives cannot be judged so: a leg standing still gives the same counts frame after
frame, and their frames carry no counter.
Dataflow position: `read sensors` and `write commands`, on the CAN rig.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self

import can

from drivers.can.channel import DRIVE_FAULT, CanChannel, FaultLatch
from drivers.can.cia402 import (
    Controlword,
    NmtState,
    controlword_towards_enabled,
    decode_emcy,
    drive_state,
    is_fault,
    is_operation_enabled,
)
from drivers.can.config import DriveConfig
from drivers.can.pdo import DrivePdoCodec
from drivers.can.sensor_codecs import SensorCodec
from drivers.interfaces import AngleReading, ForceReading, ImuSample, MotorDriveState

RECOVERY_FRAMES = 100
"""TPDO1s (one per cycle) a drive may take from a fault reset to operation enabled."""

Data = bytes | bytearray
_NMT_NAMES = {state.value: state.name.lower().replace("_", "-") for state in NmtState}


class CanDrive:
    """A CiA 402 drive in CST mode: TPDO1 and TPDO2 in, RPDO1 out."""

    __slots__ = (
        "_channel",
        "_codec",
        "_controlword",
        "_current_A",
        "_latch",
        "_msg",
        "_recovering",
        "_state",
        "_tpdo1_ns",
        "_tpdo2_ns",
        "_velocity_rad_s",
        "_what",
        "config",
        "enabled",
        "name",
        "offset_rad",
        "statusword",
    )

    def __init__(
        self, config: DriveConfig, codec: DrivePdoCodec, channel: CanChannel, latch: FaultLatch
    ) -> None:
        self.config = config
        self.name = config.name
        self._codec = codec
        self._channel = channel
        self._latch = latch
        self._msg = can.Message(
            arbitration_id=config.rpdo1_cob_id, data=bytearray(4), is_extended_id=False
        )
        self._what = f"RPDO1 of {config.name}"
        self.enabled = False
        """The backend wants it in operation enabled (from `enable` to `close`)."""
        self.statusword = 0
        """The newest statusword (TPDO1)."""
        self.offset_rad = 0.0
        """Subtracted from the encoder's position: its zero at zero spring torque."""
        self._controlword = Controlword.SHUTDOWN
        self._recovering = 0
        """TPDO1s left for a fault reset to reach operation enabled; 0: not resetting."""
        self._velocity_rad_s = 0.0
        self._current_A = 0.0
        self._tpdo1_ns = 0
        self._tpdo2_ns = 0
        self._state = MotorDriveState(0.0, 0.0, 0.0, 0)

    # MotorDrive -------------------------------------------------------------------------

    @property
    def current_limit_A(self) -> float:
        return self._codec.current_limit_A

    def read(self) -> MotorDriveState:
        """Position from the newest TPDO1, velocity and current from the newest TPDO2;
        its time is the older of the two, so a half-silent drive goes stale too."""
        return self._state

    def command_current(self, current_A: float) -> None:
        controlword = Controlword.ENABLE_OPERATION
        if not self.enabled:
            controlword, current_A = Controlword.SHUTDOWN, 0.0
        elif self._recovering:
            # walk the 402 state machine one step per cycle; no torque until enabled
            step = controlword_towards_enabled(drive_state(self.statusword))
            controlword = self._controlword if step is None else step
            current_A = 0.0
        if self._latch.fault is not None:
            current_A = 0.0
        self._controlword = controlword
        self._codec.encode_rpdo1_into(self._msg.data, controlword, current_A)
        self._channel.send(self._msg, self._what)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.command_current(0.0)

    # what the cyclic part feeds in ------------------------------------------------------

    def on_tpdo1(self, data: Data, now_ns: int) -> None:
        statusword, position_rad = self._codec.decode_tpdo1(data)
        position_rad -= self.offset_rad
        self.statusword = statusword
        self._tpdo1_ns = now_ns
        s = self._state
        self._state = MotorDriveState(
            position_rad, s.velocity_rad_s, s.current_A, min(now_ns, self._tpdo2_ns)
        )
        if self.enabled:
            self._check_statusword(statusword)

    def on_tpdo2(self, data: Data, now_ns: int) -> None:
        velocity_rad_s, current_A = self._codec.decode_tpdo2(data)
        self._tpdo2_ns = now_ns
        self._state = MotorDriveState(
            self._state.position_rad, velocity_rad_s, current_A, min(now_ns, self._tpdo1_ns)
        )

    def on_emcy(self, data: Data, now_ns: int) -> None:
        if len(data) < 3:
            self._channel.bad_frame(f"EMCY of {self.name} with {len(data)} data bytes")
            return
        emcy = decode_emcy(data)
        if not emcy.is_reset:  # the EMCY of error reset says the drive's errors cleared
            self._latch.latch(DRIVE_FAULT, f"{self.name}: {emcy}")

    def on_heartbeat(self, data: Data, now_ns: int) -> None:
        state = data[0] & 0x7F
        if self.enabled and state != NmtState.OPERATIONAL:
            what = _NMT_NAMES.get(state, f"0x{state:02X}")
            self._latch.latch(DRIVE_FAULT, f"{self.name}: its heartbeat says NMT state {what}")

    def recover(self) -> None:
        """After the operator's reset: a drive not in operation enabled is walked back
        there by its RPDO1 (a fault reset first), at zero torque."""
        if self.enabled and not is_operation_enabled(self.statusword):
            self._recovering = RECOVERY_FRAMES

    def _check_statusword(self, statusword: int) -> None:
        if self._recovering:
            if is_operation_enabled(statusword):
                self._recovering = 0
            else:
                self._recovering -= 1
                if not self._recovering:
                    self._latch.latch(
                        DRIVE_FAULT,
                        f"{self.name}: still {drive_state(statusword).value} after a fault "
                        f"reset (statusword 0x{statusword:04X})",
                    )
            return
        if is_operation_enabled(statusword):
            return
        if is_fault(statusword):
            detail = f"{self.name}: statusword 0x{statusword:04X}: fault"
        else:
            state = drive_state(statusword).value
            detail = f"{self.name}: left operation enabled: statusword 0x{statusword:04X} ({state})"
        self._latch.latch(DRIVE_FAULT, detail)


class CanAngleSensor:
    """An absolute joint encoder on the sensor bus."""

    __slots__ = ("_codec", "_reading", "offset_rad")

    def __init__(self, codec: SensorCodec) -> None:
        self._codec = codec
        self._reading = AngleReading(0.0, 0)
        self.offset_rad = 0.0
        """The raw angle of the reference pose."""

    def read(self) -> AngleReading:
        return self._reading

    def on_frame(self, data: Data, now_ns: int) -> None:
        self._reading = AngleReading(self._codec.decode(data)[0] - self.offset_rad, now_ns)


class CanForceSensor:
    """The load cell's node on the sensor bus."""

    __slots__ = ("_codec", "_last", "_reading", "tare_N")

    def __init__(self, codec: SensorCodec) -> None:
        self._codec = codec
        self._last = b""
        self._reading = ForceReading(0.0, 0)
        self.tare_N = 0.0
        """The raw force with the cable slack."""

    def read(self) -> ForceReading:
        return self._reading

    def on_frame(self, data: Data, now_ns: int) -> None:
        if data == self._last:
            return  # a repeat is no new sample (the module's docstring)
        self._last = bytes(data)
        self._reading = ForceReading(self._codec.decode(data)[0] - self.tare_N, now_ns)


class CanImu:
    """The shank IMU's node; its codec gives the fields in ImuSample's order."""

    __slots__ = ("_codec", "_last", "_reading", "bias_offset_rad_s")

    def __init__(self, codec: SensorCodec) -> None:
        self._codec = codec
        self._last = b""
        self._reading = ImuSample(0.0, 0.0, 0.0, 0)
        self.bias_offset_rad_s = 0.0
        """The gyroscope's raw reading with the shank still."""

    def read(self) -> ImuSample:
        return self._reading

    def on_frame(self, data: Data, now_ns: int) -> None:
        if data == self._last:
            return  # a repeat is no new sample (the module's docstring)
        self._last = bytes(data)
        gyro, forward, along = self._codec.decode(data)
        self._reading = ImuSample(gyro - self.bias_offset_rad_s, forward, along, now_ns)


CanSensor = CanAngleSensor | CanForceSensor | CanImu
