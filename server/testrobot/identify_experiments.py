"""The identification experiments of Richter et al. 2014 sec. 4, run on the simulated robot.

Each experiment sets up the pose and the fixture the paper's needs, drives the plant at
1 kHz with a voltage program and records what the hardware would read: the encoders as
integer counts (4000 a revolution: 1000 lines in quadrature on the ballscrew motor, on
the rotary motor before its 80:1 gear, and at the knee), converted to SI units, and the
foot's load cell with noise from a seeded generator. The fits are in
identification/testrobot; docs/testrobot.md, "Identification (sec. 4)", says where a
simulated experiment differs from the paper's.

- free fall (sec. 4.2, eq. 20): amplifier off, the leg hanging straight, the carriage
  released from rest, once bare and once with a known weight bolted to it;
- vertical static gain (sec. 4.2): the straight leg on the stopped belt, u1 a staircase
  up and down; the load cell reads k_1 u_1 plus the weight, less or plus the friction;
- rotary static gain (sec. 4.3): the thigh horizontal, the shank vertical on a stand
  with the load cell, u2 ramped; the force times the thigh's lever is k_2 u_2 plus gravity;
- swept sine (sec. 4.3, eq. 21): the leg hanging, the knee locked (the damper's valves
  closed), a chirp on u2;
- compound pendulum (sec. 4.4): the damper detached, the thigh held by its servo, the
  shank released from a small angle, bare and with a known weight clamped to it;
- damper decay (sec. 4.4, eq. 9-10): the thigh held forward, the shank released on
  either side of where it hangs, so the knee swings back through flexion and extension.

Dataflow position: true parameters and a seed in -> `run_experiments` -> plain arrays
out (for identification/testrobot, through `biartic identify --rig-type testrobot`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.backends import RobotState, TestRobotModel, TestRobotParams

FloatArray = NDArray[np.float64]

PERIOD_s = 0.001
"""The server's tick: every experiment samples at 1 kHz."""
COUNTS_PER_REV = 4000
"""1000 lines per revolution read in quadrature (sec. 2.2); the knee's encoder is assumed
to have the same resolution at the knee."""
LOAD_CELL_NOISE_N = 1.5
"""Standard deviation of the foot's load cell, as the robot's sensor model has it
(drivers/sim/testrobot/sensors.py)."""
PERTURBATION = 0.10
"""Each identified parameter of the simulated robot differs from Table 1 by a factor in
[1 - 0.1, 1 + 0.1], so a fit that returns Table 1 fails."""
IDENTIFIED_FIELDS = (
    "vertical_mass_kg",
    "guide_friction_N",
    "vertical_gain_N_per_V",
    "rotary_gain_Nm_per_V",
    "rotary_viscous_Nm_s_per_rad",
    "thigh_inertia_kg_m2",
    "shank_inertia_kg_m2",
    "shank_com_m",
    "damper_flexion_N_s_per_m",
    "damper_extension_N_s_per_m",
)
"""What sec. 4 identifies. The rest of Table 1 (m_2, m_3, l_2, l_3, c_2, J_m, i, o_d, r_d,
J / (gamma l)) is weighed, measured or from data sheets, and is taken as known."""

FALL_START_m = -0.09
"""Where the carriage is released: 1 cm below the top of its travel (the upper switch at
-0.1 m, drivers/sim/testrobot/sensors.py), the straight leg's foot 14 cm above the belt."""
FALL_DURATION_s = 0.25
"""8 to 11 cm of fall: the carriage is caught before the foot reaches the belt."""
HOLD_CARRIAGE_m = -0.05
"""Where the carriage is held for the sweep, the pendulum and the decays: the leg clear
of the belt."""
FALL_ADDED_MASS_kg = 10.0
"""The known weight of the second fall, which separates m from f in eq. (20)."""

RAMP_RATE_V_per_s = 0.2
"""The rotary static test's ramp: slow enough that inertia and b_r stay below 0.1 %."""
VERTICAL_RAMP_V = (-0.3, 0.5)
"""u1 between these: the belt's force stays between about 80 and 800 N."""
VERTICAL_STEP_V = 0.02
"""9.6 N a step: each hold ends within half of it from the line of its direction."""
VERTICAL_LEGS = 2
VERTICAL_HOLD_s = 0.25
"""Each voltage of the vertical staircase is held this long: the carriage slides for half
a period of its mass on the belt (0.13 s) and the guides hold it. A ramp instead keeps
it slipping and sticking at that period, which biases a line through the force."""
ROTARY_RAMP_V = (0.5, 3.0)
"""u2 between these: 60 to 150 N at the foot, within what the guides' friction holds."""
RAMP_LEGS = 4
ROTARY_STAND_CARRIAGE_m = 0.0
"""The carriage's height for the rotary gain; the stand under the foot is set to it."""

SWEEP_DURATION_s = 40.0
SWEEP_FREQUENCIES_Hz = (0.1, 3.0)
SWEEP_AMPLITUDE_V = 0.5
"""The thigh swings up to 0.3 rad at the lowest frequency."""
KNEE_LOCK_N_s_per_m = 1.0e6
"""The damper with its valves closed: the knee creeps at most a few mrad during the
sweep. Stiffer needs a shorter integration substep."""

SWING_AMPLITUDE_rad = 0.1
SWING_DURATION_s = 12.0
"""About nine periods of 1.27 s."""
PENDULUM_WEIGHT_kg = 2.0
PENDULUM_WEIGHT_RADIUS_m = 0.10
"""The clamped weight, close to the knee: it changes the pendulum's length by 6 cm,
against 4 cm with the same weight at the foot, where it sits near the centre of
percussion."""

DECAY_THIGH_rad = math.pi / 2 - 0.6
"""The thigh held 0.6 rad forward: the shank hangs at q3 = 0.6, clear of both stops."""
DECAY_RELEASES_rad = (1.0, 0.2)
"""Knee angles the shank is released from: above its rest it first extends, below it
first flexes."""
DECAY_DURATION_s = 3.0

THIGH_HOLD_V_per_rad = 2000.0
"""The rotary servo that holds the thigh (the worm gear does not back-drive, the model's
rotary stage does): 30 kNm/rad, so the shank's swing moves the thigh by 0.1 mrad and the
pendulum's period by 0.02 %."""
THIGH_HOLD_V_s_per_rad = 10.0
CARRIAGE_HOLD_V_per_m = 100.0
"""The vertical stage's hold: 48 N per mm, should the guides' friction let go."""


def perturbed_params(seed: int, nominal: TestRobotParams | None = None) -> TestRobotParams:
    """The simulated robot's truth: each of IDENTIFIED_FIELDS scaled by a seeded factor."""
    base = TestRobotParams() if nominal is None else nominal
    rng = np.random.default_rng(seed)
    factors = rng.uniform(1.0 - PERTURBATION, 1.0 + PERTURBATION, len(IDENTIFIED_FIELDS))
    changes: dict[str, Any] = {
        name: float(getattr(base, name)) * float(factor)
        for name, factor in zip(IDENTIFIED_FIELDS, factors, strict=True)
    }
    truth = dataclasses.replace(base, **changes)
    # the foot stays at the end of the shank when its centre of mass moves
    return dataclasses.replace(truth, load_cell_x_m=truth.shank_length_m - truth.shank_com_m)


def nominal_weight_N(p: TestRobotParams) -> float:
    """(m_1 + m_2 + m_3) g of Table 1: what the programs hold before anything is identified."""
    return (p.vertical_mass_kg + p.thigh_mass_kg + p.shank_mass_kg) * p.gravity_m_per_s2


# --- recordings ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FallRecording:
    t_s: FloatArray
    q1_m: FloatArray
    added_mass_kg: float


@dataclass(frozen=True, slots=True)
class RampRecording:
    """A static test: the voltage ramp, the encoders and the foot's load cell."""

    t_s: FloatArray
    voltage_V: FloatArray
    q1_m: FloatArray
    q2_rad: FloatArray
    q3_rad: FloatArray
    force_N: FloatArray


@dataclass(frozen=True, slots=True)
class SweepRecording:
    t_s: FloatArray
    u2_V: FloatArray
    q2_rad: FloatArray
    q3_rad: FloatArray


@dataclass(frozen=True, slots=True)
class SwingRecording:
    """The shank swinging about the knee; the weight at `added_radius_m` from the knee."""

    t_s: FloatArray
    q2_rad: FloatArray
    q3_rad: FloatArray
    added_mass_kg: float
    added_radius_m: float


@dataclass(frozen=True, slots=True)
class Recordings:
    falls: tuple[FallRecording, ...]
    vertical_ramp: RampRecording
    rotary_ramp: RampRecording
    sweep: SweepRecording
    swings: tuple[SwingRecording, ...]
    decays: tuple[SwingRecording, ...]


# --- the sensors ---------------------------------------------------------------------


class Sensors:
    """The encoders (counts, floor of the true position) and the load cell (seeded noise)."""

    def __init__(self, p: TestRobotParams, rng: np.random.Generator) -> None:
        self.q1_quantum_m = p.ballscrew_lead_m_per_rev / COUNTS_PER_REV
        self.q2_quantum_rad = 2.0 * math.pi / (COUNTS_PER_REV * p.rotary_gear_ratio)
        self.q3_quantum_rad = 2.0 * math.pi / COUNTS_PER_REV
        self._rng = rng

    def q1_m(self, state: RobotState) -> float:
        return math.floor(state.q1_m / self.q1_quantum_m) * self.q1_quantum_m

    def q2_rad(self, state: RobotState) -> float:
        return math.floor(state.q2_rad / self.q2_quantum_rad) * self.q2_quantum_rad

    def q3_rad(self, state: RobotState) -> float:
        return math.floor(state.q3_rad / self.q3_quantum_rad) * self.q3_quantum_rad

    def force_noise_N(self, n: int) -> FloatArray:
        """The load cell's noise over n ticks, added to F_GV of sec. 3.4."""
        return self._rng.normal(0.0, LOAD_CELL_NOISE_N, n)


Program = Callable[[int, tuple[float, float, float]], tuple[float, float]]
"""(tick, encoder readings q1, q2, q3) -> (u1, u2): an experiment's voltage program."""


def _run(
    plant: TestRobotModel,
    sensors: Sensors,
    start: RobotState,
    program: Program,
    duration_s: float,
) -> tuple[FloatArray, FloatArray]:
    """Read -> program -> step, tick by tick: t, and rows u1, u2, q1, q2, q3, F."""
    n = round(duration_s / PERIOD_s)
    rows: list[tuple[float, ...]] = []
    state = start
    for k in range(n):
        readings = (sensors.q1_m(state), sensors.q2_rad(state), sensors.q3_rad(state))
        force_N = plant.contact_force_N(state)
        u1, u2 = program(k, readings)
        rows.append((u1, u2, *readings, force_N))
        state = plant.step(state, (u1, u2), PERIOD_s)
    log = np.array(rows).T
    log[5] += sensors.force_noise_N(n)
    return np.arange(n, dtype=np.float64) * PERIOD_s, np.asarray(log, dtype=np.float64)


class _Hold:
    """The carriage's and the thigh's servo holds: feedforward plus P (and D on q2)."""

    def __init__(self, q1_m: float, q2_rad: float, u1_ff_V: float, u2_ff_V: float) -> None:
        self.q1_m, self.q2_rad = q1_m, q2_rad
        self.u1_ff_V, self.u2_ff_V = u1_ff_V, u2_ff_V
        self._last_q2: float | None = None

    def carriage_V(self, q1_m: float) -> float:
        return self.u1_ff_V + CARRIAGE_HOLD_V_per_m * (self.q1_m - q1_m)

    def thigh_V(self, q2_rad: float) -> float:
        rate = 0.0 if self._last_q2 is None else (q2_rad - self._last_q2) / PERIOD_s
        self._last_q2 = q2_rad
        return (
            self.u2_ff_V
            + THIGH_HOLD_V_per_rad * (self.q2_rad - q2_rad)
            - THIGH_HOLD_V_s_per_rad * rate
        )


def _leg_gravity_Nm(p: TestRobotParams, q2_rad: float, q3_rad: float) -> float:
    """g_2(q) of eq. (A.1) with Table 1's masses: the thigh servo's feedforward."""
    a = p.thigh_mass_kg * (p.thigh_com_offset_m + p.thigh_length_m)
    a += p.shank_mass_kg * p.thigh_length_m
    b = p.shank_mass_kg * p.shank_com_m
    g = p.gravity_m_per_s2
    return -g * a * math.cos(q2_rad) - g * b * math.cos(q2_rad + q3_rad)


# --- the experiments -----------------------------------------------------------------


def free_fall(truth: TestRobotParams, added_mass_kg: float) -> FallRecording:
    """Eq. (20): u1 = 0, the carriage released from rest; only its encoder is read."""
    p = dataclasses.replace(truth, vertical_mass_kg=truth.vertical_mass_kg + added_mass_kg)
    plant = TestRobotModel(p)
    sensors = Sensors(p, np.random.default_rng(0))
    start = RobotState(FALL_START_m, math.pi / 2, 0.0)
    t, log = _run(plant, sensors, start, lambda _k, _r: (0.0, 0.0), FALL_DURATION_s)
    return FallRecording(t, log[2].copy(), added_mass_kg)


def _triangle(low_V: float, high_V: float, legs: int) -> tuple[FloatArray, float]:
    """A ramp from low to high and back, `legs` times, at RAMP_RATE_V_per_s."""
    leg_s = (high_V - low_V) / RAMP_RATE_V_per_s
    duration_s = legs * leg_s
    t = np.arange(round(duration_s / PERIOD_s)) * PERIOD_s
    phase = (t / leg_s) % 2.0
    u = low_V + (high_V - low_V) * np.where(phase < 1.0, phase, 2.0 - phase)
    return u, duration_s


def _staircase(low_V: float, high_V: float, legs: int) -> tuple[FloatArray, float]:
    """Up from low to high and back in VERTICAL_STEP_V, each held VERTICAL_HOLD_s."""
    steps = round((high_V - low_V) / VERTICAL_STEP_V)
    up = low_V + VERTICAL_STEP_V * np.arange(steps + 1)
    levels = [up if leg % 2 == 0 else up[::-1] for leg in range(legs)]
    sequence = np.concatenate([levels[0], *(level[1:] for level in levels[1:])])
    hold = round(VERTICAL_HOLD_s / PERIOD_s)
    return np.repeat(sequence, hold), len(sequence) * hold * PERIOD_s


def vertical_ramp(truth: TestRobotParams, nominal: TestRobotParams, seed: int) -> RampRecording:
    """Sec. 4.2's k_1: a staircase on u1 with the straight leg on the stopped belt; the
    thigh servo keeps it vertical, where the belt's force has no lever on the thigh or
    the knee."""
    p = dataclasses.replace(truth, treadmill_speed_m_per_s=0.0)
    plant = TestRobotModel(p)
    sensors = Sensors(p, np.random.default_rng(seed))
    u1, duration_s = _staircase(*VERTICAL_RAMP_V, VERTICAL_LEGS)
    # start at rest on the belt, pressed by the first voltage and the weight
    leg_m = p.thigh_length_m + p.shank_com_m + p.load_cell_x_m
    press_m = (nominal.vertical_gain_N_per_V * u1[0] + nominal_weight_N(nominal)) / (
        p.belt_stiffness_N_per_m
    )
    start = RobotState(p.standoff_m - leg_m + press_m, math.pi / 2, 0.0)
    hold = _Hold(start.q1_m, math.pi / 2, 0.0, 0.0)

    def program(k: int, r: tuple[float, float, float]) -> tuple[float, float]:
        return float(u1[k]), hold.thigh_V(r[1])

    t, log = _run(plant, sensors, start, program, duration_s)
    return RampRecording(t, log[0].copy(), log[2].copy(), log[3].copy(), log[4].copy(), log[5])


def rotary_ramp(truth: TestRobotParams, nominal: TestRobotParams, seed: int) -> RampRecording:
    """Sec. 4.3's k_2: the thigh horizontal and the shank vertical, the foot on a stand
    with the load cell; the force's lever on the thigh is l_2, on the knee none."""
    q1_m = ROTARY_STAND_CARRIAGE_m
    q2_rad, q3_rad = 0.0, math.pi / 2
    leg_m = truth.shank_com_m + truth.load_cell_x_m
    # the stand's top where the foot rests unloaded (belt stiffness: the stand's)
    p = dataclasses.replace(truth, treadmill_speed_m_per_s=0.0, standoff_m=q1_m + leg_m)
    plant = TestRobotModel(p)
    sensors = Sensors(p, np.random.default_rng(seed))
    u2, duration_s = _triangle(*ROTARY_RAMP_V, RAMP_LEGS)
    k2, l2 = nominal.rotary_gain_Nm_per_V, nominal.thigh_length_m
    force0_N = (k2 * float(u2[0]) - _leg_gravity_Nm(nominal, q2_rad, q3_rad)) / l2
    press_rad = force0_N / p.belt_stiffness_N_per_m / l2
    start = RobotState(q1_m, q2_rad + press_rad, q3_rad - press_rad)
    # the carriage held where the force is mid-range, so the guides' friction holds it
    mid_V = 0.5 * (ROTARY_RAMP_V[0] + ROTARY_RAMP_V[1])
    mid_N = (k2 * mid_V - _leg_gravity_Nm(nominal, q2_rad, q3_rad)) / l2
    hold = _Hold(
        q1_m, q2_rad, (mid_N - nominal_weight_N(nominal)) / nominal.vertical_gain_N_per_V, 0.0
    )

    def program(k: int, r: tuple[float, float, float]) -> tuple[float, float]:
        return hold.carriage_V(r[0]), float(u2[k])

    t, log = _run(plant, sensors, start, program, duration_s)
    return RampRecording(t, log[1].copy(), log[2].copy(), log[3].copy(), log[4].copy(), log[5])


def swept_sine(truth: TestRobotParams, nominal: TestRobotParams) -> SweepRecording:
    """Eq. (21): a linear chirp on u2 with the leg hanging and the knee locked, the
    carriage held by its friction and servo."""
    p = dataclasses.replace(
        truth,
        damper_flexion_N_s_per_m=KNEE_LOCK_N_s_per_m,
        damper_extension_N_s_per_m=KNEE_LOCK_N_s_per_m,
    )
    plant = TestRobotModel(p)
    sensors = Sensors(p, np.random.default_rng(0))
    n = round(SWEEP_DURATION_s / PERIOD_s)
    t = np.arange(n) * PERIOD_s
    f0, f1 = SWEEP_FREQUENCIES_Hz
    phase = 2.0 * math.pi * (f0 * t + (f1 - f0) * t**2 / (2.0 * SWEEP_DURATION_s))
    u2 = SWEEP_AMPLITUDE_V * np.sin(phase)
    start = RobotState(HOLD_CARRIAGE_m, math.pi / 2, 0.0)
    hold = _Hold(start.q1_m, 0.0, -nominal_weight_N(nominal) / nominal.vertical_gain_N_per_V, 0.0)

    def program(k: int, r: tuple[float, float, float]) -> tuple[float, float]:
        return hold.carriage_V(r[0]), float(u2[k])

    t, log = _run(plant, sensors, start, program, SWEEP_DURATION_s)
    return SweepRecording(t, log[1].copy(), log[3].copy(), log[4].copy())


def _shank_swing(
    p: TestRobotParams,
    nominal: TestRobotParams,
    thigh_rad: float,
    knee_rad: float,
    duration_s: float,
    added: tuple[float, float],
) -> SwingRecording:
    """The shank released at rest from `knee_rad`, the thigh held at `thigh_rad`."""
    plant = TestRobotModel(p)
    sensors = Sensors(p, np.random.default_rng(0))
    start = RobotState(HOLD_CARRIAGE_m, thigh_rad, knee_rad)
    rest_knee_rad = math.pi / 2 - thigh_rad
    hold = _Hold(
        start.q1_m,
        thigh_rad,
        -nominal_weight_N(nominal) / nominal.vertical_gain_N_per_V,
        _leg_gravity_Nm(nominal, thigh_rad, rest_knee_rad) / nominal.rotary_gain_Nm_per_V,
    )

    def program(_k: int, r: tuple[float, float, float]) -> tuple[float, float]:
        return hold.carriage_V(r[0]), hold.thigh_V(r[1])

    t, log = _run(plant, sensors, start, program, duration_s)
    return SwingRecording(t, log[3].copy(), log[4].copy(), *added)


def loaded_shank(p: TestRobotParams, mass_kg: float, radius_m: float) -> TestRobotParams:
    """The shank with a point mass clamped `radius_m` below the knee: m_3, c_3 and I_3z
    of the assembly (parallel axes), the foot where it was."""
    m3 = p.shank_mass_kg + mass_kg
    c3 = (p.shank_mass_kg * p.shank_com_m + mass_kg * radius_m) / m3
    i3 = (
        p.shank_inertia_kg_m2
        + p.shank_mass_kg * (p.shank_com_m - c3) ** 2
        + mass_kg * (radius_m - c3) ** 2
    )
    return dataclasses.replace(
        p,
        shank_mass_kg=m3,
        shank_com_m=c3,
        shank_inertia_kg_m2=i3,
        load_cell_x_m=p.shank_length_m - c3,
    )


def pendulum(
    truth: TestRobotParams, nominal: TestRobotParams, mass_kg: float, radius_m: float
) -> SwingRecording:
    """Sec. 4.4's compound pendulum: the damper detached, small swings about the knee."""
    p = dataclasses.replace(truth, damper_flexion_N_s_per_m=0.0, damper_extension_N_s_per_m=0.0)
    if mass_kg > 0.0:
        p = loaded_shank(p, mass_kg, radius_m)
    return _shank_swing(
        p, nominal, math.pi / 2, SWING_AMPLITUDE_rad, SWING_DURATION_s, (mass_kg, radius_m)
    )


def damper_decay(
    truth: TestRobotParams, nominal: TestRobotParams, release_rad: float
) -> SwingRecording:
    """Eq. (9)-(10): the knee's decay from `release_rad` with the damper at its setting."""
    return _shank_swing(truth, nominal, DECAY_THIGH_rad, release_rad, DECAY_DURATION_s, (0.0, 0.0))


def run_experiments(truth: TestRobotParams, seed: int) -> Recordings:
    """All of sec. 4 on the robot `truth`; `seed` drives the load cell's noise."""
    nominal = TestRobotParams()
    return Recordings(
        falls=(free_fall(truth, 0.0), free_fall(truth, FALL_ADDED_MASS_kg)),
        vertical_ramp=vertical_ramp(truth, nominal, seed),
        rotary_ramp=rotary_ramp(truth, nominal, seed + 1),
        sweep=swept_sine(truth, nominal),
        swings=(
            pendulum(truth, nominal, 0.0, 0.0),
            pendulum(truth, nominal, PENDULUM_WEIGHT_kg, PENDULUM_WEIGHT_RADIUS_m),
        ),
        decays=tuple(damper_decay(truth, nominal, q3) for q3 in DECAY_RELEASES_rad),
    )
