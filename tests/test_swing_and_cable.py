"""The extensions around push-off and swing: cable handover, cable spring, swing guide.

Each block with fixed inputs; the closed-loop effect is checked in test_closed_loop.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from server.allocation import cable_share
from server.control.cable_spring import CableSpringLinearisation
from server.control.sea_model import SeaModel
from server.control.swing import SwingGuide, SwingGuideGains
from server.reference import falling_phase

BOWDEN = BowdenActuatorParams()
ANKLE_MODEL = SeaModel.ankle(AnkleProsthesisParams())


# cable handover ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("phase", "share"),
    [(0.0, 1.0), (0.5, 1.0), (0.55, 0.75), (0.6, 0.5), (0.7, 0.0), (0.95, 0.0), (1.3, 1.0)],
)
def test_cable_share_keeps_kappa_then_hands_over_linearly(phase: float, share: float) -> None:
    assert cable_share(phase, 0.5, 0.7) == pytest.approx(share)


@given(st.floats(min_value=0.0, max_value=2.0))
def test_cable_share_is_a_fraction(phase: float) -> None:
    assert 0.0 <= cable_share(phase, 0.55, 0.62) <= 1.0


def test_falling_phase_is_after_the_peak() -> None:
    moment = [math.sin(math.pi * i / 100) if i < 100 else 0.0 for i in range(200)]
    # peak at i = 50 (phase 0.25); below half from i = 84, below 3 % from i = 100
    assert falling_phase(moment, 0.5) == pytest.approx(0.42)
    assert falling_phase(moment, 0.03) == pytest.approx(0.5)


# cable spring -----------------------------------------------------------------------------


@given(st.floats(min_value=0.0, max_value=3000.0))
def test_linear_force_is_the_design_spring_at_the_same_deflection(force_N: float) -> None:
    spring = CableSpringLinearisation(BOWDEN, SeaModel.bowden(BOWDEN))
    k0 = SeaModel.bowden(BOWDEN).stiffness
    deflection_m = spring.linear_force_N(force_N) / k0
    assert BOWDEN.cable_force_N(deflection_m) == pytest.approx(force_N, rel=1e-9, abs=1e-9)


def test_linear_force_equals_force_at_the_linearisation_point() -> None:
    spring = CableSpringLinearisation(BOWDEN, SeaModel.bowden(BOWDEN))
    f0 = BOWDEN.linearisation_force_N
    # tangent at F_0 and secant through 0 differ, so y(F_0) is near but not at F_0
    assert spring.linear_force_N(f0) == pytest.approx(f0, rel=0.25)
    # high forces are stiffer than the design: the linear equivalent is smaller
    assert spring.linear_force_N(1300.0) < 0.6 * 1300.0
    # slack-cable sensor noise stays continuous through zero
    assert spring.linear_force_N(-1.0) == pytest.approx(-SeaModel.bowden(BOWDEN).stiffness / 5400)


def test_bias_current_supplies_the_force_the_model_misses() -> None:
    model = SeaModel.bowden(BOWDEN)
    spring = CableSpringLinearisation(BOWDEN, model)
    y = spring.linear_force_N(1000.0)
    assert spring.bias_current_A(1000.0, y) == pytest.approx((1000.0 - y) / model.current_gain)


# swing guide ------------------------------------------------------------------------------


def test_swing_gains_place_the_poles_at_the_bandwidth() -> None:
    gains = SwingGuideGains.for_model(ANKLE_MODEL, bandwidth_Hz=10.0, damping_ratio=1.0)
    m = ANKLE_MODEL
    c = m.current_gain
    poles = np.roots(
        [m.inertia, m.damping + c * gains.velocity_A_s_per_rad, c * gains.position_A_per_rad]
    )
    assert np.allclose(poles, -2.0 * math.pi * 10.0, rtol=1e-4)


def test_swing_gains_reject_a_bad_bandwidth() -> None:
    with pytest.raises(ValueError, match="bandwidth_Hz"):
        SwingGuideGains.for_model(ANKLE_MODEL, bandwidth_Hz=math.nan)


def _rotor_walk(guide: SwingGuide, target_rad: float, ticks: int) -> tuple[float, float]:
    """A rigid rotor (the foot locked to it, unloaded spring) under the guide's current."""
    m = ANKLE_MODEL
    period_s = 0.001
    position, velocity = 0.0, 0.0
    guide.enter(-0.0, ankle_angle_rad=-position, torque_Nm=0.0)
    peak_A = 0.0
    for _ in range(ticks):
        current = guide.step(-target_rad, -position, 0.0, velocity)
        peak_A = max(peak_A, abs(current))
        acceleration = (m.current_gain * current - m.damping * velocity) / m.inertia
        velocity += period_s * acceleration
        position += period_s * velocity
    return position, peak_A


def test_swing_guide_moves_the_motor_to_minus_the_normative_angle() -> None:
    gains = SwingGuideGains.for_model(ANKLE_MODEL)
    guide = SwingGuide(ANKLE_MODEL, gains, 0.001)
    position, peak_A = _rotor_walk(guide, target_rad=0.2, ticks=600)
    assert position == pytest.approx(0.2, abs=1e-3)
    assert peak_A <= ANKLE_MODEL.current_limit_A


def test_swing_guide_entry_is_bumpless() -> None:
    """Entering away from the target commands no step: the entry error fades out."""
    guide = SwingGuide(ANKLE_MODEL, SwingGuideGains.for_model(ANKLE_MODEL), 0.001)
    guide.enter(normative_angle_rad=0.1, ankle_angle_rad=-0.2, torque_Nm=5.0)
    current = guide.step(0.1, -0.2, 5.0, 0.0)
    step_without_fade = SwingGuideGains.for_model(ANKLE_MODEL).position_A_per_rad * 0.3
    assert abs(current) < 0.05 * step_without_fade


def test_swing_guide_saturates_and_drops_nan() -> None:
    guide = SwingGuide(ANKLE_MODEL, SwingGuideGains.for_model(ANKLE_MODEL), 0.001)
    guide.enter(0.0, 0.0, 0.0)
    guide.entry_offset_rad = 0.0
    assert guide.step(-5.0, 0.0, 0.0, 0.0) == ANKLE_MODEL.current_limit_A
    guide.leave()
    guide.enter(0.0, 0.0, 0.0)
    assert guide.step(0.0, math.nan, 0.0, 0.0) == 0.0
