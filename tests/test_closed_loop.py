"""Closed-loop walks of the control stack against the simulated rig (no bus).

These are the behaviours issue-level acceptance rests on: the tracking targets of the
paper's case, every stride detected once, and the qualitative picture of Fig. 8 of
Zeiss et al. 2020. No timing is asserted here (the real-time factor is measured by
bench/).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.typing import NDArray

from server.simulate import SimulationConfig, SimulationResult, run_simulation
from server.stack import ControllerKind

pytestmark = pytest.mark.slow

PAPER_CASE = SimulationConfig(
    speed_m_s=1.0, kappa=0.3, stiffness_Nm_per_rad_kg=4.0, mass_kg=85.0, duration_s=60.0
)


@pytest.fixture(scope="module")
def paper_case() -> SimulationResult:
    return run_simulation(PAPER_CASE)


def _angles(result: SimulationResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    alpha = np.array([s.ankle_angle_rad for s in result.samples])
    alpha_h = np.array([s.ankle_angle_ref_rad for s in result.samples])
    return alpha, alpha_h


def _n(value: float | int | None) -> float:
    """A metric that must be defined for a walk of several strides."""
    assert value is not None
    return float(value)


def _evaluated(result: SimulationResult) -> NDArray[np.bool_]:
    """Ticks after the first five seconds (start-up and the first strides)."""
    return result.columns.t_s >= 5.0


def test_paper_case_meets_the_tracking_targets(paper_case: SimulationResult) -> None:
    m = paper_case.metrics.summary
    peak = _n(m.ankle_torque_peak_Nm)
    assert 90.0 < peak < 140.0  # about 1.3 Nm/kg for 85 kg at 1 m/s
    assert _n(m.ankle_torque_rmse_Nm) <= 0.05 * peak
    assert _n(m.prosthesis_torque_rmse_Nm) <= 0.03 * peak
    assert _n(m.bowden_force_rmse_N) <= 0.05 * _n(m.bowden_force_peak_N)
    assert _n(m.swing_knee_torque_max_Nm) < 4.0  # as a lab measures it
    assert _n(m.swing_knee_torque_rms_Nm) < 1.6
    truth = paper_case.metrics.truth
    assert truth is not None
    assert _n(truth.swing_knee_torque_true_stance_max_Nm) < 4.0
    assert _n(truth.swing_knee_torque_true_stance_rms_Nm) < 1.6


def test_every_true_stride_is_detected_exactly_once(paper_case: SimulationResult) -> None:
    assert paper_case.metrics.truth is not None
    m = paper_case.metrics.truth.touchdowns
    assert m.true_strides >= 40
    assert paper_case.metrics.summary.detected_touchdowns == m.true_strides
    assert m.missed_touchdowns_vs_true == 0
    assert m.extra_touchdowns_vs_true == 0
    assert _n(m.touchdown_offset_vs_true_ms_sd) <= 10.0


def test_fig8_torque_ramps_through_stance_and_vanishes_in_swing(
    paper_case: SimulationResult,
) -> None:
    c, truth = paper_case.columns, paper_case.truth
    ev = _evaluated(paper_case)
    torque = c.ankle_torque_Nm
    peak = _n(paper_case.metrics.summary.ankle_torque_peak_Nm)

    def mean_between(low: float, high: float) -> float:
        sel = ev & truth.stance & (truth.phase >= low) & (truth.phase < high)
        return float(torque[sel].mean())

    ramp = [mean_between(a, a + 0.1) for a in (0.1, 0.2, 0.3, 0.4)]
    assert all(b > a for a, b in itertools.pairwise(ramp)), ramp
    assert ramp[-1] > 5.0 * max(ramp[0], 1.0)
    swing = ev & ~truth.stance & (truth.phase > 0.72)  # after the push-off transient
    assert abs(float(torque[swing].mean())) < 0.03 * peak
    assert float(np.sqrt(np.mean(torque[swing] ** 2))) < 0.06 * peak


def test_fig8_swing_angle_follows_the_normative_angle(paper_case: SimulationResult) -> None:
    alpha, alpha_h = _angles(paper_case)
    swing = _evaluated(paper_case) & ~paper_case.truth.stance
    error_deg = np.degrees(alpha[swing] - alpha_h[swing])
    assert float(np.sqrt(np.mean(error_deg**2))) < 3.0
    assert np.ptp(np.degrees(alpha[swing])) > 10.0  # it moves, it is not held still


def test_fig8_bowden_errors_are_largest_in_early_stance(paper_case: SimulationResult) -> None:
    """Early stance: the fast dorsiflexion slackens the cable, and the force does not follow
    its (small) demand; at high assistance it does. Relative to the demand, as Fig. 8 shows
    it; in Nm the two are alike since the extensions (docs/control.md)."""
    c, truth = paper_case.columns, paper_case.truth
    ev = _evaluated(paper_case)
    error = c.bowden_force_N - c.bowden_force_des_N
    early = ev & truth.stance & (truth.phase < 0.15) & (c.bowden_force_des_N > 0.0)
    assisting = ev & (
        c.bowden_force_des_N >= 0.5 * _n(paper_case.metrics.summary.bowden_force_peak_N)
    )

    def relative_rms(selected: NDArray[np.bool_]) -> float:
        demand = float(np.sqrt(np.mean(c.bowden_force_des_N[selected] ** 2)))
        return float(np.sqrt(np.mean(error[selected] ** 2))) / demand

    assert relative_rms(early) > 3.0 * relative_rms(assisting)


def test_fig8_less_loading_gives_a_smaller_stance_angle() -> None:
    def mid_stance_deviation_deg(loading_factor: float) -> float:
        config = SimulationConfig(duration_s=20.0, loading_factor=loading_factor)
        result = run_simulation(config)
        alpha, alpha_h = _angles(result)
        truth = result.truth
        sel = _evaluated(result) & truth.stance & (truth.phase > 0.2) & (truth.phase < 0.5)
        return float(np.degrees(np.mean(alpha[sel] - alpha_h[sel])))

    light = mid_stance_deviation_deg(0.7)
    full = mid_stance_deviation_deg(1.0)
    assert light < full - 0.4  # (0.7 - 1) M_H / (k_A + k_ground): about -1 deg mid-stance
    assert light < 0.0


def test_mismatch_degrades_tracking_gracefully(paper_case: SimulationResult) -> None:
    nominal = paper_case.metrics.summary
    result = run_simulation(SimulationConfig(duration_s=30.0, mismatch=0.2, seed=1))
    off = result.metrics.summary
    peak = _n(nominal.ankle_torque_peak_Nm)
    assert _n(off.prosthesis_torque_rmse_Nm) > _n(nominal.prosthesis_torque_rmse_Nm)
    assert _n(off.prosthesis_torque_rmse_Nm) < 0.08 * peak
    assert _n(off.bowden_force_rmse_N) < 0.10 * _n(off.bowden_force_peak_N)
    assert result.metrics.truth is not None
    assert result.metrics.truth.touchdowns.missed_touchdowns_vs_true == 0


def test_paper_exact_controller_tracks_worse_than_the_extensions(
    paper_case: SimulationResult,
) -> None:
    exact = run_simulation(SimulationConfig(duration_s=20.0, paper_exact=True)).metrics.summary
    ours = paper_case.metrics.summary
    assert _n(exact.prosthesis_torque_rmse_Nm) > 3.0 * _n(ours.prosthesis_torque_rmse_Nm)
    assert _n(exact.swing_knee_torque_max_Nm) > _n(ours.swing_knee_torque_max_Nm)


def test_pid_baseline_walks_within_current_limits() -> None:
    result = run_simulation(SimulationConfig(duration_s=15.0, controller=ControllerKind.PID))
    currents = np.array([(s.prosthesis_current_A, s.bowden_current_A) for s in result.samples])
    assert np.all(np.isfinite(currents))
    assert np.abs(currents[:, 0]).max() <= 30.0
    assert np.abs(currents[:, 1]).max() <= 40.0
    summary = result.metrics.summary
    assert _n(summary.ankle_torque_rmse_Nm) < 0.5 * _n(summary.ankle_torque_peak_Nm)


@pytest.mark.parametrize("speed_m_s", [0.8, 1.6])
@pytest.mark.parametrize("kappa", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("mass_kg", [50.0, 120.0])
def test_corners_of_the_operating_range_meet_the_paper_case_targets(
    speed_m_s: float, kappa: float, mass_kg: float
) -> None:
    """The paper case's targets hold across 0.8-1.6 m/s, kappa 0-1 and 50-120 kg, with
    every stride detected and the currents finite and within their limits.

    The swing knee torque target is on the wearer's true swing: the measured swing
    (gait phase >= the normative toe-off) starts up to 70 ms before the true toe-off at
    1.6 m/s, in the last of push-off, where the cable still pulls (docs/control.md)."""
    config = SimulationConfig(speed_m_s=speed_m_s, kappa=kappa, mass_kg=mass_kg, duration_s=15.0)
    result = run_simulation(config)
    m, truth = result.metrics.summary, result.metrics.truth
    assert truth is not None
    assert truth.touchdowns.missed_touchdowns_vs_true == 0
    assert truth.touchdowns.extra_touchdowns_vs_true == 0
    assert _n(truth.touchdowns.touchdown_offset_vs_true_ms_sd) <= 10.0
    currents = np.array([(s.prosthesis_current_A, s.bowden_current_A) for s in result.samples])
    assert np.all(np.isfinite(currents))
    assert np.abs(currents[:, 0]).max() <= 30.0
    assert np.abs(currents[:, 1]).max() <= 40.0
    peak = _n(m.ankle_torque_peak_Nm)
    assert _n(m.ankle_torque_rmse_Nm) <= 0.05 * peak
    assert _n(m.prosthesis_torque_rmse_Nm) <= 0.03 * peak
    if kappa > 0.0:
        assert _n(m.bowden_force_rmse_N) <= 0.05 * _n(m.bowden_force_peak_N)
    assert _n(truth.swing_knee_torque_true_stance_max_Nm) < 4.0
    assert _n(truth.swing_knee_torque_true_stance_rms_Nm) < 1.6
