"""Sec. 4 of Richter et al. 2014 on the simulated test robot: each experiment recovers its
parameter from a robot perturbed away from Table 1, and each fit refuses data it cannot
fit (docs/testrobot.md, "Identification (sec. 4)").

The experiments run once per module on a seeded robot; the refusals use small synthetic
series, so they need no simulation. `chain` is imported whole, so that pytest does not
take TestRobotIdentification for a test class.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from biartic.cli import main
from biartic.commands.identify_testrobot import known_constants
from drivers.sim.testrobot import params as robot_params
from identification.errors import IdentificationError
from identification.testrobot import chain, damper, free_fall, pendulum, static_gain, swept_sine
from identification.testrobot.report import PARAMETERS, Parameter, report_rows
from server.testrobot import identify_experiments as experiments

SEED = 11
TABLE1 = robot_params.TestRobotParams()
PERIOD_s = 0.001


@pytest.fixture(scope="module")
def truth() -> robot_params.TestRobotParams:
    return experiments.perturbed_params(SEED)


@pytest.fixture(scope="module")
def recordings(truth: robot_params.TestRobotParams) -> experiments.Recordings:
    return experiments.run_experiments(truth, SEED)


@pytest.fixture(scope="module")
def identified(
    truth: robot_params.TestRobotParams, recordings: experiments.Recordings
) -> chain.TestRobotIdentification:
    return chain.identify_testrobot(recordings, known_constants(truth))


def test_the_perturbed_robot_differs_from_table_1_and_keeps_its_foot() -> None:
    a, b = experiments.perturbed_params(SEED), experiments.perturbed_params(SEED + 1)
    for name in experiments.IDENTIFIED_FIELDS:
        ratio = getattr(a, name) / getattr(TABLE1, name)
        assert 0.9 <= ratio <= 1.1
        assert ratio != 1.0
        assert getattr(a, name) != getattr(b, name)
    assert a == experiments.perturbed_params(SEED)  # seeded
    assert a.shank_com_m + a.load_cell_x_m == pytest.approx(a.shank_length_m)
    assert a.thigh_mass_kg == TABLE1.thigh_mass_kg  # weighed, not identified


@pytest.mark.parametrize("parameter", PARAMETERS, ids=lambda p: p.field)
def test_each_experiment_recovers_the_truth_not_table_1(
    parameter: Parameter,
    truth: robot_params.TestRobotParams,
    identified: chain.TestRobotIdentification,
) -> None:
    found = identified.values()[parameter.field]
    true = getattr(truth, parameter.field)
    nominal = getattr(TABLE1, parameter.field)
    assert found == pytest.approx(true, rel=parameter.tolerance)
    # where the truth lies far enough from Table 1, the fit must be nearer the truth
    if abs(true / nominal - 1.0) > 2.0 * parameter.tolerance:
        assert abs(found - true) < abs(found - nominal)


def test_the_stage_alone_comes_out_near_eq_21(identified: chain.TestRobotIdentification) -> None:
    """G_2(s) = 1 / (0.1 s + 0.65) for Table 1; the perturbed robot's within 10 % of it."""
    inertia, damping = identified.stage_transfer_function
    assert inertia == pytest.approx(0.1, rel=0.2)
    assert damping == pytest.approx(0.65, rel=0.2)


def test_the_report_marks_every_row_within_tolerance(
    truth: robot_params.TestRobotParams, identified: chain.TestRobotIdentification
) -> None:
    table1 = {p.field: float(getattr(TABLE1, p.field)) for p in PARAMETERS}
    exact = {p.field: float(getattr(truth, p.field)) for p in PARAMETERS}
    rows = report_rows(identified, table1, exact)
    assert [r.parameter.field for r in rows] == [p.field for p in PARAMETERS]
    assert all(r.within_tolerance for r in rows)
    wrong = report_rows(identified, table1, {k: 2.0 * v for k, v in exact.items()})
    assert not any(r.within_tolerance for r in wrong)


def test_the_free_fall_falls_at_the_acceleration_of_eq_20(
    truth: robot_params.TestRobotParams, recordings: experiments.Recordings
) -> None:
    for fall in recordings.falls:
        m = truth.vertical_mass_kg + truth.thigh_mass_kg + truth.shank_mass_kg
        m += fall.added_mass_kg
        expected = (m * truth.gravity_m_per_s2 - truth.guide_friction_N) / (
            m + truth.ballscrew_reflected_mass_kg
        )
        acc, _ = free_fall.fall_acceleration_m_per_s2(fall.t_s, fall.q1_m)
        assert acc == pytest.approx(expected, rel=1e-3)
        # the encoder reads whole counts of 3.175 um
        counts = fall.q1_m / (truth.ballscrew_lead_m_per_rev / experiments.COUNTS_PER_REV)
        assert np.allclose(counts, np.round(counts), atol=1e-6)


def test_the_command_prints_one_json_object_with_every_parameter(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["identify", "--rig-type", "testrobot", "--json", "--seed", "4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["seed"] == 4
    fields = [p["field"] for p in out["parameters"]]
    assert fields == [p.field for p in PARAMETERS]
    truth = experiments.perturbed_params(4)
    for p in out["parameters"]:
        assert p["truth"] == getattr(truth, p["field"])
        assert p["table1"] == getattr(TABLE1, p["field"])
        assert p["within_tolerance"] is True


@pytest.mark.parametrize(
    "argv",
    [
        ["identify", "--json"],
        ["identify", "--rig-type", "testrobot", "--out", "x.toml"],
        ["identify", "--rig-type", "testrobot", "some.mcap"],
    ],
)
def test_the_command_refuses_options_of_the_other_rig_type(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert "error" in capsys.readouterr().err


# --- refusals: data a fit cannot fit ---------------------------------------------------


def _t(n: int) -> np.ndarray:
    return np.arange(n) * PERIOD_s


def _fall(n: int, acceleration: float = 2.7, added: float = 0.0) -> free_fall.Fall:
    t = _t(n)
    return free_fall.Fall(t, 0.5 * acceleration * t**2, added)


def test_free_fall_refuses_short_nan_flat_and_unseparated_falls() -> None:
    good = [_fall(250), _fall(250, 3.4, 10.0)]
    fit = free_fall.fit_free_fall(good, 53.49, 9.81)
    assert fit.moving_mass_kg > 0.0
    cases = {
        "samples": [_fall(10), good[1]],
        "NaN": [dataclasses.replace(good[0], q1_m=np.full(250, np.nan)), good[1]],
        "flat line": [dataclasses.replace(good[0], q1_m=np.zeros(250)), good[1]],
        "differ by": [good[0], _fall(250, 2.8)],
        "two with different": [good[0]],
        "not a fall": [_fall(250, -1.0), good[1]],
    }
    for expected, falls in cases.items():
        with pytest.raises(IdentificationError, match=expected):
            free_fall.fit_free_fall(falls, 53.49, 9.81)


def test_static_gain_refuses_short_nan_flat_and_still_stages() -> None:
    n = 400
    u = np.linspace(0.0, 1.0, n)
    load = 482.0 * u + 300.0
    moving = np.ones(n, dtype=np.int64)
    assert static_gain.fit_static_gain("g", u, load, moving).gain == pytest.approx(482.0)
    with pytest.raises(IdentificationError, match="samples"):
        static_gain.fit_static_gain("g", u[:5], load[:5], moving[:5])
    with pytest.raises(IdentificationError, match="NaN"):
        static_gain.fit_static_gain("g", u, np.where(u > 0.5, np.nan, load), moving)
    with pytest.raises(IdentificationError, match="flat line"):
        static_gain.fit_static_gain("g", np.full(n, 0.3), load, moving)
    with pytest.raises(IdentificationError, match="moved in 0"):
        static_gain.fit_static_gain("g", u, load, np.zeros(n, dtype=np.int64))
    with pytest.raises(IdentificationError, match="not linear"):
        static_gain.fit_static_gain("g", u, 482.0 * np.sin(20.0 * u) + 500.0 * u, moving)
    with pytest.raises(IdentificationError, match="too short"):
        static_gain.motion_direction("g", _t(100), np.zeros(100), 1e-3)
    with pytest.raises(IdentificationError, match="evenly spaced"):
        static_gain.motion_direction("g", np.r_[_t(999), 5.0], np.zeros(1000), 1e-3)


def _sweep(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rigid pendulum on the stage, integrated finely: J/k 0.2, b/k 0.65, K/k 1.6."""
    t = _t(n)
    u = 0.5 * np.sin(2.0 * math.pi * (0.1 * t + 0.05 * t**2))
    q, w = math.pi / 2, 0.0
    out = np.empty(n)
    for k in range(n):
        out[k] = q
        for _ in range(10):
            a = (u[k] - 0.65 * w + 1.6 * math.cos(q)) / 0.2
            w += a * PERIOD_s / 10
            q += w * PERIOD_s / 10
    return t, u, out


def test_swept_sine_fits_a_rigid_pendulum_and_refuses_short_nan_flat_data() -> None:
    t, u, q = _sweep(12000)
    fit = swept_sine.fit_swept_sine(t, u, q)
    assert fit.inertia_per_gain == pytest.approx(0.2, rel=0.01)
    assert fit.damping_per_gain == pytest.approx(0.65, rel=0.01)
    assert fit.gravity_per_gain == pytest.approx(1.6, rel=0.01)
    with pytest.raises(IdentificationError, match="samples"):
        swept_sine.fit_swept_sine(t[:2000], u[:2000], q[:2000])
    with pytest.raises(IdentificationError, match="NaN"):
        swept_sine.fit_swept_sine(t, u, np.where(t > 3.0, np.nan, q))
    with pytest.raises(IdentificationError, match="flat line"):
        swept_sine.fit_swept_sine(t, u, np.full_like(q, math.pi / 2))
    with pytest.raises(IdentificationError, match="does not describe"):
        swept_sine.fit_swept_sine(t, u, q + 0.05 * np.sin(37.0 * t) ** 3)


def test_pendulum_refuses_short_flat_nan_and_single_swings() -> None:
    t = _t(8000)
    swing = pendulum.Swing(t, 0.1 * np.cos(2.0 * math.pi * t / 1.27), 0.0, 0.0)
    period = pendulum.swing_period(swing.t_s, swing.angle_rad)
    assert period.period_s == pytest.approx(1.27, rel=1e-4)
    assert period.small_swing_period_s == pytest.approx(1.27 / (1.0 + 0.01 / 16.0), rel=1e-4)
    with pytest.raises(IdentificationError, match="zero crossings"):
        pendulum.swing_period(t[:1500], swing.angle_rad[:1500])
    with pytest.raises(IdentificationError, match="flat line"):
        pendulum.swing_period(t, np.zeros_like(t))
    with pytest.raises(IdentificationError, match="NaN"):
        pendulum.swing_period(t, np.where(t > 2.0, np.nan, swing.angle_rad))
    with pytest.raises(IdentificationError, match="two swings"):
        pendulum.fit_pendulum([swing, swing], 2.33, 9.81)


def test_damper_refuses_flat_nan_and_one_way_decays() -> None:
    knee = damper.KneeGeometry(0.30, 0.75, 0.425, 0.029, 0.19, 9.81)
    t = _t(3000)
    extending = 0.6 + 0.4 * np.exp(-3.0 * t)  # never flexes
    with pytest.raises(IdentificationError, match="in flexion"):
        damper.fit_damper([damper.Decay(t, np.full_like(t, 0.97), extending)], knee)
    with pytest.raises(IdentificationError, match="flat line"):
        damper.fit_damper([damper.Decay(t, np.full_like(t, 0.97), np.full_like(t, 0.6))], knee)
    with pytest.raises(IdentificationError, match="NaN"):
        damper.fit_damper(
            [damper.Decay(t, np.full_like(t, 0.97), np.where(t > 1.0, np.nan, extending))], knee
        )
    with pytest.raises(IdentificationError, match="no decay"):
        damper.fit_damper([], knee)
