"""The SEA torque controller of sec. 4 of Zeiss et al. 2020, tick by tick against a linear plant.

The plant here is the exact discrete form of eq. (13), x[k+1] = Phi x[k] + Gamma i[k], with
the load held still (phi_L = 0): the controller reads x[k], returns i[k], and nothing else
stands between them. The reference for the linear cases is python-control's response of
the same design (feedforward model + PI state feedback on the error + plant) interconnected
as one discrete state-space system.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from server.control.design import SeaDesign, design_sea_controller, zoh
from server.control.pid import PidGains, PidTorqueController
from server.control.sea_controller import SeaTorqueController
from server.control.sea_model import SeaModel

FloatArray = NDArray[np.float64]

MODELS = {
    "ankle": SeaModel.ankle(AnkleProsthesisParams()),
    "bowden": SeaModel.bowden(BowdenActuatorParams()),
}
SMALL_STEP = {"ankle": 10.0, "bowden": 50.0}
"""Desired steps (Nm, N) well inside the feedforward current limit."""


@pytest.fixture(scope="module", params=sorted(MODELS))
def design(request: pytest.FixtureRequest) -> SeaDesign:
    return design_sea_controller(MODELS[str(request.param)])


def _controller(design: SeaDesign, compensates_load_motion: bool = False) -> SeaTorqueController:
    """As the stack builds them: the ankle's load angle is measured, the cable's is not."""
    return SeaTorqueController(
        design,
        uses_load_angle=design.model.name == "ankle",
        compensates_load_motion=compensates_load_motion,
    )


def tick(
    controller: SeaTorqueController, desired: float, measured: float, velocity: float, load: float
) -> float:
    """One step with the load, if it moves at all, momentarily at rest."""
    return controller.step(desired, measured, velocity, load, 0.0, 0.0)


@dataclass
class LinearPlant:
    """Eq. (13) discretised exactly (ZOH) with the load fixed; an optional input disturbance."""

    Phi: FloatArray
    Gamma: FloatArray
    state: FloatArray

    @classmethod
    def of(cls, model: SeaModel, period_s: float) -> LinearPlant:
        A, b, _ = model.state_space()
        Phi, Gamma = zoh(A, b, period_s)
        return cls(Phi, Gamma[:, 0], np.zeros(2))

    @property
    def output(self) -> float:
        return float(self.state[0])

    @property
    def velocity(self) -> float:
        return float(self.state[1])

    def step(self, current_A: float) -> None:
        self.state = self.Phi @ self.state + self.Gamma * current_A


@dataclass
class Run:
    output: FloatArray
    """M[k], read before tick k."""
    current_A: FloatArray
    feedforward_A: FloatArray
    feedback_A: FloatArray
    command_A: FloatArray
    integrator: FloatArray


def run_loop(
    controller: SeaTorqueController,
    plant: LinearPlant,
    desired: Sequence[float],
    disturbance_A: Sequence[float] | None = None,
) -> Run:
    n = len(desired)
    rows = np.zeros((6, n))
    for k in range(n):
        rows[0, k] = plant.output
        i = tick(controller, desired[k], plant.output, plant.velocity, 0.0)
        rows[1:, k] = (
            i,
            controller.current_feedforward_A,
            controller.current_feedback_A,
            controller.current_command_A,
            controller.integrator,
        )
        plant.step(i + (disturbance_A[k] if disturbance_A is not None else 0.0))
    return Run(*rows)


def python_control_loop(design: SeaDesign, plant_model: SeaModel) -> control.StateSpace:
    """The same control structure as one discrete system: inputs M_des and a current disturbance.

    Feedforward, eq. (14) + (16) (in the output coordinates of eq. (13), which with phi_L = 0
    is the same model): x_FF[k+1] = (Phi + Gamma k_FF^T) x_FF + Gamma f M_des, i_FF = f M_des
    + k_FF^T x_FF. PI state feedback on the error, eq. (17)-(19): x_I[k+1] = x_I + T (M_FF - M),
    i_R = ke0 (M - M_FF) + ke1 (phi' - phi'_FF) + K_i x_I.
    """
    T = design.period_s
    A, b, _ = design.model.state_space()
    nominal = control.c2d(control.ss(A, b, np.eye(2), np.zeros((2, 1))), T, "zoh")
    kff = np.array([design.feedforward_gain])
    f = design.prefilter
    feedforward = control.ss(
        nominal.A + nominal.B @ kff,
        nominal.B * f,
        np.vstack([np.eye(2), kff]),
        [[0.0], [0.0], [f]],
        T,
        inputs=["M_des"],
        outputs=["M_ff", "v_ff", "i_ff"],
        name="feedforward",
    )
    ke0, ke1, ki = design.feedback_gain
    pisf = control.ss(
        [[1.0]],
        [[T, 0.0, -T, 0.0]],
        [[ki]],
        [[-ke0, -ke1, ke0, ke1]],
        T,
        inputs=["M_ff", "v_ff", "M", "v"],
        outputs=["i_r"],
        name="pisf",
    )
    Ap, bp, _ = plant_model.state_space()
    true = control.c2d(control.ss(Ap, bp, np.eye(2), np.zeros((2, 1))), T, "zoh")
    plant = control.ss(
        true.A, true.B, true.C, true.D, T, inputs=["i"], outputs=["M", "v"], name="plant"
    )
    total = control.summing_junction(inputs=["i_ff", "i_r", "i_dist"], output="i", dt=T)
    return control.interconnect(
        [feedforward, pisf, total, plant],
        inplist=["M_des", "i_dist"],
        outlist=["M", "i_ff", "i_r"],
        dt=T,
    )


def _reference_response(
    design: SeaDesign, plant_model: SeaModel, desired: FloatArray, disturbance_A: FloatArray
) -> FloatArray:
    loop = python_control_loop(design, plant_model)
    t = np.arange(len(desired)) * design.period_s
    response = control.forced_response(loop, t, np.vstack([desired, disturbance_A]))
    return np.asarray(response.outputs, dtype=np.float64)


def _assert_same_trajectory(ours: FloatArray, theirs: FloatArray) -> None:
    scale = float(np.max(np.abs(theirs)))
    assert scale > 0.0
    assert float(np.max(np.abs(ours - theirs))) <= 1e-9 * scale


# --- (a) the controller is the design: agreement with python-control -------------------


def test_step_response_matches_python_control(design: SeaDesign) -> None:
    n = 1500
    step = SMALL_STEP[design.model.name]
    desired = np.full(n, step)
    plant = LinearPlant.of(design.model, design.period_s)
    run = run_loop(_controller(design), plant, desired.tolist())
    assert np.all(run.command_A == run.current_A)  # linear: nothing saturated
    assert np.max(np.abs(run.feedforward_A)) < design.feedforward_current_limit_A
    reference = _reference_response(design, design.model, desired, np.zeros(n))
    _assert_same_trajectory(run.output, reference[0])
    _assert_same_trajectory(run.feedforward_A, reference[1])


def test_nominal_plant_follows_the_feedforward_model(design: SeaDesign) -> None:
    n = 1500
    step = SMALL_STEP[design.model.name]
    run = run_loop(_controller(design), LinearPlant.of(design.model, design.period_s), [step] * n)
    # the feedback has nothing to correct: all of the current is feedforward
    assert float(np.max(np.abs(run.feedback_A))) < 1e-9 * float(np.max(np.abs(run.current_A)))
    assert float(np.max(np.abs(run.integrator))) < 1e-9 * step
    # the step is transient (it overshoots a little) and then reached exactly
    assert float(np.max(run.output)) > step
    assert run.output[-1] == pytest.approx(step, rel=1e-9)
    # and at rest the current is the static one, M / c
    assert run.current_A[-1] == pytest.approx(step / design.model.current_gain, rel=1e-9)


def test_disturbance_response_matches_python_control(design: SeaDesign) -> None:
    # an unmeasured current disturbance (e.g. friction) from 0.5 s on: now the PI state
    # feedback and its integrator act, and must act exactly as designed
    n = 3000
    step = SMALL_STEP[design.model.name]
    desired = np.full(n, step)
    disturbance = np.where(np.arange(n) >= 500, -0.2, 0.0)
    run = run_loop(
        _controller(design),
        LinearPlant.of(design.model, design.period_s),
        desired.tolist(),
        disturbance.tolist(),
    )
    assert np.all(run.command_A == run.current_A)
    reference = _reference_response(design, design.model, desired, disturbance)
    _assert_same_trajectory(run.output, reference[0])
    _assert_same_trajectory(run.feedback_A, reference[2])
    assert float(np.max(np.abs(run.feedback_A))) > 0.1  # the feedback did work
    # the integrator has taken over the disturbance: no steady-state error
    assert run.output[-1] == pytest.approx(step, rel=1e-6)
    assert run.feedback_A[-1] == pytest.approx(0.2, rel=1e-4)


# --- (b) model mismatch -----------------------------------------------------------------


def _mismatched(model: SeaModel, current_gain_factor: float = 1.0) -> SeaModel:
    return dataclasses.replace(
        model,
        inertia=1.3 * model.inertia,
        stiffness=1.3 * model.stiffness,
        current_gain=current_gain_factor * model.current_gain,
    )


def test_mismatched_plant_reaches_the_desired_value(design: SeaDesign) -> None:
    n = 3000
    step = SMALL_STEP[design.model.name]
    plant_model = _mismatched(design.model)
    run = run_loop(_controller(design), LinearPlant.of(plant_model, design.period_s), [step] * n)
    reference = _reference_response(design, plant_model, np.full(n, step), np.zeros(n))
    _assert_same_trajectory(run.output, reference[0])
    assert float(np.max(np.abs(run.feedback_A))) > 1e-3  # the model no longer fits
    assert run.output[-1] == pytest.approx(step, rel=1e-6)


def _without_integrator(design: SeaDesign) -> SeaDesign:
    ke0, ke1, _ = design.feedback_gain
    # K_i tiny but not zero: the anti-windup divides by it (and is idle without saturation)
    return dataclasses.replace(design, feedback_gain=(ke0, ke1, 1e-12))


def test_integrator_removes_the_error_of_a_wrong_torque_constant(design: SeaDesign) -> None:
    # J and k alone do not change the static gain c of eq. (13); a motor 20 % weaker
    # than the model does, and only the integrator can make up for it
    n = 3000
    step = SMALL_STEP[design.model.name]
    plant_model = _mismatched(design.model, current_gain_factor=0.8)

    def final_output(d: SeaDesign) -> float:
        plant = LinearPlant.of(plant_model, d.period_s)
        return float(run_loop(_controller(d), plant, [step] * n).output[-1])

    assert final_output(design) == pytest.approx(step, rel=1e-6)
    assert abs(final_output(_without_integrator(design)) - step) > 0.05 * step


# --- (c) saturation and anti-windup -----------------------------------------------------


def _without_antiwindup(design: SeaDesign) -> SeaDesign:
    return dataclasses.replace(design, antiwindup_time_constant_s=1e12)


def _saturating_run(d: SeaDesign, plant_model: SeaModel, hold: float) -> Run:
    """1 s of an unreachable demand, then 3 s of `hold`."""
    huge = 10.0 * d.model.current_gain * d.model.current_limit_A
    desired = [huge] * 1000 + [hold] * 3000
    return run_loop(_controller(d), LinearPlant.of(plant_model, d.period_s), desired)


def _settling_time_s(run: Run, start: int, target: float, period_s: float) -> float:
    outside = np.nonzero(np.abs(run.output[start:] - target) > 0.02 * abs(target))[0]
    return 0.0 if outside.size == 0 else float(outside[-1] + 1) * period_s


@pytest.mark.parametrize("demand_factor", [2.0, 1e3, 1e9])
def test_currents_stay_within_their_limits(design: SeaDesign, demand_factor: float) -> None:
    # a motor weaker than the model makes the feedback ask for more than the drive has
    weak = dataclasses.replace(design.model, current_gain=0.5 * design.model.current_gain)
    huge = demand_factor * design.model.current_gain * design.model.current_limit_A
    desired = [huge] * 500 + [-huge] * 500 + [0.0] * 200
    run = run_loop(_controller(design), LinearPlant.of(weak, design.period_s), desired)
    assert float(np.max(np.abs(run.current_A))) <= design.current_limit_A
    assert float(np.max(np.abs(run.feedforward_A))) <= design.feedforward_current_limit_A
    # both clamps were exercised, in both directions
    assert float(np.max(run.current_A)) == design.current_limit_A
    assert float(np.min(run.current_A)) == -design.current_limit_A
    assert float(np.max(run.feedforward_A)) == design.feedforward_current_limit_A
    assert float(np.min(run.feedforward_A)) == -design.feedforward_current_limit_A
    assert float(np.max(np.abs(run.command_A))) > design.current_limit_A


def test_antiwindup_bounds_the_integrator_and_speeds_recovery(design: SeaDesign) -> None:
    # a motor half as strong as the model cannot follow the saturated feedforward model,
    # so the total current saturates for the whole second and the integrator would wind up
    weak = dataclasses.replace(design.model, current_gain=0.5 * design.model.current_gain)
    hold = 5.0 * SMALL_STEP[design.model.name]
    with_aw = _saturating_run(design, weak, hold)
    without_aw = _saturating_run(_without_antiwindup(design), weak, hold)
    for run in (with_aw, without_aw):
        assert float(np.max(np.abs(run.current_A))) <= design.current_limit_A
        assert np.count_nonzero(run.current_A[:1000] == design.current_limit_A) > 900
    ki = design.integral_gain
    limit = design.current_limit_A
    bounded = ki * float(np.max(np.abs(with_aw.integrator)))
    wound = ki * float(np.max(np.abs(without_aw.integrator)))
    assert bounded < limit  # the integral current stays of the order of the limit
    assert wound > 2.0 * limit  # without anti-windup it runs far past anything usable
    # after the demand drops, both settle on the target, the anti-windup one much sooner
    fast = _settling_time_s(with_aw, 1000, hold, design.period_s)
    slow = _settling_time_s(without_aw, 1000, hold, design.period_s)
    assert fast < 0.6
    assert slow > 2.0 * fast
    assert with_aw.output[-1] == pytest.approx(hold, rel=1e-3)


# --- (d) the output is always a current the drive can take -----------------------------

finite = st.floats(min_value=-1e200, max_value=1e200, allow_nan=False)
"""Beyond ~1e300 products overflow; that range has its own test below."""
tick_inputs = st.lists(st.tuples(*[finite] * 6), min_size=1, max_size=60)
"""desired, measured output, measured velocity, load position, velocity, acceleration."""

Inputs = tuple[float, float, float, float, float, float]
AnyController = SeaTorqueController | PidTorqueController


def _sea(name: str, uses_load_angle: bool, compensates: bool) -> Callable[[], AnyController]:
    return lambda: SeaTorqueController(
        design_sea_controller(MODELS[name]), uses_load_angle, compensates
    )


def _pid(name: str) -> Callable[[], AnyController]:
    return lambda: PidTorqueController(PidGains.for_model(MODELS[name], 0.001))


CONTROLLERS: dict[str, Callable[[], AnyController]] = {
    "sea-ankle": _sea("ankle", uses_load_angle=True, compensates=False),
    "sea-ankle-compensated": _sea("ankle", uses_load_angle=True, compensates=True),
    "sea-bowden": _sea("bowden", uses_load_angle=False, compensates=False),
    "pid-ankle": _pid("ankle"),
    "pid-bowden": _pid("bowden"),
}


def _limit(controller: AnyController) -> float:
    if isinstance(controller, SeaTorqueController):
        return controller.design.current_limit_A
    return controller.gains.current_limit_A


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
@settings(max_examples=200, deadline=None)
@given(ticks=tick_inputs)
def test_current_never_exceeds_the_limit(name: str, ticks: list[Inputs]) -> None:
    controller = CONTROLLERS[name]()
    limit = _limit(controller)
    for inputs in ticks:
        current = controller.step(*inputs)
        assert abs(current) <= limit, (inputs, current)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_current_stays_finite_for_inputs_near_the_float_range(name: str) -> None:
    controller = CONTROLLERS[name]()
    limit = _limit(controller)
    big = 1e307
    ticks: list[Inputs] = [
        (big, -big, big, 0.0, 0.0, 0.0),
        (-big, big, -big, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ]
    for inputs in ticks:
        current = controller.step(*inputs)
        assert abs(current) <= limit, current


# --- (e) bumpless start -----------------------------------------------------------------


@pytest.mark.parametrize("held", [-40.0, 0.0, 30.0, 120.0])
def test_reset_starts_bumplessly_from_a_held_torque(design: SeaDesign, held: float) -> None:
    # Nm for the ankle (dorsiflexion torque included); N for the cable, which only pulls
    m0 = held if design.model.name == "ankle" else 10.0 * abs(held)
    load = 0.1 if design.model.name == "ankle" else 0.0
    controller = _controller(design)
    tick(controller, 3.0 * m0 + 50.0, 0.0, 1.0, 0.0)  # leave some state behind first
    controller.reset(m0, 0.0, load)
    static = m0 / design.model.current_gain
    for _ in range(50):
        current = tick(controller, m0, m0, 0.0, load)
        assert current == pytest.approx(static, rel=1e-9, abs=1e-9)
    assert controller.model_output == pytest.approx(m0, rel=1e-9, abs=1e-9)
    assert controller.integrator == pytest.approx(0.0, abs=1e-9)


def test_reset_follows_the_measured_load_angle_of_the_ankle() -> None:
    # with phi_L fed to the model, a held torque at any ankle angle is an equilibrium
    design = design_sea_controller(MODELS["ankle"])
    m0 = 60.0
    for load in (-0.3, 0.0, 0.25):
        controller = _controller(design)
        controller.reset(m0, 0.0, load)
        current = tick(controller, m0, m0, 0.0, load)
        assert current == pytest.approx(m0 / design.model.current_gain, rel=1e-9)
        assert controller.model_position == pytest.approx(load + m0 / design.model.stiffness)


def test_start_without_reset_is_not_bumpless(design: SeaDesign) -> None:
    # the reason reset() exists: a fresh controller believes the actuator is unloaded
    m0 = 100.0 if design.model.name == "ankle" else 500.0
    controller = _controller(design)
    current = tick(controller, m0, m0, 0.0, 0.0)
    assert not math.isclose(current, m0 / design.model.current_gain, rel_tol=0.1)


# --- load-motion compensation (an extension of the paper) -------------------------------


def test_compensation_with_the_load_at_rest_is_the_papers_law() -> None:
    design = design_sea_controller(MODELS["ankle"])
    n = 1500
    desired = [SMALL_STEP["ankle"]] * n
    plain = run_loop(_controller(design), LinearPlant.of(design.model, design.period_s), desired)
    compensated = run_loop(
        _controller(design, compensates_load_motion=True),
        LinearPlant.of(design.model, design.period_s),
        desired,
    )
    np.testing.assert_array_equal(compensated.current_A, plain.current_A)


def test_compensation_needs_the_measured_load() -> None:
    design = design_sea_controller(MODELS["bowden"])
    with pytest.raises(ValueError, match="load"):
        SeaTorqueController(design, uses_load_angle=False, compensates_load_motion=True)
