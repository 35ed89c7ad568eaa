"""Parameters of the hip test robot (Richter et al. 2014): Table 1 and sec. 2-4.

Geometry in the paper's Denavit-Hartenberg frames (appendix A, Fig. 3): the world axis z0
points down, towards the treadmill, so q1 grows as the carriage descends, the thigh hangs
straight at q2 = pi/2 and the knee is straight at q3 = 0 (flexion: q3 increasing).
Where the paper gives no value, the docstring says "chosen" and why.
Dataflow position: the constants behind `drivers.sim.testrobot.model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_INCH_m = 0.0254


@dataclass(frozen=True, slots=True)
class TestRobotParams:
    """One typed parameter set of the robot, its passive leg and the treadmill."""

    # --- links (Table 1, appendix A) ---
    vertical_mass_kg: float = 21.29
    """m_1, the vertically moving carriage, rotary stage and motor: Table 1 (sec. 4.2
    fits 21.3 kg from the free-fall test, eq. 20)."""
    thigh_mass_kg: float = 8.57
    """m_2, link 2: rotary plate, rod and the prosthesis' thigh part, Table 1."""
    shank_mass_kg: float = 2.33
    """m_3, link 3: shank, foot and shoe, Table 1."""
    thigh_length_m: float = 0.425
    """l_2, hip axis to knee axis, Table 1."""
    shank_length_m: float = 0.527
    """l_3, knee axis to the foot, Table 1."""
    thigh_com_offset_m: float = -0.339
    """c_2, Table 1: the centre of mass of link 2 sits at l_2 + c_2 = 0.086 m from the hip
    axis, as D(1,2), D(2,2) and g(q) of appendix A use it (c_2 counted from the knee)."""
    shank_com_m: float = 0.320
    """c_3, knee axis to the centre of mass of link 3, Table 1."""
    thigh_inertia_kg_m2: float = 0.435
    """I_2z = J_o + J_r (sec. 4.4), Table 1."""
    shank_inertia_kg_m2: float = 0.062
    """I_3z at the centre of mass, compound pendulum (sec. 4.4), Table 1."""
    link2_offset_m: float = 0.15
    """d_0 of eq. (3), along the rotary axis. Chosen: the paper gives no value, and it is
    out of the sagittal plane, so it changes no force, only the y0 of the frames."""

    # --- vertical stage (sec. 2.2, 3.2.1, 4.1-4.2) ---
    ballscrew_lead_m_per_rev: float = 0.5 * _INCH_m
    """l, 0.5 in per revolution (sec. 2.2)."""
    ballscrew_gamma_m: float = 0.0024
    """gamma = l / (2 pi eta) of eq. (6), measured (sec. 4.1): efficiency eta = 0.84."""
    vertical_drive_inertia_kg_m2: float = 2.59e-4
    """J, motor rotor plus ballscrew (J_b = 9.65e-5 kg m^2), sec. 4.2."""
    ballscrew_reflected_mass_kg: float = 53.49
    """m_0 = J / (gamma l) of eq. (7), Table 1 ("J_s / gamma l"): inertial, not subject to
    gravity. It equals 2.59e-4 / (0.0024 * 0.0127 / (2 pi)): l per radian here."""
    guide_friction_N: float = 83.33
    """f, Coulomb friction of the linear guides, eq. (11): 0.2 Nm breaking torque / gamma
    (sec. 4.1), Table 1; taken as constant for sliding and sticking alike, as the paper."""
    vertical_gain_N_per_V: float = 482.0
    """k_1 of eq. (7), the amplifier's force per volt at the carriage (sec. 4.2)."""
    vertical_voltage_limit_V: float = 8.0
    """+-8 V, the servo amplifier's input range of the vertical stage (sec. 6)."""
    vertical_travel_m: float = 12.0 * _INCH_m
    """Useful travel of the slide (sec. 2.2). Not enforced by the model (no end stops)."""
    vertical_encoder_lines_per_rev: int = 1000
    """Incremental encoder on the ballscrew motor, 1000 lines/rev (sec. 2.2): 12.7 um per
    line at the carriage."""

    # --- rotary stage (sec. 2.2, 3.2.2, 4.3) ---
    rotary_gear_ratio: float = 80.0
    """i, the 80:1 worm gear (sec. 2.2, eq. 8)."""
    rotary_motor_inertia_kg_m2: float = 1.82e-4
    """J_m, worm and motor armature (manufacturer data), Table 1; i^2 J_m = 1.165 kg m^2
    joins M(2,2), eq. (14)."""
    rotary_viscous_Nm_s_per_rad: float = 9.75
    """b_r of eq. (8), Table 1: from G_2(s) = 1 / (0.1 s + 0.65), eq. (21), with k_2."""
    rotary_gain_Nm_per_V: float = 15.0
    """k_2 of eq. (8) and (12), measured statically (sec. 4.3)."""
    rotary_voltage_limit_V: float = 10.0
    """+-10 V, the servo amplifier's input range of the rotary stage (sec. 6)."""
    rotary_encoder_lines_per_rev: int = 1000
    """Chosen: the paper names an incremental encoder on the motor but no resolution; 1000
    lines as on the vertical stage, 79 urad per line at the thigh through the gear."""

    # --- knee damper (sec. 3.3, eq. 9-10, Fig. 4) ---
    damper_offset_m: float = 0.029
    """o_d, Table 1."""
    damper_swing_radius_m: float = 0.190
    """r_d, Table 1."""
    damper_flexion_N_s_per_m: float = 2776.6
    """b_k for knee flexion (q3 increasing). Table 1 gives only the range 427.7-2776.6
    N s/m over dial settings and directions; chosen: its upper end for flexion, which the
    damper resists most (stance stability, sec. 3.3). 2.3 Nm s/rad at the knee."""
    damper_extension_N_s_per_m: float = 427.7
    """b_k for knee extension (q3 decreasing): chosen, the lower end of Table 1's range."""
    knee_extension_stop: bool = False
    """The knee's mechanical stop at q3 = 0, as a plastic impact: the knee stops there
    and rests on it while the shank pushes into it. Off by default, as sec. 3 models none;
    the controlled runs (server/testrobot) switch it on, since the knee cannot
    hyperextend (sec. 6 finds it between 0 and 65 degrees)."""

    # --- foot and treadmill (sec. 3.1, 3.4, 3.5) ---
    load_cell_x_m: float = 0.527 - 0.320
    """l_cx, the load cell along x3 from the centre of mass of link 3 (sec. 3.1). Chosen:
    the paper gives none; l_3 - c_3 puts the point foot at the end of link 3."""
    load_cell_y_m: float = 0.0
    """l_cy, the load cell at -l_cy along y3 (sec. 3.1). Chosen: 0, on the shank's axis."""
    belt_stiffness_N_per_m: float = 50_000.0
    """k_b, F_GV = k_b (Z_LC - s_z) in contact (sec. 3.4). Chosen: the paper gives none;
    belt, deck and shoe sole of 50 kN/m deflect 9 mm at the 450 N peak of Fig. 11."""
    standoff_m: float = 1.0
    """s_z, world origin to belt along z0 (sec. 3.4). Chosen: the straight leg (l_2 + l_3
    = 0.952 m) touches at q1 = 0.048 m, so the 0.305 m of travel can lift and press it."""
    treadmill_speed_m_per_s: float = 1.0
    """V_H, belt speed of eq. (17)-(18): the belt moves towards -x0. Chosen: a walking
    speed; the paper synchronised it by hand (sec. 6)."""
    gravity_m_per_s2: float = 9.81

    @property
    def ballscrew_lead_m_per_rad(self) -> float:
        """l per radian, theta = q1 / l (sec. 3.2.1)."""
        return self.ballscrew_lead_m_per_rev / (2.0 * math.pi)

    @property
    def rotary_reflected_inertia_kg_m2(self) -> float:
        """i^2 J_m, the motor's inertia at the thigh, eq. (12) and (14)."""
        return self.rotary_gear_ratio**2 * self.rotary_motor_inertia_kg_m2
