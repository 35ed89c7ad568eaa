"""The hip test robot on the bus: its telemetry sample and what a console draws it from.

The robot of Richter et al. 2014 (docs/testrobot.md) in the paper's own coordinates: q1
the carriage of the vertical stage (m, along z0, which points down, so q1 grows as the
hip descends), q2 the thigh angle of the rotary stage (rad, pi/2 hangs straight, the
foot forward as q2 decreases), q3 the passive knee (rad, flexion positive). The sample
carries the readings as the sensors give them (quantised encoders, the foot's load
cell, the limit switches), the references the sliding-mode control tracks, and the two
amplifier voltages it commanded.
Dataflow position: the contract, between the test robot's server and its clients.
"""

from __future__ import annotations

import math

import msgspec

from contract.plots import PlotGroup, PlotSeries

RIG_TYPE = "testrobot"

UPPER_LIMIT_SWITCH = 1
"""Bit of `RobotSample.limit_switches`: the vertical stage's upper end switch."""
LOWER_LIMIT_SWITCH = 2
"""Bit of `RobotSample.limit_switches`: the vertical stage's lower end switch."""
ROTARY_LIMIT_SWITCH = 4
"""Bit of `RobotSample.limit_switches`: the rotary stage's home switch."""


class RobotSample(msgspec.Struct, frozen=True, kw_only=True):
    """One control tick of the test robot: what the sensors read, the references and the
    voltages."""

    seq: int
    """Consecutive tick number."""
    t_s: float
    """Tick time since the loop started."""
    gait_phase: float
    """Phase of the reference stride, 0 at the profile's heel strike, in [0, 1)."""
    stance: bool
    """The load cell reads a ground force (the gait phase index i_g = 0 of sec. 3.5)."""
    carriage_ref_m: float
    """q1_d: the carriage reference, the operator's bias included."""
    carriage_m: float
    """q1 from the vertical stage's encoder."""
    thigh_angle_ref_rad: float
    """q2_d."""
    thigh_angle_rad: float
    """q2 from the rotary stage's encoder."""
    knee_angle_rad: float
    """q3 from the knee's encoder."""
    ground_force_N: float
    """The foot's load cell, F_GV (positive: the belt pushes up)."""
    vertical_voltage_V: float
    """u1 commanded to the vertical stage's amplifier."""
    rotary_voltage_V: float
    """u2 commanded to the rotary stage's amplifier."""
    vertical_bias_m: float
    """The bias on q1_d as applied this tick (the operator's plus the landing's)."""
    treadmill_speed_m_s: float
    """The belt's speed as commanded."""
    limit_switches: int = 0
    """The switches that read closed: UPPER_LIMIT_SWITCH | LOWER_LIMIT_SWITCH |
    ROTARY_LIMIT_SWITCH."""
    tick_monotonic_ns: int = 0
    """CLOCK_MONOTONIC at the tick's wake-up (0 in offline simulation)."""
    # the biarticular prosthesis the robot carries (`[testrobot] prosthesis`); all zero
    # without one. Names and signs as contract.messages.TelemetrySample's.
    touchdown: bool = False
    """The prosthesis's phase estimator detected a touchdown this tick (eq. 23 of Zeiss
    et al. 2020)."""
    prosthesis_gait_phase: float = 0.0
    """The prosthesis's own gait phase, from its shank gyroscope (eq. 23), in [0, 1)."""
    kappa: float = 0.0
    """kappa as applied (slewed), eq. (25)-(26)."""
    ankle_angle_rad: float = 0.0
    """alpha, dorsiflexion positive."""
    ankle_torque_ref_Nm: float = 0.0
    """M_ref of eq. (24)."""
    ankle_torque_Nm: float = 0.0
    """M_P + r_ankle F_B, eq. (27)."""
    prosthesis_torque_des_Nm: float = 0.0
    """M_P,des = (1 - kappa) M_ref, eq. (25)."""
    prosthesis_torque_Nm: float = 0.0
    """M_P from the SEA spring's deflection."""
    bowden_force_des_N: float = 0.0
    """F_B,des = kappa M_ref / r_ankle, eq. (26)."""
    bowden_force_N: float = 0.0
    """F_B from the cable's load cell."""
    knee_torque_Nm: float = 0.0
    """r_knee F_B, the cable's flexing torque on the robot's knee, eq. (28)."""
    shank_angular_velocity_rad_s: float = 0.0
    """The prosthesis's shank gyroscope (q2' + q3' on the robot)."""
    prosthesis_current_A: float = 0.0
    """The current written to the ankle SEA's drive this tick (after the safety gate)."""
    bowden_current_A: float = 0.0
    """The current written to the Bowden drive this tick (after the safety gate)."""


class RobotGeometry(msgspec.Struct, frozen=True, kw_only=True):
    """What a console needs to draw the robot: stages, leg and treadmill (Table 1)."""

    thigh_length_m: float = 0.425
    """l_2: hip axis to knee axis."""
    shank_length_m: float = 0.527
    """l_3: knee axis to the sole."""
    hip_offset_m: float = 0.15
    """d_0: the hip axis's offset along the rotary stage's axis (drawn in depth)."""
    standoff_m: float = 1.0
    """s_z: the world origin (carriage at q1 = 0) above the belt."""
    carriage_travel_m: tuple[float, float] = (-0.1, 0.2048)
    """The vertical stage's travel, q1 between its limit switches (12 in, sec. 2.2)."""
    foot_length_m: float = 0.26
    """The foot drawn at the end of the shank (a point foot touches the belt)."""
    ankle_height_m: float = 0.0
    """The ankle axis above the sole, about which the drawn foot turns by
    `RobotSample.ankle_angle_rad`; 0: the passive leg's rigid foot."""


_DEG_PER_RAD = 180.0 / math.pi


def robot_plot_groups() -> list[PlotGroup]:
    """The test robot's plots: both stages' tracking, the knee, the ground force and the
    control voltages."""

    def s(label: str, field: str, colour: str, scale: float = 1.0) -> PlotSeries:
        return PlotSeries(label=label, field=field, scale=scale, colour=colour)

    return [
        PlotGroup(
            title="Vertical stage",
            unit="mm",
            series=[
                s("q1_d", "carriage_ref_m", "#999999", 1000.0),
                s("q1", "carriage_m", "#1f77b4", 1000.0),
            ],
        ),
        PlotGroup(
            title="Thigh angle",
            unit="deg",
            series=[
                s("q2_d", "thigh_angle_ref_rad", "#999999", _DEG_PER_RAD),
                s("q2", "thigh_angle_rad", "#2ca02c", _DEG_PER_RAD),
            ],
        ),
        PlotGroup(
            title="Knee angle",
            unit="deg",
            series=[s("q3", "knee_angle_rad", "#9467bd", _DEG_PER_RAD)],
        ),
        PlotGroup(
            title="Ground force",
            unit="N",
            series=[s("F_GV", "ground_force_N", "#d62728")],
        ),
        PlotGroup(
            title="Control voltages",
            unit="V",
            series=[
                s("u1", "vertical_voltage_V", "#1f77b4"),
                s("u2", "rotary_voltage_V", "#2ca02c"),
            ],
        ),
    ]
