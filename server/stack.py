"""The control stack of one rig, wired once: this file reads as the tick's dataflow.

read sensors -> gait phase (eq. 23) -> reference torque (eq. 24) -> swing or stance ->
allocation (eq. 25-26) -> two torque controllers (sec. 4), or in swing the swing guide ->
motor currents -> one telemetry sample. `compute` writes nothing: the server's tick
(server/rig_loop.py) checks and limits before anything reaches a drive.
The stack knows the rig only through `drivers.interfaces.RigDevices`: it runs unchanged
against the simulated rig and the CAN rig. Dataflow position: the loop body.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from contract.messages import TelemetrySample
from drivers.interfaces import AnkleProsthesisParams, BowdenActuatorParams, RigDevices
from server.allocation import (
    ankle_torque_Nm,
    bowden_force_des_N,
    cable_share,
    knee_torque_Nm,
    prosthesis_torque_des_Nm,
)
from server.clock import Tick
from server.control.cable_spring import CableSpringLinearisation
from server.control.design import DesignTargets, SeaDesign, design_sea_controller
from server.control.design_cache import DesignCache
from server.control.pid import PidGains, PidTorqueController
from server.control.sea_controller import SeaTorqueController
from server.control.sea_model import SeaModel
from server.control.swing import SwingGuide, SwingGuideGains
from server.params import ControlParams
from server.phase import GaitPhaseEstimator, PhaseEstimatorConfig
from server.reference import UNLOADED_FRACTION, ReferenceGenerator, ReferenceTable
from server.sensing import SensorFrame, SensorReader


class ControllerKind(StrEnum):
    FF_PISF = "ff-pisf"
    """Model-based feedforward plus PI state feedback (the paper's, sec. 4)."""
    PID = "pid"
    """Baseline PID with static feedforward."""


@dataclass(frozen=True, slots=True)
class ControllerOptions:
    """Which extensions of the paper's controller run (docs/control.md); all off = the paper."""

    reference_preview: bool = True
    """Command eq. (24) ahead by the feedforward loop's delay."""
    load_motion_compensation: bool = True
    """Let the motors follow the measured load motion (ankle angle, cable path)."""
    bowden_path_feedforward: bool = True
    """Feed the cable's load position x_L, measured by the knee orthosis and ankle
    encoders, to the Bowden feedforward. The paper's rig could not measure the knee."""
    cable_spring_linearisation: bool = True
    """Let the Bowden controller work on the cable's deflection, so its linear design
    holds at every force (server/control/cable_spring.py)."""
    cable_handover: bool = True
    """Hand the cable's share to the prosthesis while the push-off moment falls, so the
    cable is unloaded at toe-off (server/allocation.py, `cable_share`)."""
    swing_guide: bool = True
    """In swing, guide the prosthesis to the normative angle by motor position and keep
    the cable slack (server/control/swing.py), instead of tracking eq. (24) as a torque."""

    @classmethod
    def paper(cls) -> ControllerOptions:
        """Exactly sec. 4 and 5.1 of Zeiss et al. 2020."""
        return cls(
            reference_preview=False,
            load_motion_compensation=False,
            bowden_path_feedforward=False,
            cable_spring_linearisation=False,
            cable_handover=False,
            swing_guide=False,
        )


class TorqueController(Protocol):
    def reset(
        self, measured_output: float, measured_velocity: float, load_position: float
    ) -> None: ...

    def step(
        self,
        desired_output: float,
        measured_output: float,
        measured_velocity: float,
        load_position: float,
        load_velocity: float,
        load_acceleration: float,
        bias_current_A: float = 0.0,
    ) -> float: ...


def build_controllers(
    kind: ControllerKind,
    options: ControllerOptions,
    ankle: AnkleProsthesisParams,
    bowden: BowdenActuatorParams,
    targets: DesignTargets,
    designs: DesignCache | None = None,
) -> tuple[TorqueController, TorqueController, float]:
    """(ankle controller, Bowden controller, reference preview in s) for a kind.

    With `designs`, the LQR designs come from that cache on disk when they are there
    (keyed by the device parameters, the targets, the kind and the options too);
    without, they are designed in this process.
    """
    ankle_model, bowden_model = SeaModel.ankle(ankle), SeaModel.bowden(bowden)
    if kind is ControllerKind.PID:
        return (
            PidTorqueController(PidGains.for_model(ankle_model, targets.period_s)),
            PidTorqueController(PidGains.for_model(bowden_model, targets.period_s)),
            0.0,
        )

    def design(model: SeaModel, device: AnkleProsthesisParams | BowdenActuatorParams) -> SeaDesign:
        if designs is None:
            return design_sea_controller(model, targets)
        return designs.design(model, targets, depends_on=(device, kind, options))

    ankle_design = design(ankle_model, ankle)
    bowden_design = design(bowden_model, bowden)
    compensation = options.load_motion_compensation
    path = options.bowden_path_feedforward
    return (
        SeaTorqueController(
            ankle_design, uses_load_angle=True, compensates_load_motion=compensation
        ),
        SeaTorqueController(
            bowden_design, uses_load_angle=path, compensates_load_motion=compensation and path
        ),
        ankle_design.feedforward_group_delay_s if options.reference_preview else 0.0,
    )


class ControlStack:
    """Everything between the rig's sensors and its motor currents."""

    def __init__(
        self,
        devices: RigDevices,
        ankle: AnkleProsthesisParams,
        bowden: BowdenActuatorParams,
        params: ControlParams,
        reference: ReferenceTable,
        nominal_stride_time_s: float,
        controller: ControllerKind = ControllerKind.FF_PISF,
        options: ControllerOptions | None = None,
        targets: DesignTargets | None = None,
        phase_config: PhaseEstimatorConfig | None = None,
        designs: DesignCache | None = None,
    ) -> None:
        self.targets = targets or DesignTargets()
        self.devices = devices
        self.params = params
        self.options = options or ControllerOptions()
        self.sensors = SensorReader(devices, ankle, bowden, self.targets.period_s)
        self.phase = GaitPhaseEstimator(
            phase_config or PhaseEstimatorConfig(), nominal_stride_time_s
        )
        self.ankle_controller, self.bowden_controller, preview_s = build_controllers(
            controller, self.options, ankle, bowden, self.targets, designs
        )
        self.reference = ReferenceGenerator(
            reference, params.user_mass_kg, params.ankle_stiffness_Nm_per_rad_kg, preview_s
        )
        self.cable_spring = (
            CableSpringLinearisation(bowden, SeaModel.bowden(bowden))
            if self.options.cable_spring_linearisation and controller is ControllerKind.FF_PISF
            else None
        )
        ankle_model = SeaModel.ankle(ankle)
        self.swing_guide = SwingGuide(
            ankle_model, SwingGuideGains.for_model(ankle_model), self.targets.period_s
        )
        self.swing_start_phase = 2.0
        self.handover_phases = (2.0, 3.0)
        self.swing_entry_torque_Nm = 0.0
        self.set_reference(reference)
        self.previous_reference_torque_Nm = 0.0
        self._reported = (0.0, 0.0, 0.0, 0.0, params.kappa)
        """What `sample` reports of the last `compute`: phase, M_ref, M_P,des, F_B,des, kappa."""
        self.ankle_lever_arm_m = bowden.ankle_lever_arm_m
        self.knee_lever_arm_m = bowden.knee_lever_arm_m

    def set_reference(self, reference: ReferenceTable) -> None:
        """Walk by other normative curves (a new speed, a lab's CSV) from the next tick."""
        self.reference.table = reference
        if self.options.swing_guide:
            self.swing_start_phase = reference.swing_start_phase
        if self.options.cable_handover:
            self.handover_phases = (reference.handover_start_phase, reference.handover_end_phase)
        self._update_swing_entry()

    def set_params(self, params: ControlParams) -> None:
        """New operator parameters from the next tick (the server slews kappa and k_A)."""
        self.params = params
        self.reference.set_user(params.user_mass_kg, params.ankle_stiffness_Nm_per_rad_kg)
        self._update_swing_entry()

    def _update_swing_entry(self) -> None:
        peak = max(self.reference.table.moment_Nm_per_kg)
        self.swing_entry_torque_Nm = UNLOADED_FRACTION * self.params.user_mass_kg * peak

    def start(self) -> None:
        """Bumpless start from the rig's present state."""
        self.sensors.restart_estimates()
        f = self.sensors.frame
        self.phase.reset()
        self.swing_guide.leave()
        self.ankle_controller.reset(
            f.prosthesis_torque_Nm, f.prosthesis_velocity_rad_s, -f.ankle_angle_rad
        )
        self.bowden_controller.reset(f.bowden_force_N, f.bowden_velocity_m_s, f.cable_path_m)

    def _update_swing(self, phase: float, m_ref: float, f: SensorFrame) -> bool:
        """Swing from the reference's toe-off, once M_ref is down (or has bottomed out),
        to touchdown or the phase held at 1; hands over bumplessly both ways."""
        guide = self.swing_guide
        previous_m_ref = self.previous_reference_torque_Nm
        self.previous_reference_torque_Nm = m_ref
        swing = self.swing_start_phase <= phase < 1.0 and (
            guide.active or m_ref <= self.swing_entry_torque_Nm or m_ref > previous_m_ref
        )
        if swing and not guide.active:
            guide.enter(
                self.reference.normative_angle_rad, f.ankle_angle_rad, f.prosthesis_torque_Nm
            )
        elif guide.active and not swing:
            guide.leave()
            self.ankle_controller.reset(
                f.prosthesis_torque_Nm, f.prosthesis_velocity_rad_s, -f.ankle_angle_rad
            )
        return swing

    def _cable_share(self, phase: float) -> float:
        start, end = self.handover_phases
        return cable_share(phase, start, end)

    def _step_bowden(self, force_command_N: float, f: SensorFrame) -> float:
        """The Bowden controller, on the cable's deflection when the spring is linearised."""
        force = f.bowden_force_N
        spring = self.cable_spring
        bias_A = 0.0
        if spring is not None:
            force_command_N = spring.linear_force_N(force_command_N)
            linear_force = spring.linear_force_N(force)
            bias_A = spring.bias_current_A(force, linear_force)
            force = linear_force
        return self.bowden_controller.step(
            force_command_N,
            force,
            f.bowden_velocity_m_s,
            f.cable_path_m,
            f.cable_path_velocity_m_s,
            f.cable_path_acceleration_m_s2,
            bias_A,
        )

    def step(self, tick: Tick) -> TelemetrySample:
        """Offline, one whole tick with no safety gate: read, compute, write, sample.

        The server's tick (server/rig_loop.py) runs the same parts with its checks and
        its limits between compute and write."""
        f = self.sensors.read()
        i_ankle, i_bowden = self.compute(tick.t_s, f)
        self.devices.ankle_drive.command_current(i_ankle)
        self.devices.bowden_drive.command_current(i_bowden)
        return self.sample(tick, f, i_ankle, i_bowden)

    def compute(self, t_s: float, f: SensorFrame) -> tuple[float, float]:
        """(prosthesis, Bowden) motor current for this tick's readings, before any limit.

        Writes nothing: what reaches a drive is the server's to decide. Keeps what
        `sample` reports of this tick."""
        alpha = f.ankle_angle_rad
        # gait phase, eq. (23)
        phase = self.phase.step(t_s, f.shank_angular_velocity_rad_s)
        stride_time = self.phase.stride_time_s
        # reference torque, eq. (24): of now (reported), and previewed (commanded)
        kappa = self.params.kappa
        r_ankle = self.ankle_lever_arm_m
        m_ref = self.reference.reference_torque_Nm(phase, alpha)
        m_cmd = self.reference.command_torque_Nm(phase, stride_time, alpha, f.ankle_velocity_rad_s)
        # swing (an extension, docs/control.md): the guide holds alpha_H, the cable is slack
        swing = self._update_swing(phase, m_ref, f)
        # allocation, eq. (25)-(26), with the cable's share handed to the prosthesis at
        # push-off; in swing the prosthesis carries all of M_ref
        allocated_kappa = 0.0 if swing else kappa * self._cable_share(phase)
        command_kappa = 0.0 if swing else kappa * self._cable_share(self.reference.command_phase)
        prosthesis_des = prosthesis_torque_des_Nm(m_ref, allocated_kappa)
        bowden_des = bowden_force_des_N(m_ref, allocated_kappa, r_ankle)
        # torque controllers, sec. 4 (or the swing guide); the ankle's load angle phi_L
        # is -alpha, the cable's load position is x_L
        if swing:
            i_ankle = self.swing_guide.step(
                self.reference.normative_angle_rad,
                alpha,
                f.prosthesis_torque_Nm,
                f.prosthesis_velocity_rad_s,
            )
        else:
            i_ankle = self.ankle_controller.step(
                prosthesis_torque_des_Nm(m_cmd, command_kappa),
                f.prosthesis_torque_Nm,
                f.prosthesis_velocity_rad_s,
                -alpha,
                -f.ankle_velocity_rad_s,
                -f.ankle_acceleration_rad_s2,
            )
        i_bowden = self._step_bowden(bowden_force_des_N(m_cmd, command_kappa, r_ankle), f)
        self._reported = (phase, m_ref, prosthesis_des, bowden_des, kappa)
        return i_ankle, i_bowden

    def report_experiment(self, prosthesis_torque_des_Nm: float, bowden_force_des_N: float) -> None:
        """In an experiment the stack computes nothing; `sample` reports these instead."""
        self._reported = (0.0, 0.0, prosthesis_torque_des_Nm, bowden_force_des_N, self.params.kappa)

    def sample(
        self, tick: Tick, f: SensorFrame, prosthesis_current_A: float, bowden_current_A: float
    ) -> TelemetrySample:
        """This tick's telemetry, with the currents the drives were given; the joint
        torques of eq. (27)-(28)."""
        phase, m_ref, prosthesis_des, bowden_des, kappa = self._reported
        r_ankle = self.ankle_lever_arm_m
        return TelemetrySample(
            seq=tick.seq,
            t_s=tick.t_s,
            gait_phase=phase,
            touchdown=self.phase.touchdown_this_tick,
            stride_time_s=self.phase.stride_time_s,
            ankle_angle_rad=f.ankle_angle_rad,
            ankle_angle_ref_rad=self.reference.normative_angle_rad,
            normative_torque_Nm=self.reference.normative_torque_Nm,
            ankle_torque_ref_Nm=m_ref,
            ankle_torque_Nm=ankle_torque_Nm(f.prosthesis_torque_Nm, f.bowden_force_N, r_ankle),
            prosthesis_torque_des_Nm=prosthesis_des,
            prosthesis_torque_Nm=f.prosthesis_torque_Nm,
            bowden_force_des_N=bowden_des,
            bowden_force_N=f.bowden_force_N,
            knee_torque_Nm=knee_torque_Nm(f.bowden_force_N, self.knee_lever_arm_m),
            knee_angle_rad=f.knee_angle_rad,
            shank_angular_velocity_rad_s=f.shank_angular_velocity_rad_s,
            prosthesis_current_A=prosthesis_current_A,
            bowden_current_A=bowden_current_A,
            kappa=kappa,
            prosthesis_motor_angle_rad=f.prosthesis_motor_angle_rad,
            prosthesis_motor_velocity_rad_s=f.prosthesis_motor_velocity_rad_s,
            prosthesis_current_measured_A=f.prosthesis_current_A,
            bowden_motor_angle_rad=f.bowden_motor_angle_rad,
            bowden_motor_velocity_rad_s=f.bowden_motor_velocity_rad_s,
            bowden_current_measured_A=f.bowden_current_A,
            tick_monotonic_ns=tick.monotonic_ns,
        )
