"""Allocation of the reference ankle torque, eq. (25)-(26), and the joint torques, eq. (27)-(28).

Plantarflexion torque is positive; the Bowden cable (the artificial gastrocnemius) can only
pull, so it only ever takes a share kappa of positive torque.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.params.bowden_actuator import BowdenActuatorParams
from server.allocation import (
    ankle_torque_Nm,
    bowden_force_des_N,
    knee_torque_Nm,
    prosthesis_torque_des_Nm,
)

R_ANKLE_M = BowdenActuatorParams().ankle_lever_arm_m
R_KNEE_M = BowdenActuatorParams().knee_lever_arm_m

kappas = st.floats(min_value=0.0, max_value=1.0)
lever_arms_m = st.floats(min_value=0.02, max_value=0.5)
positive_torques_Nm = st.floats(min_value=0.0, max_value=1.0e4)
negative_torques_Nm = st.floats(max_value=0.0, exclude_max=True, min_value=-1.0e4)
any_torques_Nm = st.floats(min_value=-1.0e4, max_value=1.0e4)


@pytest.mark.parametrize(
    ("reference_Nm", "kappa", "prosthesis_Nm", "bowden_N"),
    [
        # plantarflexion: the cable takes kappa of it, through the ankle lever arm
        (100.0, 0.0, 100.0, 0.0),
        (100.0, 0.3, 70.0, 0.3 * 100.0 / R_ANKLE_M),
        (100.0, 1.0, 0.0, 100.0 / R_ANKLE_M),
        # dorsiflexion: all of it goes to the prosthesis, whatever kappa is
        (-20.0, 0.0, -20.0, 0.0),
        (-20.0, 0.3, -20.0, 0.0),
        (-20.0, 1.0, -20.0, 0.0),
        # no torque: nothing for either
        (0.0, 0.0, 0.0, 0.0),
        (0.0, 0.3, 0.0, 0.0),
        (0.0, 1.0, 0.0, 0.0),
    ],
)
def test_allocation_fixed_cases(
    reference_Nm: float, kappa: float, prosthesis_Nm: float, bowden_N: float
) -> None:
    m_p = prosthesis_torque_des_Nm(reference_Nm, kappa)
    f_b = bowden_force_des_N(reference_Nm, kappa, R_ANKLE_M)
    assert m_p == pytest.approx(prosthesis_Nm, rel=1e-12, abs=1e-12)
    assert f_b == pytest.approx(bowden_N, rel=1e-12, abs=1e-12)
    # eq. (27): the two actuators together deliver the reference (dorsiflexion included)
    assert ankle_torque_Nm(m_p, f_b, R_ANKLE_M) == pytest.approx(reference_Nm, abs=1e-12)


def test_cable_at_kappa_03_carries_its_share_through_the_lever_arm() -> None:
    # 100 Nm at kappa 0.3 with r_ankle = 0.15 m: 200 N in the cable, 30 Nm at the ankle.
    f_b = bowden_force_des_N(100.0, 0.3, 0.15)
    assert f_b == pytest.approx(200.0, rel=1e-12)
    assert ankle_torque_Nm(0.0, f_b, 0.15) == pytest.approx(30.0, rel=1e-12)


def test_joint_torques_of_a_known_cable_force() -> None:
    # eq. (27)-(28): 200 N with r_ankle = 0.15 m and r_knee = 0.06 m
    assert ankle_torque_Nm(70.0, 200.0, 0.15) == pytest.approx(100.0, rel=1e-12)
    assert knee_torque_Nm(200.0, 0.06) == pytest.approx(12.0, rel=1e-12)
    assert knee_torque_Nm(0.0, R_KNEE_M) == 0.0


@given(reference_Nm=positive_torques_Nm, kappa=kappas, lever_arm_m=lever_arms_m)
def test_plantarflexion_is_split_without_loss(
    reference_Nm: float, kappa: float, lever_arm_m: float
) -> None:
    m_p = prosthesis_torque_des_Nm(reference_Nm, kappa)
    f_b = bowden_force_des_N(reference_Nm, kappa, lever_arm_m)
    assert m_p + lever_arm_m * f_b == pytest.approx(reference_Nm, rel=1e-12, abs=1e-9)
    assert ankle_torque_Nm(m_p, f_b, lever_arm_m) == pytest.approx(
        reference_Nm, rel=1e-12, abs=1e-9
    )
    # neither actuator works against the other
    assert 0.0 <= m_p <= reference_Nm
    assert lever_arm_m * f_b == pytest.approx(kappa * reference_Nm, rel=1e-12, abs=1e-9)


@given(reference_Nm=any_torques_Nm, kappa=kappas, lever_arm_m=lever_arms_m)
def test_cable_never_pushes(reference_Nm: float, kappa: float, lever_arm_m: float) -> None:
    f_b = bowden_force_des_N(reference_Nm, kappa, lever_arm_m)
    assert f_b >= 0.0
    assert knee_torque_Nm(f_b, R_KNEE_M) >= 0.0


@given(reference_Nm=negative_torques_Nm, kappa=kappas, lever_arm_m=lever_arms_m)
def test_dorsiflexion_goes_to_the_prosthesis_only(
    reference_Nm: float, kappa: float, lever_arm_m: float
) -> None:
    assert prosthesis_torque_des_Nm(reference_Nm, kappa) == reference_Nm
    assert bowden_force_des_N(reference_Nm, kappa, lever_arm_m) == 0.0


@given(reference_Nm=positive_torques_Nm, low=kappas, high=kappas)
def test_more_kappa_moves_torque_to_the_cable(reference_Nm: float, low: float, high: float) -> None:
    low, high = min(low, high), max(low, high)
    assert bowden_force_des_N(reference_Nm, low, R_ANKLE_M) <= bowden_force_des_N(
        reference_Nm, high, R_ANKLE_M
    )
    assert prosthesis_torque_des_Nm(reference_Nm, low) >= prosthesis_torque_des_Nm(
        reference_Nm, high
    )
