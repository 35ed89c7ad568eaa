"""The CAN rig as a backend: the `[can]` of a RIG.toml behind the `RigBackend` seam.

    open       one python-can bus per channel (any interface), the DBC's codecs
    configure  every drive from reset communication to NMT start (drivers/can/bringup.py)
    calibrate  the calibration file beside the RIG.toml, if there is one and it is this
               rig's (drivers/can/calibration.py); otherwise uncalibrated
    enable     every drive to operation enabled; canopen's threads end; then SYNCs
               until each device has sent its first frame (a missing sensor node fails
               here, naming itself)
    per tick   `sync(t_s)`: SYNC, heartbeat, drain (drivers/can/cycle.py); the
               devices' reads and writes (drivers/can/devices.py)
    close      zero torque and "shutdown" to each drive, applied by one last SYNC,
               then no more SYNC or heartbeat, and the buses shut down

Every step before the first tick fails with a `BringUpError` naming the node (or the
channel) and the step, and leaves the buses closed. Readings are stamped with
CLOCK_MONOTONIC at drain (`now_ns`). Faults the bus reports (EMCY, the statusword's
fault bit, error frames, bus-off, refused sends, bad frames) latch until `clear_faults`.
Dataflow position: the rig's hardware, behind `read sensors` and `write commands`.
"""

from __future__ import annotations

import contextlib
import enum
import time
from types import TracebackType
from typing import Self

import can

from drivers.calibration_file import CalibrationFile
from drivers.can.bringup import BringUpError, DriveBringUp
from drivers.can.bus_load import check_cycle
from drivers.can.calibration import CanCalibration
from drivers.can.channel import CanChannel, FaultLatch
from drivers.can.config import CanConfig
from drivers.can.cycle import CanCycle, Route, route_key
from drivers.can.devices import CanAngleSensor, CanDrive, CanForceSensor, CanImu, CanSensor
from drivers.can.pdo import TPDO1, TPDO2, DrivePdoCodec
from drivers.can.sensor_codecs import SensorCodec, load_sensor_codecs
from drivers.interfaces import (
    AnkleProsthesisParams,
    BackendFault,
    BowdenActuatorParams,
    BusCounts,
    LegSegments,
    RigDevices,
)

FIRST_FRAMES_TIMEOUT_S = 0.5
FIRST_FRAMES_DRAIN_NS = 5_000_000
"""Each bring-up SYNC waits this long for its frames before the next is sent."""


class _Stage(enum.IntEnum):
    CREATED = 0
    OPEN = 1
    CONFIGURED = 2
    """Every drive operational: PDOs reach them, so `close` sends its zero torque."""
    ENABLED = 3
    CLOSED = 4


class CanBackend:
    """The rig's CiA 402 drives and sensor nodes on python-can buses."""

    kind = "can"

    def __init__(self, config: CanConfig, calibration: CalibrationFile | None = None) -> None:
        """`calibration`: where the rig keeps its calibration (None: in memory only)."""
        self.config = config
        self._calibration = CanCalibration(calibration)
        self._ankle = AnkleProsthesisParams()
        self._bowden = BowdenActuatorParams()
        self._latch = FaultLatch()
        self._stage = _Stage.CREATED
        self._channels: dict[str, CanChannel] = {}
        self._drives: dict[str, CanDrive] = {}
        self._devices: RigDevices | None = None
        self._cycle: CanCycle | None = None
        self._bringup: DriveBringUp | None = None
        self._first_sync = True
        self._counts = BusCounts()

    # the lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        self._require(_Stage.CREATED, "open")
        codecs = load_sensor_codecs(self.config)
        check_cycle(self.config, codecs)  # before any bus is opened
        master = self.config.master
        for name, channel in self.config.channels.items():
            try:
                bus = can.Bus(
                    interface=channel.interface, channel=channel.channel, bitrate=channel.bitrate
                )
            except Exception as error:  # python-can raises what each interface raises
                self.close()
                raise BringUpError(
                    f"can.channels.{name}",
                    "open",
                    f"{channel.interface} channel {channel.channel!r}: {error}",
                ) from error
            self._channels[name] = CanChannel(
                channel, bus, self._latch, master.max_bad_frames, self._counts
            )
        self._build(codecs)
        self._stage = _Stage.OPEN

    def configure(self) -> None:
        self._require(_Stage.OPEN, "configure")
        drive_channels = {d.channel for d in self.config.drives.values()}
        try:
            self._bringup = DriveBringUp(
                [self._channels[name] for name in drive_channels],
                self.config.drives.values(),
                self.config.master,
            )
            self._bringup.configure()
        except BaseException:
            self.close()
            raise
        self._stage = _Stage.CONFIGURED

    def calibrate(self) -> None:
        """The calibration kept in the file, if any: the load-cell tare, gyroscope bias
        and encoder zeros of an earlier `calibrate` command."""
        self._require(_Stage.CONFIGURED, "calibrate")
        self._calibration.load()

    def enable(self) -> None:
        self._require(_Stage.CONFIGURED, "enable")
        try:
            assert self._bringup is not None
            self._bringup.enable()
            for drive in self._drives.values():
                drive.enabled = True
            self._bringup.stop()
            self._bringup = None
            self._first_frames()
        except BaseException:
            self.close()
            raise
        self._stage = _Stage.ENABLED

    def sync(self, t_s: float) -> None:
        cycle = self._cycle
        if cycle is None or self._stage is not _Stage.ENABLED:
            raise RuntimeError(f"the CAN rig is {self._stage.name.lower()}: enable it first")
        if self._first_sync:
            # bring-up's readings are as old as the loop's way from `enable` to its first
            # tick (the loop process's start; RigLoop builds the controllers before it
            # enables): this tick, idle, waits for its frames as bring-up did
            self._first_sync = False
            cycle.sync(t_s, FIRST_FRAMES_DRAIN_NS)
            return
        cycle.sync(t_s)
        if missing := cycle.missing:
            counts = self._counts
            counts.short_cycles += 1
            counts.late_frames += missing

    def now_ns(self) -> int:
        return time.monotonic_ns()

    @property
    def counts(self) -> BusCounts:
        return self._counts

    def check(self) -> BackendFault | None:
        return self._latch.fault

    def clear_faults(self) -> None:
        """Forget latched faults and bad-frame counts; a drive that left operation
        enabled is walked back there at zero torque (devices.py, `CanDrive.recover`)."""
        self._latch.clear()
        for channel in self._channels.values():
            channel.bad_frames = 0
        for drive in self._drives.values():
            drive.recover()

    def close(self) -> None:
        """Best effort, never raising: zero torque and shutdown to each drive, applied
        by one last SYNC; the drives also disable on the loss of the heartbeat."""
        if self._stage is _Stage.CLOSED:
            return
        if self._bringup is not None:
            self._bringup.stop()
            self._bringup = None
        if self._stage >= _Stage.CONFIGURED and self._cycle is not None:
            for drive in self._drives.values():
                drive.enabled = False
                drive.command_current(0.0)
            channels = {drive.config.channel for drive in self._drives.values()}
            self._cycle.send_sync(self._channels[name] for name in channels)
        for channel in self._channels.values():
            with contextlib.suppress(Exception):  # a bus that cannot shut down: nothing more
                channel.shutdown()
        self._stage = _Stage.CLOSED

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # what the server sees -----------------------------------------------------------------

    @property
    def devices(self) -> RigDevices:
        if self._devices is None:
            raise RuntimeError("the CAN rig is not open: call open() first")
        return self._devices

    @property
    def ankle(self) -> AnkleProsthesisParams:
        return self._ankle

    @property
    def bowden(self) -> BowdenActuatorParams:
        return self._bowden

    @property
    def segments(self) -> LegSegments:
        wearer = self.config.wearer
        return LegSegments(wearer.thigh_length_m, wearer.shank_length_m)

    @property
    def simulation(self) -> None:
        return None

    @property
    def calibration(self) -> CanCalibration:
        return self._calibration

    @property
    def cycle(self) -> CanCycle:
        """The cyclic part, for test harnesses and benchmarks."""
        if self._cycle is None:
            raise RuntimeError("the CAN rig is not open: call open() first")
        return self._cycle

    # internals ----------------------------------------------------------------------------

    def _require(self, stage: _Stage, step: str) -> None:
        if self._stage is not stage:
            raise RuntimeError(f"cannot {step} the CAN rig: it is {self._stage.name.lower()}")

    def _build(self, codecs: dict[str, SensorCodec]) -> None:
        """The devices, and the routing table of each channel: ID -> device."""
        config = self.config
        routes: dict[str, dict[int, Route]] = {name: {} for name in self._channels}
        slots: list[str] = []

        def add(channel: str, can_id: int, route: Route, extended: bool = False) -> None:
            routes[channel][route_key(can_id, extended)] = route

        def slot(name: str) -> int:
            slots.append(name)
            return len(slots) - 1

        limits = {"ankle_drive": self._ankle.current_limit_A}
        limits["bowden_drive"] = self._bowden.current_limit_A
        for name, drive_config in config.drives.items():
            channel = self._channels[drive_config.channel]
            codec = DrivePdoCodec(drive_config, limits[name])
            drive = self._drives[name] = CanDrive(drive_config, codec, channel, self._latch)
            c, d = drive_config.channel, drive_config
            add(c, d.tpdo1_cob_id, Route(drive.on_tpdo1, TPDO1.size, slot(f"{name} TPDO1"),
                                         f"TPDO1 of {name}"))  # fmt: skip
            add(c, d.tpdo2_cob_id, Route(drive.on_tpdo2, TPDO2.size, slot(f"{name} TPDO2"),
                                         f"TPDO2 of {name}"))  # fmt: skip
            add(c, d.emcy_cob_id, Route(drive.on_emcy, None, -1, f"EMCY of {name}"))
            add(c, d.heartbeat_cob_id, Route(drive.on_heartbeat, 1, -1, f"heartbeat of {name}"))
        ankle_encoder = CanAngleSensor(codecs["ankle_encoder"])
        knee_encoder = CanAngleSensor(codecs["knee_encoder"])
        load_cell = CanForceSensor(codecs["load_cell"])
        imu = CanImu(codecs["imu"])
        sensors: dict[str, CanSensor] = {
            "ankle_encoder": ankle_encoder,
            "knee_encoder": knee_encoder,
            "load_cell": load_cell,
            "imu": imu,
        }
        for role, sensor in sensors.items():
            sensor_codec = codecs[role]
            what = f"{sensor_codec.message} of {role}"
            route = Route(sensor.on_frame, sensor_codec.length, slot(role), what)
            add(config.sensor_channel, sensor_codec.frame_id, route, sensor_codec.is_extended_id)
        drive_channels = {d.channel for d in config.drives.values()}
        self._cycle = CanCycle(
            [(self._channels[name], routes[name]) for name in self._channels],
            [self._channels[name] for name in self._channels if name in drive_channels],
            slots,
            config.master.node_id,
            config.master.heartbeat_period_ms,
            config.master.drain_budget_us,
        )
        self._calibration.bind(
            self._drives["ankle_drive"], ankle_encoder, knee_encoder, load_cell, imu
        )
        self._devices = RigDevices(
            ankle_drive=self._drives["ankle_drive"],
            ankle_encoder=ankle_encoder,
            bowden_drive=self._drives["bowden_drive"],
            bowden_force_sensor=load_cell,
            knee_encoder=knee_encoder,
            shank_imu=imu,
        )

    def _first_frames(self) -> None:
        """SYNCs, without heartbeat, until every device has answered once."""
        cycle = self.cycle
        deadline_s = time.monotonic() + FIRST_FRAMES_TIMEOUT_S
        while cycle.never_seen() and time.monotonic() < deadline_s:
            cycle.sync_without_heartbeat(FIRST_FRAMES_DRAIN_NS)
        missing = cycle.never_seen()
        if missing:
            node = missing[0].split(" ")[0]
            raise BringUpError(
                node,
                "first frames",
                f"no {', '.join(missing)} within {FIRST_FRAMES_TIMEOUT_S} s of SYNCs",
            )
        fault = self._latch.fault
        if fault is not None:
            raise BringUpError(fault.detail.split(":")[0], "first frames", fault.detail)
