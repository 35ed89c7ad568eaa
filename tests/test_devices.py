"""Device contract of `drivers.interfaces`, and the simulated rig behind it.

The contract tests take a harness from a factory, so that any implementation of a device
(the simulated ones here, the CAN devices on a virtual bus later) is checked the same way:
add a factory to `DRIVE_FACTORIES`. A harness only adds what a bench would observe from
the outside: the current the power stage really applies, and a way to put the shaft at
an angle and let the drive sample it.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.interfaces import MotorDrive
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.devices import SimulatedAngleEncoder, SimulatedMotorDrive
from drivers.sim.plant import BiarticularPlant, PlantParams
from drivers.sim.rig import SimRigConfig, SimulatedRig
from drivers.sim.wearer import SimulatedWearer
from drivers.sim.wearer_params import WearerParams
from server.normative import GaitCurves, normative_curves

PERIOD_S = 0.001
GAIT_1_2 = normative_curves(1.2)


# --- motor drive contract ---------------------------------------------------------------


@dataclass(frozen=True)
class DriveHarness:
    """One motor drive under test and what a bench sees of it from outside."""

    drive: MotorDrive
    counts_per_rev: int
    current_noise_A: float
    applied_current_A: Callable[[], float]
    """The current the power stage applies now (the emulator's or plant's view)."""
    put_shaft_at: Callable[[float], None]
    """Turn the shaft to an angle (rad) and let the drive sample encoder and current."""


DriveFactory = Callable[[], DriveHarness]


def _simulated_drive(
    current_limit_A: float, counts_per_rev: int, cutoff_Hz: float, noise_A: float
) -> DriveHarness:
    drive = SimulatedMotorDrive(
        current_limit_A, counts_per_rev, cutoff_Hz, noise_A, PERIOD_S, random.Random(7)
    )
    return DriveHarness(
        drive=drive,
        counts_per_rev=counts_per_rev,
        current_noise_A=noise_A,
        applied_current_A=lambda: drive.commanded_current_A,
        put_shaft_at=lambda angle_rad: drive.sample(angle_rad, PERIOD_S, 0),
    )


def simulated_ankle_drive() -> DriveHarness:
    p = AnkleProsthesisParams()
    return _simulated_drive(
        p.current_limit_A,
        p.motor_encoder_counts_per_rev,
        p.velocity_filter_cutoff_Hz,
        p.current_noise_A,
    )


def simulated_bowden_drive() -> DriveHarness:
    p = BowdenActuatorParams()
    return _simulated_drive(
        p.current_limit_A,
        p.motor_encoder_counts_per_rev,
        p.velocity_filter_cutoff_Hz,
        p.current_noise_A,
    )


DRIVE_FACTORIES = [
    pytest.param(simulated_ankle_drive, id="sim-ankle"),
    pytest.param(simulated_bowden_drive, id="sim-bowden"),
]
drive_factories = pytest.mark.parametrize("factory", DRIVE_FACTORIES)


@drive_factories
def test_drive_passes_commands_within_its_limit(factory: DriveFactory) -> None:
    h = factory()
    for current in (0.0, 0.25 * h.drive.current_limit_A, -0.9 * h.drive.current_limit_A):
        h.drive.command_current(current)
        assert h.applied_current_A() == pytest.approx(current, abs=1e-12)


@drive_factories
def test_drive_saturates_commands_at_its_limit(factory: DriveFactory) -> None:
    h = factory()
    limit = h.drive.current_limit_A
    assert limit > 0.0
    for command, applied in ((10.0 * limit, limit), (-10.0 * limit, -limit), (1e300, limit)):
        h.drive.command_current(command)
        assert h.applied_current_A() == applied
    # the measured current is the limited one, within its sensor noise
    h.drive.command_current(5.0 * limit)
    h.put_shaft_at(0.0)
    assert h.drive.read().current_A == pytest.approx(limit, abs=6.0 * h.current_noise_A)


@drive_factories
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_drive_replaces_a_non_finite_command_by_zero(factory: DriveFactory, bad: float) -> None:
    h = factory()
    h.drive.command_current(0.5 * h.drive.current_limit_A)
    h.drive.command_current(bad)
    assert h.applied_current_A() == 0.0


@drive_factories
def test_drive_commands_zero_on_leaving_its_block(factory: DriveFactory) -> None:
    h = factory()
    with h.drive as drive:
        assert drive is h.drive
        drive.command_current(0.5 * h.drive.current_limit_A)
        assert h.applied_current_A() != 0.0
    assert h.applied_current_A() == 0.0


@drive_factories
def test_drive_commands_zero_when_an_exception_ends_its_block(factory: DriveFactory) -> None:
    h = factory()

    def failing_block() -> None:
        with h.drive as drive:
            drive.command_current(-0.5 * h.drive.current_limit_A)
            raise RuntimeError("controller failed")

    with pytest.raises(RuntimeError, match="controller failed"):
        failing_block()
    assert h.applied_current_A() == 0.0


@drive_factories
@given(angle_rad=st.floats(min_value=-200.0, max_value=200.0))
def test_encoder_readings_are_quantised_to_its_counts(
    factory: DriveFactory, angle_rad: float
) -> None:
    h = factory()
    step_rad = 2.0 * math.pi / h.counts_per_rev
    h.put_shaft_at(angle_rad)
    reading = h.drive.read().position_rad
    counts = reading / step_rad
    assert counts == pytest.approx(round(counts), abs=1e-6)
    assert abs(reading - angle_rad) <= 0.5 * step_rad + 1e-9


@drive_factories
def test_encoder_resolves_a_single_count(factory: DriveFactory) -> None:
    h = factory()
    step_rad = 2.0 * math.pi / h.counts_per_rev
    h.put_shaft_at(0.4 * step_rad)
    assert h.drive.read().position_rad == 0.0
    h.put_shaft_at(0.6 * step_rad)
    assert h.drive.read().position_rad == pytest.approx(step_rad, rel=1e-12)


@drive_factories
def test_drive_velocity_follows_a_steady_rotation(factory: DriveFactory) -> None:
    h = factory()
    speed_rad_s = 50.0
    for k in range(200):  # 0.2 s, many filter time constants
        h.put_shaft_at(speed_rad_s * k * PERIOD_S)
    assert h.drive.read().velocity_rad_s == pytest.approx(speed_rad_s, rel=0.05)


@pytest.mark.parametrize(
    "counts_per_rev",
    [AnkleProsthesisParams().ankle_encoder_counts_per_rev, 4096],
)
@given(angle_rad=st.floats(min_value=-math.pi, max_value=math.pi))
def test_joint_encoder_readings_are_quantised_to_its_counts(
    counts_per_rev: int, angle_rad: float
) -> None:
    encoder = SimulatedAngleEncoder(counts_per_rev)
    step_rad = 2.0 * math.pi / counts_per_rev
    encoder.sample(angle_rad, 7)
    assert encoder.read().time_ns == 7
    reading = encoder.read().angle_rad
    assert reading / step_rad == pytest.approx(round(reading / step_rad), abs=1e-6)
    assert abs(reading - angle_rad) <= 0.5 * step_rad + 1e-12


# --- Bowden cable force, eq. (7) --------------------------------------------------------


@given(deflection_m=st.floats(min_value=0.0, max_value=0.1, exclude_min=True))
def test_cable_force_is_the_quadratic_spring_when_taut(deflection_m: float) -> None:
    p = BowdenActuatorParams()
    expected = (
        p.stiffness_quadratic_N_per_m2 * deflection_m**2 + p.stiffness_linear_N_per_m * deflection_m
    )
    assert p.cable_force_N(deflection_m) == pytest.approx(expected, rel=1e-12)
    assert p.cable_force_N(deflection_m) > 0.0


@given(deflection_m=st.floats(min_value=-1.0, max_value=0.0))
def test_cable_force_is_exactly_zero_when_slack(deflection_m: float) -> None:
    assert BowdenActuatorParams().cable_force_N(deflection_m) == 0.0


def test_cable_force_at_known_deflections() -> None:
    p = BowdenActuatorParams()  # a = 124 000 N/m^2, b = 5 400 N/m
    assert p.cable_force_N(0.01) == pytest.approx(12.4 + 54.0, rel=1e-12)
    assert p.cable_force_N(0.03) == pytest.approx(111.6 + 162.0, rel=1e-12)
    assert p.cable_force_N(-0.0) == 0.0


# --- the plant's cable ------------------------------------------------------------------


def _plant() -> BiarticularPlant:
    return BiarticularPlant(
        PlantParams(AnkleProsthesisParams(), BowdenActuatorParams(), WearerParams())
    )


def _deflection_m(plant: BiarticularPlant, knee_rad: float) -> float:
    b = plant.params.bowden
    load_m = b.knee_lever_arm_m * knee_rad - b.ankle_lever_arm_m * plant.alpha_rad
    return b.gear_ratio_m_per_rad * plant.bowden_motor_angle_rad - load_m


def _swing_step(
    plant: BiarticularPlant, bowden_A: float, knee_rad: float, knee_rad_s: float
) -> None:
    plant.step(PERIOD_S, 0.0, bowden_A, False, knee_rad, knee_rad_s, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_cable_shortening_faster_than_the_motor_reels_in_goes_slack() -> None:
    plant = _plant()
    knee_rad, knee_rad_s = 0.3, 6.0  # a fast knee flexion shortens the cable path ~0.36 m/s
    plant.settle(alpha_rad=0.0, knee_angle_rad=knee_rad, cable_slack_m=-0.004)  # pretensioned
    _swing_step(plant, 0.0, knee_rad, 0.0)
    assert plant.bowden_force_N > 10.0
    forces = []
    for _ in range(40):  # 40 ms; the motor pulls in with 1 A, far slower than the knee
        _swing_step(plant, 1.0, knee_rad, knee_rad_s)
        knee_rad += knee_rad_s * PERIOD_S
        forces.append(plant.bowden_force_N)
        # the plant's force is eq. (7) of its own deflection, exactly 0 when slack
        expected = plant.params.bowden.cable_force_N(_deflection_m(plant, knee_rad))
        assert plant.bowden_force_N == pytest.approx(expected, rel=1e-9, abs=0.0)
    assert _deflection_m(plant, knee_rad) < 0.0
    assert forces[-1] == 0.0
    assert forces.count(0.0) > 20


def test_motor_reeling_in_tensions_the_cable() -> None:
    plant = _plant()
    plant.settle(alpha_rad=0.0, knee_angle_rad=0.3, cable_slack_m=0.001)
    for _ in range(100):
        _swing_step(plant, 2.0, 0.3, 0.0)
    assert plant.bowden_force_N > 0.0
    expected = plant.params.bowden.cable_force_N(_deflection_m(plant, 0.3))
    assert plant.bowden_force_N == pytest.approx(expected, rel=1e-12)


# --- the simulated rig ------------------------------------------------------------------


def _rig(gait: GaitCurves = GAIT_1_2, seed: int = 1, slack_m: float = 0.005) -> SimulatedRig:
    config = SimRigConfig(
        wearer=WearerParams(gait_speed_m_s=gait.speed_m_s),
        seed=seed,
        initial_cable_slack_m=slack_m,
    )
    return SimulatedRig(config, gait)


def test_slack_cable_reads_only_noise() -> None:
    # 15 cm of slack: more than knee and ankle ever take up, so the cable never tightens
    rig = _rig(slack_m=0.15)
    noise_N = rig.config.bowden.force_noise_N
    readings = []
    for _ in range(3000):
        rig.advance(PERIOD_S)
        assert rig.plant.bowden_force_N == 0.0
        readings.append(rig.devices.bowden_force_sensor.read().force_N)
    values = np.array(readings)
    assert abs(float(values.mean())) < 4.0 * noise_N / math.sqrt(len(values))
    assert float(values.std()) == pytest.approx(noise_N, rel=0.1)


def test_rig_block_leaves_both_drives_at_zero() -> None:
    with _rig() as rig:
        rig.devices.ankle_drive.command_current(5.0)
        rig.devices.bowden_drive.command_current(-3.0)
        rig.advance(PERIOD_S)
        assert rig.ankle_drive.commanded_current_A == 5.0
    assert rig.ankle_drive.commanded_current_A == 0.0
    assert rig.bowden_drive.commanded_current_A == 0.0


def test_rig_block_leaves_both_drives_at_zero_after_an_exception() -> None:
    rig = _rig()

    def failing_block() -> None:
        with rig:
            rig.devices.ankle_drive.command_current(5.0)
            rig.devices.bowden_drive.command_current(3.0)
            raise RuntimeError("stop")

    with pytest.raises(RuntimeError, match="stop"):
        failing_block()
    assert rig.ankle_drive.commanded_current_A == 0.0
    assert rig.bowden_drive.commanded_current_A == 0.0
    # and what the drives then measure is only their current noise
    rig.advance(PERIOD_S)
    noise_A = rig.config.ankle.current_noise_A
    assert abs(rig.devices.ankle_drive.read().current_A) < 6.0 * noise_A


def test_shank_gyro_sign_convention() -> None:
    # 5 s of walking at 1.2 m/s, motors off: the gyro against the wearer's true phase
    rig = _rig()
    phases, gyro = [], []
    for _ in range(5000):
        rig.advance(PERIOD_S)
        phases.append(rig.wearer.phase)
        gyro.append(rig.devices.shank_imu.read().angular_velocity_rad_s)
    phase, omega = np.array(phases), np.array(gyro)
    toe_off = rig.wearer.toe_off_phase
    stance = (phase > 0.02) & (phase < toe_off - 0.05)
    mid_swing = (phase > 0.75) & (phase < 0.88)
    assert stance.sum() > 2000
    assert mid_swing.sum() > 400
    assert np.all(omega[stance] > 0.0)
    assert np.all(omega[mid_swing] < 0.0)
    upward = np.nonzero((omega[:-1] < 0.0) & (omega[1:] >= 0.0))[0] + 1
    assert len(upward) >= rig.wearer.strides_completed
    # every negative-to-positive crossing is at the end of swing, just before heel strike
    assert np.all(phase[upward] > 0.9)


def _stride_times_s(seed: int, strides: int = 8) -> list[float]:
    wearer = SimulatedWearer(WearerParams(gait_speed_m_s=1.2), GAIT_1_2, seed=seed)
    times = [wearer.stride_time_s]
    while len(times) < strides:
        if wearer.advance(PERIOD_S):
            times.append(wearer.stride_time_s)
    return times


def test_stride_times_vary_with_the_seed_and_repeat_for_the_same_seed() -> None:
    first = _stride_times_s(seed=3)
    assert _stride_times_s(seed=3) == first
    assert _stride_times_s(seed=4) != first
    assert len(set(first)) == len(first)  # stride to stride variation
    cv = WearerParams().stride_time_cv
    for t in first:
        assert abs(t / GAIT_1_2.stride_time_s - 1.0) <= 3.0 * cv + 1e-12


def test_rig_seed_sets_the_wearer() -> None:
    def strides(seed: int) -> list[float]:
        rig = _rig(seed=seed)
        times = [rig.wearer.stride_time_s]
        for _ in range(3000):
            rig.advance(PERIOD_S)
            if rig.wearer.stride_time_s != times[-1]:
                times.append(rig.wearer.stride_time_s)
        return times

    assert strides(5) == strides(5)
    assert strides(5) != strides(6)
