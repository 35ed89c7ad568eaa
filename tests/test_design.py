"""LQR design of the SEA controllers, sec. 4 of Zeiss et al. 2020, checked against python-control.

Everything the design reports (bandwidths, poles, prefilter, K_p, the discrete feedforward
model) is recomputed here from the returned gains alone, with python-control building the
discrete closed loops (sec. 4.3: 8 Hz feedforward, 2.5 Hz PI state feedback, both actuators).
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import brentq

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from server.control.design import SeaDesign, design_sea_controller, proportional_gain
from server.control.sea_model import SeaModel

Matrix = NDArray[np.float64]

FEEDFORWARD_BANDWIDTH_HZ = 8.0
FEEDBACK_BANDWIDTH_HZ = 2.5

MODELS = {
    "ankle": SeaModel.ankle(AnkleProsthesisParams()),
    "bowden": SeaModel.bowden(BowdenActuatorParams()),
}


@pytest.fixture(scope="module", params=sorted(MODELS))
def design(request: pytest.FixtureRequest) -> SeaDesign:
    return design_sea_controller(MODELS[str(request.param)])


# --- independent constructions with python-control --------------------------------------


def plant_with_states(model: SeaModel, period_s: float) -> control.StateSpace:
    """Eq. (13) with both states as outputs, ZOH-discretised by python-control."""
    A, b, _ = model.state_space()
    plant = control.c2d(control.ss(A, b, np.eye(2), np.zeros((2, 1))), period_s, "zoh")
    return control.ss(
        plant.A, plant.B, plant.C, plant.D, period_s, inputs=["i"], outputs=["M", "v"]
    )


def feedforward_loop(d: SeaDesign) -> control.StateSpace:
    """M_des -> M_FF of eq. (14): i = f M_des + k_FF^T x on the discrete plant (positive sign)."""
    T = d.period_s
    gain = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [d.feedforward_gain], T)
    loop = control.feedback(plant_with_states(d.model, T), gain, sign=1)
    return loop[0, 0] * d.prefilter


def feedback_loop(d: SeaDesign) -> control.StateSpace:
    """M_FF -> M of eq. (17)-(19): PI state feedback with a forward-Euler integrator."""
    T = d.period_s
    ke0, ke1, ki = d.feedback_gain
    # x_I[k+1] = x_I[k] + T (M_FF - M); i_R = ke0 M + ke1 phi' + K_i x_I + K_p M_FF
    pisf = control.ss(
        [[1.0]],
        [[T, -T, 0.0]],
        [[ki]],
        [[d.proportional_gain, ke0, ke1]],
        T,
        inputs=["M_ff", "M", "v"],
        outputs=["i"],
    )
    return control.interconnect(
        [pisf, plant_with_states(d.model, T)], inplist=["M_ff"], outlist=["M"], dt=T
    )


def measured_bandwidth_Hz(system: control.StateSpace, period_s: float) -> float:
    """First frequency where |H(e^{jwT})| is 3 dB below |H(1)|, from python-control's response.

    (python-control's own `bandwidth` bisects on H(jw) and so does not apply to discrete
    systems; the frequency response does.)
    """
    level = abs(float(control.dcgain(system))) / math.sqrt(2.0)

    def gain(f_Hz: float) -> float:
        response = control.frequency_response(system, [2.0 * math.pi * f_Hz])
        return float(np.ravel(response.magnitude)[0])

    grid = np.geomspace(0.01, 0.45 / period_s, 600)
    magnitude = np.ravel(control.frequency_response(system, 2.0 * math.pi * grid).magnitude)
    first = int(np.nonzero(magnitude < level)[0][0])
    return float(brentq(lambda f: gain(f) - level, grid[first - 1], grid[first], xtol=1e-12))


def extended_system(model: SeaModel) -> tuple[Matrix, Matrix]:
    """(A_e, b_e) of eq. (18), built from the parameters."""
    J, d, k, c = model.inertia, model.damping, model.stiffness, model.current_gain
    Ae = np.array([[0.0, k, 0.0], [-1.0 / J, -d / J, 0.0], [-1.0, 0.0, 0.0]])
    be = np.array([[0.0], [c / J], [0.0]])
    return Ae, be


# --- bandwidths -------------------------------------------------------------------------


def test_reported_bandwidths_meet_the_targets(design: SeaDesign) -> None:
    assert design.feedforward_bandwidth_Hz == pytest.approx(FEEDFORWARD_BANDWIDTH_HZ, rel=0.02)
    assert design.feedback_bandwidth_Hz == pytest.approx(FEEDBACK_BANDWIDTH_HZ, rel=0.02)


def test_feedforward_bandwidth_recomputed_with_python_control(design: SeaDesign) -> None:
    measured = measured_bandwidth_Hz(feedforward_loop(design), design.period_s)
    assert measured == pytest.approx(FEEDFORWARD_BANDWIDTH_HZ, rel=0.02)
    assert measured == pytest.approx(design.feedforward_bandwidth_Hz, rel=1e-6)


def test_feedback_bandwidth_recomputed_with_python_control(design: SeaDesign) -> None:
    measured = measured_bandwidth_Hz(feedback_loop(design), design.period_s)
    assert measured == pytest.approx(FEEDBACK_BANDWIDTH_HZ, rel=0.02)
    assert measured == pytest.approx(design.feedback_bandwidth_Hz, rel=1e-6)


def test_feedback_loop_has_unit_dc_gain(design: SeaDesign) -> None:
    # the integrator: M follows a constant M_FF exactly
    assert float(control.dcgain(feedback_loop(design))) == pytest.approx(1.0, abs=1e-9)


# --- gains ------------------------------------------------------------------------------


def test_proportional_gain_is_eq_20(design: SeaDesign) -> None:
    A, b, cT = design.model.state_space()
    eq_20 = -1.0 / float((cT @ np.linalg.inv(A) @ b)[0, 0])
    assert design.proportional_gain == pytest.approx(eq_20, rel=1e-12)
    # for this model -(c^T A^-1 b)^-1 is the static current per unit output, 1/c
    assert design.proportional_gain == pytest.approx(1.0 / design.model.current_gain, rel=1e-12)
    assert proportional_gain(design.model) == design.proportional_gain


def test_prefilter_gives_unit_dc_gain_of_the_discrete_feedforward_loop(design: SeaDesign) -> None:
    assert float(control.dcgain(feedforward_loop(design))) == pytest.approx(1.0, abs=1e-9)


def test_prefilter_gives_unit_dc_gain_of_the_implemented_position_model(design: SeaDesign) -> None:
    # the controller runs eq. (16) on [phi, phi'] with M_FF = k phi (phi_L = 0)
    k = design.model.stiffness
    Phi = np.array(design.feedforward_transition)
    gamma = np.array(design.feedforward_input_current).reshape(2, 1)
    gain = np.array([design.feedforward_gain]) @ np.diag([k, 1.0])
    loop = control.ss(
        Phi + gamma @ gain, gamma * design.prefilter, [[k, 0.0]], 0.0, design.period_s
    )
    assert float(control.dcgain(loop)) == pytest.approx(1.0, abs=1e-9)


def test_feedforward_model_is_the_zoh_of_eq_16(design: SeaDesign) -> None:
    A, b_i, b_L = design.model.position_state_space()
    discrete = control.c2d(
        control.ss(A, np.hstack([b_i, b_L]), np.eye(2), np.zeros((2, 2))), design.period_s, "zoh"
    )
    np.testing.assert_allclose(np.array(design.feedforward_transition), discrete.A, rtol=1e-10)
    np.testing.assert_allclose(design.feedforward_input_current, discrete.B[:, 0], rtol=1e-9)
    np.testing.assert_allclose(design.feedforward_input_load, discrete.B[:, 1], rtol=1e-9)


def test_gains_are_the_lqr_solutions_of_the_reported_weights(design: SeaDesign) -> None:
    A, b, _ = design.model.state_space()
    K, _, _ = control.lqr(A, b, np.diag(design.feedforward_weights), np.eye(1))
    np.testing.assert_allclose(design.feedforward_gain, -np.ravel(K), rtol=1e-6)
    Ae, be = extended_system(design.model)
    Ke, _, _ = control.lqr(Ae, be, np.diag(design.feedback_weights), np.eye(1))
    np.testing.assert_allclose(design.feedback_gain, -np.ravel(Ke), rtol=1e-6)
    assert design.integral_gain == design.feedback_gain[2]
    assert design.integral_gain > 0.0  # the integrator pushes towards M_FF


def test_feedforward_current_limit_is_three_quarters_of_the_maximum(design: SeaDesign) -> None:
    assert design.current_limit_A == design.model.current_limit_A
    assert design.feedforward_current_limit_A == pytest.approx(0.75 * design.current_limit_A)


def test_antiwindup_time_constant_is_the_papers(design: SeaDesign) -> None:
    assert design.antiwindup_time_constant_s == 0.01


# --- stability --------------------------------------------------------------------------


def test_continuous_poles_are_those_of_the_gains_and_stable(design: SeaDesign) -> None:
    A, b, _ = design.model.state_space()
    ff = np.linalg.eigvals(A + b @ np.array([design.feedforward_gain]))
    Ae, be = extended_system(design.model)
    fb = np.linalg.eigvals(Ae + be @ np.array([design.feedback_gain]))
    for computed, reported in ((ff, design.feedforward_poles_Hz), (fb, design.feedback_poles_Hz)):
        assert all(p.real < 0.0 for p in computed)
        np.testing.assert_allclose(
            np.sort_complex(computed / (2.0 * math.pi)),
            np.sort_complex(np.array(reported)),
            rtol=1e-6,
        )


def test_feedforward_poles_are_damped_as_asked(design: SeaDesign) -> None:
    damping = min(-p.real / abs(p) for p in design.feedforward_poles_Hz)
    assert damping >= 0.75 - 1e-6


def test_discrete_closed_loops_are_stable(design: SeaDesign) -> None:
    for loop in (feedforward_loop(design), feedback_loop(design)):
        assert loop.isdtime()
        assert np.max(np.abs(loop.poles())) < 1.0


def test_feedforward_delay_is_about_28_ms(design: SeaDesign) -> None:
    f_Hz = 0.2
    response = control.frequency_response(feedforward_loop(design), [2.0 * math.pi * f_Hz])
    delay_s = -float(np.ravel(response.phase)[0]) / (2.0 * math.pi * f_Hz)
    assert design.feedforward_group_delay_s == pytest.approx(delay_s, rel=1e-6)
    assert 0.02 < delay_s < 0.04


# --- the models -------------------------------------------------------------------------


def test_bowden_model_uses_the_stiffness_linearised_at_100_N() -> None:
    p = BowdenActuatorParams()
    a, b, f0 = p.stiffness_quadratic_N_per_m2, p.stiffness_linear_N_per_m, 100.0
    assert p.linearisation_force_N == f0
    eq_10 = math.sqrt(b * b + 4.0 * a * f0)
    assert MODELS["bowden"].stiffness == pytest.approx(eq_10, rel=1e-12)
    # eq. (8)-(9): the slope of eq. (7) at the deflection that carries F_0
    dx0 = -b / (2.0 * a) + math.sqrt(b * b / (4.0 * a * a) + f0 / a)
    assert p.cable_force_N(dx0) == pytest.approx(f0, rel=1e-12)
    assert 2.0 * a * dx0 + b == pytest.approx(eq_10, rel=1e-12)
    assert eq_10 == pytest.approx(8874.68, rel=1e-5)


def test_ankle_model_uses_the_spring_stiffness() -> None:
    assert MODELS["ankle"].stiffness == AnkleProsthesisParams().spring_stiffness_Nm_per_rad


@pytest.mark.parametrize("name", sorted(MODELS))
def test_static_output_per_ampere_is_the_reflected_torque_constant(name: str) -> None:
    # at rest eq. (12) gives c i = M: the DC gain of eq. (13) is c (Nm/A or N/A)
    model = MODELS[name]
    A, b, cT = model.state_space()
    plant = control.ss(A, b, cT, 0.0)
    assert float(control.dcgain(plant)) == pytest.approx(model.current_gain, rel=1e-12)
    torque_constant = (
        AnkleProsthesisParams().torque_constant_Nm_per_A
        if name == "ankle"
        else BowdenActuatorParams().torque_constant_Nm_per_A
    )
    assert model.current_gain == pytest.approx(torque_constant / model.gear_ratio, rel=1e-12)
