"""The simulated rig as a backend: the world of drivers/sim behind the `RigBackend` seam.

The server drives it exactly as it will drive the CAN rig: open, configure, calibrate
and enable (the last three do nothing here), then per tick `sync(t_s)`, which lets the
world run up to the tick's deadline with the currents the drives hold (several periods
after a stall, as a real world would), and reads and writes of `devices`. Its readings
are stamped with the world's own time, so their age is what it would be on hardware.
It is also its own `SimulationControls`: fault drills and wearer changes. It starts
calibrated (its encoders and load cell read true zero as built; its gyroscope has the
bias a real one has), and a calibration runs on it as on hardware: its wearer holds the
reference pose while asked to, and the offsets found are applied to its devices and
kept in memory.
Dataflow position: the world, behind `read sensors` and `write commands`.
"""

from __future__ import annotations

import dataclasses
from types import TracebackType
from typing import Self

from drivers.backends import SimSettings
from drivers.interfaces import (
    AnkleProsthesisParams,
    BackendFault,
    BowdenActuatorParams,
    BusCounts,
    Calibration,
    CalibrationOffsets,
    LegSegments,
    RigDevices,
    SimulationControls,
    SimulationTruth,
    WearerGait,
)
from drivers.sim.faults import FaultyDevices, InjectedFault
from drivers.sim.rig import POSES, SimRigConfig, SimulatedRig
from drivers.sim.wearer_params import WearerParams


class SimulatedBackend:
    """A simulated wearer walking in the bypass rig, seen only through `devices`."""

    kind = "sim"

    def __init__(self, settings: SimSettings, gait: WearerGait) -> None:
        wearer = WearerParams(
            user_mass_kg=settings.user_mass_kg,
            gait_speed_m_s=settings.gait_speed_m_s,
            loading_factor=settings.loading_factor,
        )
        self.config = SimRigConfig(
            wearer=wearer,
            seed=settings.seed,
            mismatch=settings.mismatch,
            period_s=settings.period_s,
        )
        self._gait = gait
        self._rig: SimulatedRig | None = None
        self._faulty: FaultyDevices | None = None
        self._calibration = SimCalibration(self)
        self._counts = BusCounts()

    # the lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        if self._rig is None:
            self._rig = SimulatedRig(self.config, self._gait)
            self._faulty = FaultyDevices(self._rig.devices)

    def configure(self) -> None:
        """Nothing to configure: the simulated drives take currents as built."""

    def calibrate(self) -> None:
        """Nothing to zero: the simulated sensors read true zero."""

    def enable(self) -> None:
        """The simulated drives are always enabled."""

    def sync(self, t_s: float) -> None:
        rig = self.rig
        period = self.config.period_s
        while rig.time_s < t_s - 0.5 * period:
            rig.advance(period)

    def now_ns(self) -> int:
        return self.rig.time_ns

    @property
    def counts(self) -> BusCounts:
        """No bus: always zero."""
        return self._counts

    def check(self) -> BackendFault | None:
        """The simulator's faults all show in its readings (drivers/sim/faults.py)."""
        return None

    def clear_faults(self) -> None:
        """Nothing latched here: the drills are cleared by `inject("none")`."""

    def close(self) -> None:
        if self._rig is not None:
            self._rig.__exit__(None, None, None)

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
    def rig(self) -> SimulatedRig:
        """The world itself, for test harnesses; the server never touches it."""
        if self._rig is None:
            raise RuntimeError("the simulated rig is not open: call open() first")
        return self._rig

    @property
    def devices(self) -> RigDevices:
        if self._faulty is None:
            raise RuntimeError("the simulated rig is not open: call open() first")
        return self._faulty.devices

    @property
    def ankle(self) -> AnkleProsthesisParams:
        return self.config.ankle

    @property
    def bowden(self) -> BowdenActuatorParams:
        return self.config.bowden

    @property
    def segments(self) -> LegSegments:
        wearer = self.config.wearer
        return LegSegments(wearer.thigh_length_m, wearer.shank_length_m)

    @property
    def simulation(self) -> SimulationControls:
        return self

    @property
    def calibration(self) -> SimCalibration:
        return self._calibration

    # SimulationControls -------------------------------------------------------------------

    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(fault.value for fault in InjectedFault)

    def inject(self, fault: str) -> None:
        """One of `faults`; raises ValueError naming the choices for anything else."""
        try:
            chosen = InjectedFault(fault)
        except ValueError:
            raise ValueError(
                f"fault must be one of {', '.join(self.faults)}, not {fault!r}"
            ) from None
        if self._faulty is not None:
            self._faulty.inject(chosen)

    def change_gait(self, gait: WearerGait) -> None:
        self.rig.wearer.change_gait(gait)

    def set_user_mass(self, mass_kg: float) -> None:
        wearer = self.rig.wearer
        wearer.params = dataclasses.replace(wearer.params, user_mass_kg=mass_kg)

    def hold_reference_pose(self, hold: bool) -> None:
        self.rig.hold_reference_pose(hold)

    @property
    def poses(self) -> tuple[str, ...]:
        return POSES

    def take_pose(self, pose: str) -> None:
        self.rig.take_pose(pose)

    def plant_truth(self) -> dict[str, dict[str, float]]:
        true = self.rig.true_params
        return {"ankle": _numbers(true.ankle), "bowden": _numbers(true.bowden)}

    def truth(self) -> SimulationTruth:
        w = self.rig.wearer
        return SimulationTruth(
            time_s=w.time_s,
            stance=w.stance,
            stride_index=w.strides_completed,
            stride_time_s=w.stride_time_s,
            gait_phase=w.phase,
        )


def _numbers(params: AnkleProsthesisParams | BowdenActuatorParams) -> dict[str, float]:
    """Every field of a device's parameters, as a float (counts per rev are whole)."""
    return {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)}


class SimCalibration:
    """The simulated rig's `RigCalibration`: always calibrated, offsets in memory."""

    def __init__(self, backend: SimulatedBackend) -> None:
        self._backend = backend
        self._calibration = Calibration(CalibrationOffsets(), "as built")

    @property
    def calibrated(self) -> bool:
        return True

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def summary(self) -> str:
        taken = self._calibration.taken_at
        return "as built (simulated)" if taken == "as built" else f"taken {taken} (in memory)"

    def apply(self, calibration: Calibration) -> str:
        rig, o = self._backend.rig, calibration.offsets
        rig.force_sensor.tare_N = o.load_cell_N
        rig.imu.bias_offset_rad_s = o.gyro_bias_rad_s
        rig.ankle_drive.offset_rad = o.prosthesis_motor_rad
        rig.ankle_encoder.offset_rad = o.ankle_encoder_rad
        rig.knee_encoder.offset_rad = o.knee_encoder_rad
        self._calibration = calibration
        return ""
