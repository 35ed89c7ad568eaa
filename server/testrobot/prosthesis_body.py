"""The biarticular prosthesis's part of the test robot's tick, live.

With `[testrobot] prosthesis = "biarticular"` the robot's loop body
(server/testrobot/robot_loop.py) walks a leg that ends in the prosthesis's foot, and the
prosthesis runs its own controllers as on the bypass rig: the bypass rig's unchanged
`ControlStack` (server/stack.py: phase from the shank gyroscope, eq. 23 of Zeiss et al.
2020; reference torque, eq. 24; allocation by kappa, eq. 25-26; both actuators' torque
control) and its `SafetyGate` (server/safety.py) on the currents. `ProsthesisBody` is
that part, in the order the robot's tick calls it: `read` the devices once -> `check`
the frame -> `compute` both currents (gated, ramped, saturated) -> `write` once.

When the prosthesis drives (chosen): only after landing. The stack computes nothing and
both currents stay zero until a stride of the gait has ended with the load cell's peak
at `LANDED_FRACTION` of the landing target; then `ControlStack.start` (bumpless, a fresh
phase estimate) and the currents fade in over `stop_ramp_s`; `stop` fades them out the
same way while the robot lifts the foot. A prosthesis that pushed against air would
only spin its motors and wind its controllers up. The reference's user mass of eq. (24)
is the landing target's weight, force_peak_N / g, as offline
(server/testrobot/prosthesis_run.py): the leg carries that much at its peak, as a
walker's leg carries its body weight; so the prosthesis's table keeps the target at
300 N and up (server/testrobot/robot_params.py).
Dataflow position: inside `RobotLoop.tick`, beside the robot's sliding-mode control.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import cast

import msgspec
import numpy as np

from contract.states import FaultCode
from contract.testrobot import RobotSample
from drivers.backends import TestRobotParams
from drivers.interfaces import (
    DriverNotAnsweringError,
    ProsthesisFoot,
    ProsthesisRobotBackend,
    TestRobotBackend,
)
from server.clock import Tick
from server.control.design_cache import DesignCache
from server.normative import ankle_reference, normative_curves
from server.params import ControlParams
from server.reference import ReferenceTable
from server.safety import SafetyGate, SafetyLimits
from server.stack import ControlStack
from server.testrobot.foot_trajectory import FootedTrajectory, FootGeometry
from server.testrobot.references import SAMPLES, RobotReferences
from server.testrobot.walk import Walk

LANDED_FRACTION = 0.5
"""A stride whose load cell peak reaches this share of the landing target has landed
the foot: from then on the prosthesis drives."""
FOOTED_CLEARANCE_m = 0.01
"""With no bias, the footed leg's lowest point this far above the belt: the cadence
ramps up in the air (a foot on the running belt at standstill would be dragged), and
the landing's first approach steps (6 mm a stride) reach the belt in two strides."""


class FootedReferences(RobotReferences):
    """RobotReferences for a leg that ends in a foot: `FootedTrajectory`'s hip over heel
    and toe, the same thigh, sampled once off the loop and interpolated in the tick."""

    __slots__ = ()

    def __init__(self, speed_m_s: float, params: TestRobotParams, foot: FootGeometry) -> None:
        trajectory = FootedTrajectory(
            speed_m_s, params.thigh_length_m, foot, params.standoff_m, FOOTED_CLEARANCE_m
        )
        self.speed_m_s = speed_m_s
        self.stride_time_s = trajectory.stride_time_s
        time_s = np.arange(SAMPLES + 1, dtype=np.float64) / SAMPLES * self.stride_time_s
        a = trajectory.arrays(time_s)
        columns = (
            a.q1_m, a.q1_rate_m_per_s, a.q1_acceleration_m_per_s2,
            a.q2_rad, a.q2_rate_rad_per_s, a.q2_acceleration_rad_per_s2,
        )  # fmt: skip
        # as RobotReferences: the last sample is the first again, interpolation never wraps
        self._columns = tuple([float(v) for v in column[:SAMPLES]] + [float(column[0])]
                              for column in columns)  # fmt: skip


def footed_references(
    speed_m_s: float, params: TestRobotParams, foot: FootGeometry
) -> FootedReferences:
    """The references of the robot carrying the prosthesis at a gait speed."""
    return FootedReferences(speed_m_s, params, foot)


def foot_geometry(foot: ProsthesisFoot) -> FootGeometry:
    return FootGeometry(foot.ankle_from_knee_m, foot.ankle_height_m, foot.heel_back_m,
                        foot.toe_forward_m)  # fmt: skip


def landed(walk: Walk | None) -> bool:
    """The walk's last stride put `LANDED_FRACTION` of the landing target on the belt."""
    if walk is None or walk.stopping or walk.landing is None:
        return False
    landing = walk.landing
    peaks = landing.stride_peaks_N
    return (
        bool(peaks) and landing.target_N > 0.0 and peaks[-1] >= LANDED_FRACTION * landing.target_N
    )


def control_params(applied: Mapping[str, float], gravity_m_per_s2: float) -> ControlParams:
    """The stack's parameters from the robot's applied ones: m_user = force_peak_N / g."""
    return ControlParams(
        kappa=applied["kappa"],
        ankle_stiffness_Nm_per_rad_kg=applied["ankle_stiffness_Nm_per_rad_kg"],
        user_mass_kg=applied["force_peak_N"] / gravity_m_per_s2,
        gait_speed_m_s=applied["gait_speed_m_s"],
    )


class ProsthesisBody:
    """The prosthesis's stack and gate on the robot, and whether its currents flow."""

    def __init__(
        self,
        robot_backend: TestRobotBackend,
        applied: Mapping[str, float],
        limits: SafetyLimits,
        period_s: float,
        stop_ramp_s: float,
        design_cache: Path | None = None,
    ) -> None:
        """`robot_backend` must carry the prosthesis (a `ProsthesisRobotBackend`)."""
        if not hasattr(robot_backend, "devices"):
            raise TypeError(f"{robot_backend!r} carries no prosthesis: it has no devices")
        self.backend = backend = cast(ProsthesisRobotBackend, robot_backend)
        robot, foot = backend.params, backend.foot
        self.leg = dataclasses.replace(
            robot, load_cell_x_m=foot.ankle_from_knee_m + foot.ankle_height_m - robot.shank_com_m
        )
        """The robot with its leg down to the sole, for the walk's rest pose and the
        drawing (the backend's `params` end at the ankle)."""
        self.references = FootedReferences(applied["gait_speed_m_s"], robot, foot_geometry(foot))
        """The references the walk starts with."""
        self._gravity_m_per_s2 = backend.params.gravity_m_per_s2
        speed = applied["gait_speed_m_s"]
        ankle, bowden = backend.ankle, backend.bowden
        self.stack = ControlStack(
            backend.devices,
            ankle,
            bowden,
            control_params(applied, self._gravity_m_per_s2),
            ReferenceTable(ankle_reference(speed)),
            normative_curves(speed).stride_time_s,
            designs=DesignCache(design_cache),
        )
        self.gate = SafetyGate(
            limits, ankle, ankle.current_limit_A, bowden.current_limit_A, period_s
        )
        self.limits = limits
        self.driving = False
        """The stack computes and the gate passes its currents (landed, not halted)."""
        self.computed = False
        """The stack computed this tick (its touchdown flag is this tick's)."""
        self._ramp_step = period_s / stop_ramp_s
        self._period_s = period_s
        self.stack.sensors.read()

    def devices(self) -> dict[str, object]:
        """What the description's prosthesis part is built from (rig_type.py)."""
        b = self.backend
        return {"ankle": b.ankle, "bowden": b.bowden, "foot": b.foot}

    def set_params(self, applied: Mapping[str, float]) -> None:
        """kappa and k_A as the robot's loop slews them, the mass from the landing target."""
        self.stack.set_params(control_params(applied, self._gravity_m_per_s2))

    def set_reference(self, table: ReferenceTable) -> None:
        self.stack.set_reference(table)

    def read(self, dt_s: float) -> tuple[FaultCode, str] | None:
        """Every device once; a drive that does not answer is a fault."""
        try:
            self.stack.sensors.read(dt_s)
        except DriverNotAnsweringError as error:
            return FaultCode.DRIVER_NOT_ANSWERING, str(error)
        return None

    def check(self, lateness_s: float, now_ns: int, moving: bool) -> tuple[FaultCode, str] | None:
        """The gate's checks of this tick's frame: non-finite readings, the ankle's
        range, the torque and cable-force limits; stale readings while the robot moves,
        the tick's timing while currents flow (as the bypass rig, server/rig_loop.py)."""
        sensors = self.stack.sensors
        age_s, device, missed = sensors.oldest_sample(now_ns)
        code = self.gate.check(
            sensors.frame,
            lateness_s if self.driving else 0.0,
            age_s if moving else 0.0,
            device,
            missed if moving else 0,
        )
        return None if code is None else (code, self.gate.fault_detail)

    def compute(
        self, t_s: float, walking: bool, stopping: bool, landed_now: bool
    ) -> tuple[float, float]:
        """Both currents as the drives get them: zero until landed, then the stack's,
        faded in (and out once stopping), end-stop ramped and saturated by the gate."""
        gate, stack = self.gate, self.stack
        if not self.driving and walking and not stopping and landed_now:
            stack.start()
            gate.output_scale = 0.0
            gate.enabled = True
            self.driving = True
        self.computed = self.driving
        if not self.driving:
            return 0.0, 0.0
        frame = stack.sensors.frame
        prosthesis_A, bowden_A = stack.compute(t_s, frame)
        if stopping:
            gate.output_scale = max(gate.output_scale - self._ramp_step, 0.0)
            if gate.output_scale == 0.0:
                self.halt()
        elif gate.output_scale < 1.0:
            gate.output_scale = min(gate.output_scale + self._ramp_step, 1.0)
        return gate.apply(prosthesis_A, bowden_A, frame)

    def write(self, prosthesis_A: float, bowden_A: float) -> None:
        devices = self.backend.devices
        devices.ankle_drive.command_current(prosthesis_A)
        devices.bowden_drive.command_current(bowden_A)

    def halt(self) -> None:
        """No current from the next write on (a fault, E-STOP, the stop's ramp done)."""
        self.gate.enabled = False
        self.driving = False

    def write_zero(self) -> str:
        """Zero current to both drives, whatever else failed; what went wrong, or ""."""
        self.halt()
        problems = []
        devices = self.backend.devices
        for name, drive in (("ankle", devices.ankle_drive), ("bowden", devices.bowden_drive)):
            try:
                drive.command_current(0.0)
            except Exception as error:  # nothing more to do than say so
                problems.append(f"{name} drive: zero current not taken: {error}")
        return "; ".join(problems)

    def sample(
        self, robot: RobotSample, tick: Tick, prosthesis_A: float, bowden_A: float
    ) -> RobotSample:
        """The robot's sample with this tick's prosthesis fields, the currents written."""
        t = self.stack.sample(tick, self.stack.sensors.frame, prosthesis_A, bowden_A)
        computed = self.computed
        fields = {
            "touchdown": t.touchdown and computed,
            "prosthesis_gait_phase": t.gait_phase if computed else 0.0,
            "kappa": self.stack.params.kappa,
            "ankle_angle_rad": t.ankle_angle_rad,
            "ankle_torque_ref_Nm": t.ankle_torque_ref_Nm if computed else 0.0,
            "ankle_torque_Nm": t.ankle_torque_Nm,
            "prosthesis_torque_des_Nm": t.prosthesis_torque_des_Nm if computed else 0.0,
            "prosthesis_torque_Nm": t.prosthesis_torque_Nm,
            "bowden_force_des_N": t.bowden_force_des_N if computed else 0.0,
            "bowden_force_N": t.bowden_force_N,
            "knee_torque_Nm": t.knee_torque_Nm,
            "shank_angular_velocity_rad_s": t.shank_angular_velocity_rad_s,
            "prosthesis_current_A": prosthesis_A,
            "bowden_current_A": bowden_A,
        }
        return msgspec.structs.replace(robot, **fields)
