"""The hip test robot under independent-joint sliding-mode control (sec. 5-6, Richter et al.).

The block by itself with fixed inputs, the references against the normative curves, the
closed loop in the air and landed on the belt, and `biartic simulate --rig-type testrobot`.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from biartic.cli import main
from drivers import backends
from server.normative import normative_curves
from server.testrobot import simulate
from server.testrobot import trajectory as references
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)

GAINS = SlidingModeGains()
METRIC_KEYS = {
    "hip_vertical_rmse_mm",
    "hip_vertical_rmse_mm_stance",
    "thigh_angle_rmse_deg",
    "thigh_angle_rmse_deg_stance",
    "knee_angle_min_deg",
    "knee_angle_max_deg",
    "ground_force_peak_N",
    "vertical_voltage_max_V",
    "rotary_voltage_max_V",
    "realtime_factor",
}


def inputs(**changes: float) -> SlidingModeInputs:
    base = SlidingModeInputs(0.05, 0.1, 2.0, 1.4, -1.0, 5.0, 0.05, 0.1, 1.4, -1.0)
    return dataclasses.replace(base, **changes)


def test_on_the_reference_the_law_is_the_feedforward_of_eq_23() -> None:
    out = SlidingModeController(GAINS).step(inputs(), 1e-3)
    assert out.vertical_surface_m_per_s == 0.0
    assert out.rotary_surface_rad_per_s == 0.0
    # J/k (theta_d'' + lambda theta_d' + (b/J - lambda) theta'), theta' = theta_d'
    assert out.vertical_V == pytest.approx(GAINS.vertical_mass_kg / 482.0 * 2.0)
    assert out.rotary_V == pytest.approx((1.5 * 5.0 + 9.75 * -1.0) / 15.0)


def test_inside_the_boundary_layer_the_switching_term_is_linear_and_saturates_outside() -> None:
    controller = SlidingModeController(GAINS)
    on = controller.step(inputs(), 1e-3).vertical_V
    per_V = GAINS.vertical_mass_kg / 482.0 * GAINS.vertical_eta_m_per_s2
    layer_m = GAINS.vertical_boundary_layer_m_per_s / GAINS.vertical_lambda_per_s
    for fraction in (-0.5, 0.25, 0.9):
        low = controller.step(inputs(q1_m=0.05 - fraction * layer_m), 1e-3)
        assert low.vertical_surface_m_per_s == pytest.approx(
            fraction * GAINS.vertical_boundary_layer_m_per_s
        )
        assert low.vertical_V - on == pytest.approx(fraction * per_V)
    # beyond the layer, eta sign(s): a 3 Phi error gives what 1.5 Phi gives, plus the
    # rate term only through theta' (unchanged here)
    far = controller.step(inputs(q1_m=0.05 - 3.0 * layer_m), 1e-3).vertical_V
    near = controller.step(inputs(q1_m=0.05 - 1.5 * layer_m), 1e-3).vertical_V
    assert far == pytest.approx(near) == pytest.approx(on + per_V)


def test_voltages_are_held_to_the_amplifiers_ranges_and_reset_forgets() -> None:
    controller = SlidingModeController(GAINS)
    out = controller.step(
        inputs(
            q1_reference_acceleration_m_per_s2=500.0, q2_reference_acceleration_rad_per_s2=500.0
        ),
        1e-3,
    )
    assert (out.vertical_V, out.rotary_V) == (8.0, 10.0)
    out = controller.step(
        inputs(
            q1_reference_acceleration_m_per_s2=-500.0, q2_reference_acceleration_rad_per_s2=-500.0
        ),
        1e-3,
    )
    assert (out.vertical_V, out.rotary_V) == (-8.0, -10.0)
    assert controller.last == out
    controller.reset()
    assert controller.last is None


def test_the_thigh_reference_is_the_normative_thigh_and_derivatives_agree() -> None:
    trajectory = references.TestRobotTrajectory(1.0, 0.425, 0.527, 1.0, 0.03)
    curves = normative_curves(1.0, 1000)
    times_s = np.arange(1000) / 1000 * curves.stride_time_s
    ref = trajectory.arrays(times_s)
    assert ref.q2_rad == pytest.approx(math.pi / 2 - curves.thigh_angle_rad, abs=1e-9)
    # periodic, smooth: central differences match the analytic derivatives
    dt = 1e-5
    later, earlier = trajectory.arrays(times_s + dt), trajectory.arrays(times_s - dt)
    for position, rate, acceleration in (
        ("q1_m", "q1_rate_m_per_s", "q1_acceleration_m_per_s2"),
        ("q2_rad", "q2_rate_rad_per_s", "q2_acceleration_rad_per_s2"),
    ):
        numeric = (getattr(later, position) - getattr(earlier, position)) / (2 * dt)
        assert numeric == pytest.approx(getattr(ref, rate), abs=1e-4)
        numeric = (getattr(later, rate) - getattr(earlier, rate)) / (2 * dt)
        assert numeric == pytest.approx(getattr(ref, acceleration), abs=1e-3)
    after = trajectory.arrays(times_s + curves.stride_time_s)
    assert after.q1_m == pytest.approx(ref.q1_m, abs=1e-12)
    # the hip rises and falls by some 5 cm over a stride, twice (one per support leg)
    excursion_mm = 1000 * (ref.q1_m.max() - ref.q1_m.min())
    assert 30.0 < excursion_mm < 70.0


def test_the_knee_extension_stop_stops_the_knee_at_zero() -> None:
    params = dataclasses.replace(
        backends.TestRobotParams(), knee_extension_stop=True, standoff_m=10.0
    )
    plant = backends.TestRobotModel(params)
    state = backends.RobotState(0.0, math.pi / 2, 0.3, 0.0, 0.0, -4.0)
    knees = []
    for _ in range(500):
        state = plant.step(state, (-0.655, 0.0), 1e-3)
        knees.append(state.q3_rad)
    assert min(knees) == 0.0
    free = backends.TestRobotModel(dataclasses.replace(params, knee_extension_stop=False))
    state = backends.RobotState(0.0, math.pi / 2, 0.3, 0.0, 0.0, -4.0)
    for _ in range(200):
        state = free.step(state, (-0.655, 0.0), 1e-3)
    assert state.q3_rad < -0.1  # without it the shank swings through


@pytest.fixture(scope="module")
def in_the_air() -> simulate.TestRobotResult:
    return simulate.run_testrobot(
        simulate.TestRobotConfig(speed_m_s=1.0, duration_s=10.0, force_peak_N=0.0)
    )


@pytest.fixture(scope="module")
def landed() -> simulate.TestRobotResult:
    return simulate.run_testrobot(
        simulate.TestRobotConfig(speed_m_s=1.0, duration_s=25.0, force_peak_N=450.0)
    )


def test_in_the_air_both_stages_track_their_profiles(in_the_air: simulate.TestRobotResult) -> None:
    m = in_the_air.metrics
    assert m.ground_force_peak_N == 0.0
    assert m.hip_vertical_rmse_mm_stance is None
    assert m.thigh_angle_rmse_deg_stance is None
    assert m.hip_vertical_rmse_mm < 1.0
    assert m.thigh_angle_rmse_deg < 0.5
    assert m.knee_angle_max_deg > 10.0  # the passive knee swings


def test_landed_the_force_peak_reaches_the_target_within_the_limits(
    landed: simulate.TestRobotResult,
) -> None:
    m = landed.metrics
    assert m.ground_force_peak_N == pytest.approx(450.0, rel=0.10)
    assert m.hip_vertical_rmse_mm_stance is not None
    assert m.thigh_angle_rmse_deg_stance is not None
    assert m.knee_angle_min_deg >= 0.0
    assert m.knee_angle_max_deg <= 65.0
    # strictly inside: the amplifiers are never driven into their limits
    assert m.vertical_voltage_max_V < 8.0
    assert m.rotary_voltage_max_V < 10.0
    assert m.final_bias_mm > 0.0  # the operator lowered the carriage to land


def test_cli_json_has_the_metrics_and_the_config(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", "--rig-type", "testrobot", "--duration", "2", "--force-peak", "0"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= METRIC_KEYS | {"config"}
    assert out["config"]["rig_type"] == "testrobot"
    assert out["config"]["force_peak_N"] == 0.0
    assert out["config"]["duration_s"] == 2.0
    assert out["hip_vertical_rmse_mm_stance"] is None


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--rig-type", "testrobot", "--force-peak", "-10"], "--force-peak: -10"),
        (["--rig-type", "robot"], "--rig-type: invalid choice: 'robot'"),
        (["--rig-type", "testrobot", "--speed", "5"], "--speed: 5"),
        (["--force-peak", "450"], "--force-peak: only with --rig-type testrobot"),
        (["--rig-type", "testrobot", "--kappa", "0.5"], "--kappa: not with --rig-type testrobot"),
        (["--rig-type", "testrobot", "--mismatch", "0.2"], "--mismatch: not with --rig-type"),
    ],
)
def test_cli_bad_arguments_exit_2_naming_the_problem(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", *argv]) == 2
    assert named in capsys.readouterr().err
