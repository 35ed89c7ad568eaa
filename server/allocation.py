"""Allocation of the reference ankle torque to the two actuators, and the joint torques.

Eq. (25)-(26) of Zeiss et al. 2020: the Bowden cable (the artificial gastrocnemius) can
only plantarflex, so it takes the share kappa of positive (plantarflexion) torque; the
prosthesis takes the rest and all of any dorsiflexion torque. Eq. (27)-(28): the ankle
torque is M_P + r_ankle F_B and the cable's knee torque is r_knee F_B (knee flexion).
Dataflow position: `step controllers`, between the reference and the torque controllers.
"""

from __future__ import annotations


def cable_share(phase: float, handover_start_phase: float, handover_end_phase: float) -> float:
    """The fraction of kappa the cable keeps: 1 until the push-off moment has fallen to 70 %
    of its peak, 0 once it is down to 10 % and to the end of the stride (the reference
    table's phases), a linear handover to the prosthesis between.

    An extension of eq. (25)-(26) (docs/control.md): whatever force the cable still carries
    at toe-off pulls on the swinging knee, and the cable, the slower of the two actuators,
    cannot drop a large force in the few tens of ms the moment takes to fall. Phases past 1
    (a previewed command) wrap into the next stride.
    """
    p = phase % 1.0
    if p <= handover_start_phase:
        return 1.0
    if p >= handover_end_phase:
        return 0.0
    return (handover_end_phase - p) / (handover_end_phase - handover_start_phase)


def prosthesis_torque_des_Nm(reference_torque_Nm: float, kappa: float) -> float:
    """M_P,des = (1 - kappa) M_ref H(M_ref) + M_ref H(-M_ref), eq. (25)."""
    if reference_torque_Nm > 0.0:
        return (1.0 - kappa) * reference_torque_Nm
    return reference_torque_Nm


def bowden_force_des_N(reference_torque_Nm: float, kappa: float, ankle_lever_arm_m: float) -> float:
    """F_B,des = kappa M_ref / r_ankle H(M_ref), eq. (26)."""
    if reference_torque_Nm > 0.0:
        return kappa * reference_torque_Nm / ankle_lever_arm_m
    return 0.0


def ankle_torque_Nm(
    prosthesis_torque_Nm: float, bowden_force_N: float, ankle_lever_arm_m: float
) -> float:
    """M_ankle = M_P + r_ankle F_B, eq. (27)."""
    return prosthesis_torque_Nm + ankle_lever_arm_m * bowden_force_N


def knee_torque_Nm(bowden_force_N: float, knee_lever_arm_m: float) -> float:
    """M_knee = r_knee F_B, eq. (28): knee flexion."""
    return knee_lever_arm_m * bowden_force_N
