"""Independent-joint sliding-mode control of the hip test robot, sec. 5 of Richter et al.

Each stage is taken as the single-axis model of eq. (22), J theta'' + b theta' = k u +
tau_d, and driven by the law of eq. (23) on the surface s = e' + lambda e, e = theta_d -
theta:

    u = J / k [(theta_d'' + lambda theta_d') + (b / J - lambda) theta' + eta sat(s / Phi)]

theta_d'' + lambda theta_d' is the feedforward of sec. 5, from the differentiated motion
profiles; sat(s / Phi) replaces sign(s) inside a boundary layer |s| < Phi against
chattering (within it the law is linear, a gain eta / Phi on s). The output is saturated
at the amplifiers' +-8 V (vertical) and +-10 V (rotary) of sec. 6. Only positions and
rates are used, as from the encoders; no integration, no differentiation online.
Dataflow position: references (server.testrobot.trajectory) and joint state in ->
`SlidingModeController.step` -> amplifier voltages u1, u2 out.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SlidingModeGains:
    """J, b, k of eq. (22) and lambda, eta, Phi of eq. (23) for both stages.

    J, b, k are the paper's; lambda, eta and the boundary layer Phi it does not give and
    are chosen here (docs/testrobot.md, "Control").
    """

    vertical_mass_kg: float = 53.49 + 21.29 + 8.57 + 2.33
    """J of the vertical stage: m_0 = J_s / (gamma l) plus m_1 + m_2 + m_3, Table 1
    (eq. 7 and M(1,1) of eq. 14)."""
    vertical_damping_N_s_per_m: float = 0.0
    """b of the vertical stage: the paper identifies no viscous term (sec. 4.1-4.2), only
    the guides' Coulomb friction f, which eq. (22) leaves to tau_d."""
    vertical_gain_N_per_V: float = 482.0
    """k_1, sec. 4.2."""
    vertical_lambda_per_s: float = 40.0
    """lambda, chosen: the error decays at 40 /s (a 25 ms time constant) on s = 0."""
    vertical_eta_m_per_s2: float = 8.0
    """eta, chosen above the bound of tau_d / J in the air: gravity on the carriage and
    leg (3.7 m/s^2), the guides' friction (1.0 m/s^2) and the leg's swing."""
    vertical_boundary_layer_m_per_s: float = 0.02
    """Phi, chosen: eta / Phi = 400 /s, a steady error of 3.7 / (400 * 40) m = 0.2 mm
    under gravity alone, and a loop that the 1 kHz sampling keeps well damped."""
    vertical_voltage_limit_V: float = 8.0
    """The amplifier's input range, sec. 6."""
    rotary_inertia_kg_m2: float = 1.5
    """J = J_o + i^2 J_m of the rotary stage, from G_2(s) = 1 / (0.1 s + 0.65) of eq. (21)
    with k_2 = 15 Nm/V (sec. 4.3)."""
    rotary_damping_Nm_s_per_rad: float = 9.75
    """b = b_r, eq. (21) and Table 1."""
    rotary_gain_Nm_per_V: float = 15.0
    """k_2, sec. 4.3."""
    rotary_lambda_per_s: float = 30.0
    """lambda, chosen: a 33 ms time constant of the error on s = 0."""
    rotary_eta_rad_per_s2: float = 60.0
    """eta, chosen: gravity of the leg and the shank's swing are some 10 rad/s^2 on J;
    the belt in stance (the foot's force on a lever of up to 0.3 m) several times that."""
    rotary_boundary_layer_rad_per_s: float = 0.3
    """Phi, chosen: eta / Phi = 200 /s."""
    rotary_voltage_limit_V: float = 10.0
    """The amplifier's input range, sec. 6."""


@dataclass(frozen=True, slots=True)
class SlidingModeInputs:
    """References (theta_d, theta_d', theta_d'') and the measured positions and rates."""

    q1_reference_m: float
    q1_reference_rate_m_per_s: float
    q1_reference_acceleration_m_per_s2: float
    q2_reference_rad: float
    q2_reference_rate_rad_per_s: float
    q2_reference_acceleration_rad_per_s2: float
    q1_m: float
    q1_rate_m_per_s: float
    q2_rad: float
    q2_rate_rad_per_s: float


@dataclass(frozen=True, slots=True)
class SlidingModeOutputs:
    """The amplifier voltages, saturated, and the sliding surfaces s of each stage."""

    vertical_V: float
    rotary_V: float
    vertical_surface_m_per_s: float
    rotary_surface_rad_per_s: float


def joint_law(
    inertia: float,
    damping: float,
    gain_per_V: float,
    lambda_per_s: float,
    eta: float,
    boundary_layer: float,
    reference: tuple[float, float, float],
    position: float,
    rate: float,
) -> tuple[float, float]:
    """Eq. (23) with sat(s / Phi) for sign(s): (u before the amplifier's limit, s).

    `reference` is (theta_d, theta_d', theta_d''); units are those of the joint.
    """
    theta_d, rate_d, acceleration_d = reference
    error = theta_d - position
    surface = (rate_d - rate) + lambda_per_s * error
    ratio = surface / boundary_layer
    switching = eta * (1.0 if ratio > 1.0 else -1.0 if ratio < -1.0 else ratio)
    feedforward = acceleration_d + lambda_per_s * rate_d
    u = inertia / gain_per_V * (feedforward + (damping / inertia - lambda_per_s) * rate + switching)
    return u, surface


class SlidingModeController:
    """Both stages' sliding-mode laws, eq. (23), independent of each other (sec. 5).

    The law is static, so `reset` only forgets the last output; it is there so that the
    block is reset like every other controller at a (re)start.
    """

    def __init__(self, gains: SlidingModeGains) -> None:
        self.gains = gains
        self.last: SlidingModeOutputs | None = None

    def reset(self) -> None:
        self.last = None

    def step(self, inputs: SlidingModeInputs, dt_s: float) -> SlidingModeOutputs:
        """The voltages u1, u2 for this tick (dt_s is unused: the law has no state)."""
        del dt_s
        g = self.gains
        u1, s1 = joint_law(
            g.vertical_mass_kg,
            g.vertical_damping_N_s_per_m,
            g.vertical_gain_N_per_V,
            g.vertical_lambda_per_s,
            g.vertical_eta_m_per_s2,
            g.vertical_boundary_layer_m_per_s,
            (
                inputs.q1_reference_m,
                inputs.q1_reference_rate_m_per_s,
                inputs.q1_reference_acceleration_m_per_s2,
            ),
            inputs.q1_m,
            inputs.q1_rate_m_per_s,
        )
        u2, s2 = joint_law(
            g.rotary_inertia_kg_m2,
            g.rotary_damping_Nm_s_per_rad,
            g.rotary_gain_Nm_per_V,
            g.rotary_lambda_per_s,
            g.rotary_eta_rad_per_s2,
            g.rotary_boundary_layer_rad_per_s,
            (
                inputs.q2_reference_rad,
                inputs.q2_reference_rate_rad_per_s,
                inputs.q2_reference_acceleration_rad_per_s2,
            ),
            inputs.q2_rad,
            inputs.q2_rate_rad_per_s,
        )
        lim1, lim2 = g.vertical_voltage_limit_V, g.rotary_voltage_limit_V
        out = SlidingModeOutputs(
            vertical_V=min(max(u1, -lim1), lim1),
            rotary_V=min(max(u2, -lim2), lim2),
            vertical_surface_m_per_s=s1,
            rotary_surface_rad_per_s=s2,
        )
        self.last = out
        return out
