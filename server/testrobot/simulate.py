"""Offline run of the hip test robot under sliding-mode control, as in sec. 6 of Richter et al.

A simulated clock at 1 kHz, as fast as the computer goes: the trajectory gives the
references, the sliding-mode block the voltages, the plant (drivers/sim/testrobot, through
the backend factory) the next state. In the air (`force_peak_N = 0`) the foot stays
`AIR_CLEARANCE_m` above the belt; landed, an operator's bias lowers the carriage's
reference stride by stride until the load cell's force peak per stride reaches the
target, as the paper's operator did by hand (sec. 6). The treadmill runs at the gait
speed.
Dataflow position: config in -> `run_testrobot` -> metrics out (for `biartic simulate`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.backends import STANCE, RobotState, TestRobotModel, TestRobotParams
from server.clock import SimulatedClock
from server.normative import SUPPORTED_SPEED_RANGE_M_S
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)
from server.testrobot.trajectory import TestRobotTrajectory

PERIOD_s = 0.001
AIR_CLEARANCE_m = 0.10
"""In the air, the normative stance foot's height above the belt: more than the hip's
excursion plus what a straight knee adds, so the foot never reaches it."""
LANDING_CLEARANCE_m = 0.03
"""Where landing starts from, before the operator lowers the bias."""
DURATION_RANGE_s = (1.0, 600.0)
FORCE_PEAK_RANGE_N = (0.0, 1500.0)
SETTLED_STRIDES = 3
"""ground_force_peak_N is the mean of the per-stride peaks of the last strides."""


class LandingOperator:
    """The operator's bias on the vertical stage's reference, adjusted once per stride.

    While the foot sees no force the bias lowers it by `approach_m` a stride; then by
    `gain` times the force error through the belt's stiffness, at most `step_max_m` a
    stride. The bias moves towards its new value at `rate_m_per_s`, not in a step.
    """

    def __init__(
        self,
        target_N: float,
        belt_stiffness_N_per_m: float,
        approach_m: float = 0.006,
        gain: float = 0.7,
        step_max_m: float = 0.004,
        rate_m_per_s: float = 0.02,
    ) -> None:
        self.target_N = target_N
        self.belt_stiffness_N_per_m = belt_stiffness_N_per_m
        self.approach_m = approach_m
        self.gain = gain
        self.step_max_m = step_max_m
        self.rate_m_per_s = rate_m_per_s
        self.bias_m = 0.0
        self.target_bias_m = 0.0
        self.stride_peaks_N: list[float] = []

    def end_stride(self, peak_N: float) -> None:
        """A stride ended with this force peak: choose the next bias."""
        self.stride_peaks_N.append(peak_N)
        if peak_N <= 0.0:
            step = self.approach_m
        else:
            step = self.gain * (self.target_N - peak_N) / self.belt_stiffness_N_per_m
            step = min(max(step, -self.step_max_m), self.step_max_m)
        self.target_bias_m += step

    def step(self, dt_s: float) -> tuple[float, float]:
        """The bias (m, down) and its rate for this tick."""
        limit = self.rate_m_per_s * dt_s
        move = min(max(self.target_bias_m - self.bias_m, -limit), limit)
        self.bias_m += move
        return self.bias_m, move / dt_s


class TestRobotConfigError(ValueError):
    """A config value out of its range; `field` names it for the command line."""

    __test__ = False

    def __init__(self, field: str, value: float, problem: str) -> None:
        super().__init__(f"{field}={value!r} {problem}")
        self.field = field
        self.value = value
        self.problem = problem


@dataclass(frozen=True, slots=True)
class TestRobotConfig:
    """One offline run; a value out of range raises TestRobotConfigError naming it."""

    __test__ = False

    speed_m_s: float = 1.0
    duration_s: float = 20.0
    force_peak_N: float = 450.0
    """Target of the load cell's peak per stride; 0 runs in the air."""
    gains: SlidingModeGains = dataclasses.field(default_factory=SlidingModeGains)

    def __post_init__(self) -> None:
        ranges = {
            "speed_m_s": SUPPORTED_SPEED_RANGE_M_S,
            "duration_s": DURATION_RANGE_s,
            "force_peak_N": FORCE_PEAK_RANGE_N,
        }
        for name, (low, high) in ranges.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise TestRobotConfigError(name, value, f"is not within [{low:g}, {high:g}]")

    def to_dict(self) -> dict[str, object]:
        return {
            "rig_type": "testrobot",
            "speed_m_s": self.speed_m_s,
            "duration_s": self.duration_s,
            "force_peak_N": self.force_peak_N,
            "gains": dataclasses.asdict(self.gains),
        }


@dataclass(frozen=True, slots=True)
class TestRobotMetrics:
    """Tracking, knee, force and effort of one run; stance ones are None without contact."""

    hip_vertical_rmse_mm: float
    hip_vertical_rmse_mm_stance: float | None
    thigh_angle_rmse_deg: float
    thigh_angle_rmse_deg_stance: float | None
    knee_angle_min_deg: float
    knee_angle_max_deg: float
    ground_force_peak_N: float
    vertical_voltage_max_V: float
    rotary_voltage_max_V: float
    realtime_factor: float
    strides: int
    final_bias_mm: float


@dataclass(frozen=True, slots=True)
class TestRobotResult:
    config: TestRobotConfig
    metrics: TestRobotMetrics

    def to_dict(self) -> dict[str, object]:
        return {**dataclasses.asdict(self.metrics), "config": self.config.to_dict()}


def _rms(values: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


@dataclass(frozen=True, slots=True)
class _Run:
    """What one run recorded, tick by tick."""

    q1_error_m: NDArray[np.float64]
    q2_error_rad: NDArray[np.float64]
    q3_rad: NDArray[np.float64]
    force_N: NDArray[np.float64]
    u1_V: NDArray[np.float64]
    u2_V: NDArray[np.float64]
    stance: NDArray[np.bool_]
    wall_s: float


def run_testrobot(config: TestRobotConfig) -> TestRobotResult:
    """Walk the test robot for `config.duration_s` simulated seconds."""
    params = dataclasses.replace(
        TestRobotParams(),
        treadmill_speed_m_per_s=config.speed_m_s,
        knee_extension_stop=True,
    )
    landing = config.force_peak_N > 0.0
    trajectory = TestRobotTrajectory(
        config.speed_m_s,
        params.thigh_length_m,
        params.load_cell_x_m + params.shank_com_m,
        params.standoff_m,
        LANDING_CLEARANCE_m if landing else AIR_CLEARANCE_m,
    )
    operator = LandingOperator(config.force_peak_N, params.belt_stiffness_N_per_m)
    run = _walk(config, params, trajectory, operator if landing else None)
    peaks = operator.stride_peaks_N[-SETTLED_STRIDES:] or [float(run.force_N.max())]
    stance = run.stance
    has_stance = bool(stance.any())
    hip_mm, thigh_deg = 1000.0 * run.q1_error_m, np.degrees(run.q2_error_rad)
    metrics = TestRobotMetrics(
        hip_vertical_rmse_mm=_rms(hip_mm),
        hip_vertical_rmse_mm_stance=_rms(hip_mm[stance]) if has_stance else None,
        thigh_angle_rmse_deg=_rms(thigh_deg),
        thigh_angle_rmse_deg_stance=_rms(thigh_deg[stance]) if has_stance else None,
        knee_angle_min_deg=float(np.degrees(run.q3_rad.min())),
        knee_angle_max_deg=float(np.degrees(run.q3_rad.max())),
        ground_force_peak_N=float(np.mean(peaks)),
        vertical_voltage_max_V=float(np.abs(run.u1_V).max()),
        rotary_voltage_max_V=float(np.abs(run.u2_V).max()),
        realtime_factor=config.duration_s / run.wall_s if run.wall_s > 0.0 else math.inf,
        strides=int(config.duration_s / trajectory.stride_time_s),
        final_bias_mm=1000.0 * operator.bias_m,
    )
    return TestRobotResult(config, metrics)


def _walk(
    config: TestRobotConfig,
    params: TestRobotParams,
    trajectory: TestRobotTrajectory,
    operator: LandingOperator | None,
) -> _Run:
    """The loop at 1 kHz: reference -> sliding-mode control -> plant, in dataflow order."""
    plant = TestRobotModel(params)
    controller = SlidingModeController(config.gains)
    clock = SimulatedClock(PERIOD_s, config.duration_s)
    n = clock.ticks
    ref = trajectory.arrays(np.arange(n, dtype=np.float64) * PERIOD_s)
    log = np.empty((6, n))
    stance = np.zeros(n, dtype=bool)
    # start on the references, the passive knee hanging straight
    state = RobotState(
        float(ref.q1_m[0]), float(ref.q2_rad[0]), 0.0,
        float(ref.q1_rate_m_per_s[0]), float(ref.q2_rate_rad_per_s[0]),
    )  # fmt: skip
    stride_ticks = round(trajectory.stride_time_s / PERIOD_s)
    stride_peak_N = 0.0
    controller.reset()
    wall_start = time.perf_counter()
    for tick in clock:
        k = tick.seq
        force_N = plant.contact_force_N(state)  # the load cell
        bias_m = bias_rate = 0.0
        if operator is not None:
            if k and k % stride_ticks == 0:
                operator.end_stride(stride_peak_N)
                stride_peak_N = 0.0
            stride_peak_N = max(stride_peak_N, force_N)
            bias_m, bias_rate = operator.step(PERIOD_s)
        q1_d = float(ref.q1_m[k]) + bias_m
        out = controller.step(
            SlidingModeInputs(
                q1_reference_m=q1_d,
                q1_reference_rate_m_per_s=float(ref.q1_rate_m_per_s[k]) + bias_rate,
                q1_reference_acceleration_m_per_s2=float(ref.q1_acceleration_m_per_s2[k]),
                q2_reference_rad=float(ref.q2_rad[k]),
                q2_reference_rate_rad_per_s=float(ref.q2_rate_rad_per_s[k]),
                q2_reference_acceleration_rad_per_s2=float(ref.q2_acceleration_rad_per_s2[k]),
                q1_m=state.q1_m,
                q1_rate_m_per_s=state.q1_rate_m_per_s,
                q2_rad=state.q2_rad,
                q2_rate_rad_per_s=state.q2_rate_rad_per_s,
            ),
            PERIOD_s,
        )
        log[:, k] = (
            q1_d - state.q1_m,
            float(ref.q2_rad[k]) - state.q2_rad,
            state.q3_rad,
            force_N,
            out.vertical_V,
            out.rotary_V,
        )
        stance[k] = state.gait_phase_index == STANCE
        state = plant.step(state, (out.vertical_V, out.rotary_V), PERIOD_s)
    wall_s = time.perf_counter() - wall_start
    return _Run(log[0], log[1], log[2], log[3], log[4], log[5], stance, wall_s)
