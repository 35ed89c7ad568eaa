"""Offline run: the hip test robot walking the biarticular prosthesis, both control systems.

The robot walks as in server/testrobot/simulate.py: references from normative gait
(trajectory.py, with the prosthesis's knee-to-sole length), the sliding-mode law of eq.
(22)-(23) on q1 and q2, and the operator's landing bias to a force peak per stride. The
prosthesis runs the bypass rig's `ControlStack` (server/stack.py) unchanged: gait phase
from the shank gyroscope (eq. 23 of Zeiss et al. 2020), reference torque (eq. 24),
allocation by kappa (eq. 25-26), feedforward and PI state feedback of both actuators;
it sees the prosthesis only through the rig's devices (drivers/sim/testrobot via the
backend factory). The knee is the robot's passive q3, moved by the cable's torque: what
kappa does to it is a result here, not an input as on the bypass rig.

The reference's user mass is the force peak's weight, F / g: the leg carries that much
at its peak, as a walker's leg carries its body weight (eq. 24 scales M_H and k_A by it).
Dataflow position: config in -> `run_prosthesis_on_robot` -> metrics out (for
`biartic simulate --rig-type testrobot --prosthesis biarticular` and bench).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from contract.messages import TelemetrySample
from contract.metrics import StrideMetrics, columns_from_samples, stride_metrics
from drivers.backends import (
    ProsthesisOnRobotParams,
    ProsthesisRobotRig,
    RobotState,
    TestRobotParams,
)
from server.clock import SimulatedClock
from server.normative import SUPPORTED_SPEED_RANGE_M_S, ankle_reference, normative_curves
from server.params import PARAM_SPECS, ControlParams
from server.reference import ReferenceTable
from server.stack import ControlStack
from server.testrobot.foot_trajectory import FootedTrajectory, FootGeometry
from server.testrobot.prosthesis_metrics import (
    KneeStride,
    knee_strides,
    knee_summary,
    rms,
    truth_columns,
)
from server.testrobot.simulate import (
    SETTLED_STRIDES,
    DURATION_RANGE_s,
    LandingOperator,
    PERIOD_s,
    TestRobotConfigError,
    TestRobotMetrics,
)
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)

PROSTHESES = ("none", "biarticular")
"""What `--prosthesis` may say: the robot's own passive leg, or the biarticular one."""
FORCE_PEAK_RANGE_N = (300.0, 1500.0)
"""The prosthesis walks on the belt: no run in the air. 300 N is the weight of the
parameter table's lightest user (30 kg), 1500 N the robot's own limit."""
START_CLEARANCE_m = 0.0
"""The run starts with the normative stance sole just at the belt, so the prosthesis is
loaded from the first stride and the operator only trims the bias."""
WARMUP_STRIDES = 3
"""Detected strides left out of the prosthesis's metrics while the operator lands."""


@dataclass(frozen=True, slots=True)
class ProsthesisRunConfig:
    """One run of the prosthesis on the robot; a value out of range raises
    TestRobotConfigError naming it."""

    speed_m_s: float = 1.0
    duration_s: float = 20.0
    force_peak_N: float = 450.0
    kappa: float = PARAM_SPECS["kappa"].default
    """Share of M_ref on the Bowden cable, eq. (25)-(26)."""
    stiffness_Nm_per_rad_kg: float = PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"].default
    """k_A / m_user of eq. (24)."""
    seed: int = 1
    """Of the devices' noise and the gyroscope's bias."""
    gains: SlidingModeGains = dataclasses.field(default_factory=SlidingModeGains)

    def __post_init__(self) -> None:
        kappa, stiffness = PARAM_SPECS["kappa"], PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"]
        ranges = {
            "speed_m_s": SUPPORTED_SPEED_RANGE_M_S,
            "duration_s": DURATION_RANGE_s,
            "force_peak_N": FORCE_PEAK_RANGE_N,
            "kappa": (kappa.min, kappa.max),
            "stiffness_Nm_per_rad_kg": (stiffness.min, stiffness.max),
        }
        for name, (low, high) in ranges.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise TestRobotConfigError(name, value, f"is not within [{low:g}, {high:g}]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise TestRobotConfigError("seed", self.seed, "is not a non-negative integer")

    @property
    def user_mass_kg(self) -> float:
        """The reference's m_user of eq. (24): the force peak's weight."""
        return self.force_peak_N / TestRobotParams().gravity_m_per_s2

    def to_dict(self) -> dict[str, object]:
        return {
            "rig_type": "testrobot",
            "prosthesis": "biarticular",
            "speed_m_s": self.speed_m_s,
            "duration_s": self.duration_s,
            "force_peak_N": self.force_peak_N,
            "kappa": self.kappa,
            "stiffness_Nm_per_rad_kg": self.stiffness_Nm_per_rad_kg,
            "user_mass_kg": self.user_mass_kg,
            "seed": self.seed,
            "gains": dataclasses.asdict(self.gains),
        }


@dataclass(frozen=True, slots=True)
class ProsthesisRunResult:
    """Both control systems' metrics and the knee's motion, stride by stride."""

    config: ProsthesisRunConfig
    robot: TestRobotMetrics
    prosthesis: StrideMetrics
    knee: tuple[KneeStride, ...]
    """Per true stride after the warm-up."""

    def to_dict(self) -> dict[str, object]:
        """The robot's keys of `run_testrobot`, the stride keys of `biartic simulate
        --json`, the knee's means and its table, the config; JSON-ready, no NaN."""
        robot = dataclasses.asdict(self.robot)
        robot["trajectory_strides"] = robot.pop("strides")
        return {
            **robot,
            **self.prosthesis.to_dict(),
            **knee_summary(self.knee),
            "knee_per_stride": [dataclasses.asdict(s) for s in self.knee],
            "config": self.config.to_dict(),
        }


@dataclass(frozen=True, slots=True)
class _Log:
    """What the loop kept per tick, as lists of floats."""

    q1_error_m: list[float]
    q2_error_rad: list[float]
    q3_rad: list[float]
    force_N: list[float]
    u1_V: list[float]
    u2_V: list[float]
    samples: list[TelemetrySample]
    wall_s: float
    final_bias_m: float
    stride_peaks_N: list[float]


def run_prosthesis_on_robot(config: ProsthesisRunConfig) -> ProsthesisRunResult:
    """Walk the robot with the prosthesis for `config.duration_s` simulated seconds."""
    prosthesis = ProsthesisOnRobotParams()
    robot = dataclasses.replace(TestRobotParams(), treadmill_speed_m_per_s=config.speed_m_s)
    foot = FootGeometry(
        prosthesis.ankle_from_knee_m,
        prosthesis.ankle_height_m,
        prosthesis.heel_back_m,
        prosthesis.toe_forward_m,
    )
    trajectory = FootedTrajectory(
        config.speed_m_s, robot.thigh_length_m, foot, robot.standoff_m, START_CLEARANCE_m
    )
    log = _walk(config, robot, prosthesis, trajectory)
    force = np.asarray(log.force_N)
    contact = force > 0.0
    hip_mm = 1000.0 * np.asarray(log.q1_error_m)
    thigh_deg = np.degrees(np.asarray(log.q2_error_rad))
    knee_rad = np.asarray(log.q3_rad)
    peaks = log.stride_peaks_N[-SETTLED_STRIDES:] or [float(force.max())]
    has_stance = bool(contact.any())
    robot_metrics = TestRobotMetrics(
        hip_vertical_rmse_mm=rms(hip_mm),
        hip_vertical_rmse_mm_stance=rms(hip_mm[contact]) if has_stance else None,
        thigh_angle_rmse_deg=rms(thigh_deg),
        thigh_angle_rmse_deg_stance=rms(thigh_deg[contact]) if has_stance else None,
        knee_angle_min_deg=float(np.degrees(knee_rad.min())),
        knee_angle_max_deg=float(np.degrees(knee_rad.max())),
        ground_force_peak_N=float(np.mean(peaks)),
        vertical_voltage_max_V=float(np.abs(np.asarray(log.u1_V)).max()),
        rotary_voltage_max_V=float(np.abs(np.asarray(log.u2_V)).max()),
        realtime_factor=config.duration_s / log.wall_s if log.wall_s > 0.0 else math.inf,
        strides=int(config.duration_s / trajectory.stride_time_s),
        final_bias_mm=1000.0 * log.final_bias_m,
    )
    truth = truth_columns(contact, PERIOD_s, trajectory.stride_time_s)
    columns = columns_from_samples(log.samples)
    metrics = stride_metrics(
        columns,
        truth,
        toe_off_phase=normative_curves(config.speed_m_s).toe_off_phase,
        warmup_strides=WARMUP_STRIDES,
    )
    knee = knee_strides(knee_rad, contact, truth.heel_strike_ticks, PERIOD_s, WARMUP_STRIDES)
    return ProsthesisRunResult(config, robot_metrics, metrics, knee)


def _walk(
    config: ProsthesisRunConfig,
    robot: TestRobotParams,
    prosthesis: ProsthesisOnRobotParams,
    trajectory: FootedTrajectory,
) -> _Log:
    """The loop at 1 kHz, in dataflow order: read the robot and the prosthesis's devices
    -> sliding-mode voltages and the stack's currents -> one period of physics."""
    curves = normative_curves(config.speed_m_s)
    clock = SimulatedClock(PERIOD_s, config.duration_s)
    ref = trajectory.arrays(np.arange(clock.ticks, dtype=np.float64) * PERIOD_s)
    # plain floats for the tick
    r_q1, r_w1 = ref.q1_m.tolist(), ref.q1_rate_m_per_s.tolist()
    r_a1 = ref.q1_acceleration_m_per_s2.tolist()
    r_q2, r_w2 = ref.q2_rad.tolist(), ref.q2_rate_rad_per_s.tolist()
    r_a2 = ref.q2_acceleration_rad_per_s2.tolist()
    rig = ProsthesisRobotRig(robot, prosthesis, PERIOD_s, config.seed)
    # start on the references, the knee straight, the foot neutral, the cable slack
    rig.place(RobotState(r_q1[0], r_q2[0], 0.0, r_w1[0], r_w2[0]), 0.0)
    stack = ControlStack(
        rig.devices,
        prosthesis.ankle,
        prosthesis.bowden,
        ControlParams(
            kappa=config.kappa,
            ankle_stiffness_Nm_per_rad_kg=config.stiffness_Nm_per_rad_kg,
            user_mass_kg=config.user_mass_kg,
            gait_speed_m_s=config.speed_m_s,
        ),
        ReferenceTable(ankle_reference(config.speed_m_s)),
        curves.stride_time_s,
    )
    stack.start()
    controller = SlidingModeController(config.gains)
    controller.reset()
    operator = LandingOperator(config.force_peak_N, robot.belt_stiffness_N_per_m)
    plant = rig.plant
    log = _Log([], [], [], [], [], [], [], 0.0, 0.0, operator.stride_peaks_N)
    e1, e2, knee = log.q1_error_m.append, log.q2_error_rad.append, log.q3_rad.append
    force_log, u1_log, u2_log = log.force_N.append, log.u1_V.append, log.u2_V.append
    keep = log.samples.append
    stride_ticks = round(trajectory.stride_time_s / PERIOD_s)
    stride_peak_N = 0.0
    wall_start = time.perf_counter()
    for tick in clock:
        k = tick.seq
        # read: the robot's encoders and load cell (the prosthesis's devices: the stack)
        force_N = plant.ground_force_N
        q1, q2 = plant.q1_m, plant.q2_rad
        if k and k % stride_ticks == 0:
            operator.end_stride(stride_peak_N)
            stride_peak_N = 0.0
        stride_peak_N = max(stride_peak_N, force_N)
        bias_m, bias_rate = operator.step(PERIOD_s)
        q1_d = r_q1[k] + bias_m
        # compute: the robot's sliding-mode law, eq. (23)
        out = controller.step(
            SlidingModeInputs(
                q1_reference_m=q1_d,
                q1_reference_rate_m_per_s=r_w1[k] + bias_rate,
                q1_reference_acceleration_m_per_s2=r_a1[k],
                q2_reference_rad=r_q2[k],
                q2_reference_rate_rad_per_s=r_w2[k],
                q2_reference_acceleration_rad_per_s2=r_a2[k],
                q1_m=q1,
                q1_rate_m_per_s=plant.q1_rate_m_per_s,
                q2_rad=q2,
                q2_rate_rad_per_s=plant.q2_rate_rad_per_s,
            ),
            PERIOD_s,
        )
        # the prosthesis's stack: read its devices, compute, write the drives' currents
        keep(stack.step(tick))
        e1(q1_d - q1)
        e2(r_q2[k] - q2)
        knee(plant.q3_rad)
        force_log(force_N)
        u1_log(out.vertical_V)
        u2_log(out.rotary_V)
        # one period of physics under both systems' commands
        rig.step((out.vertical_V, out.rotary_V))
    wall_s = time.perf_counter() - wall_start
    rig.__exit__(None, None, None)
    return dataclasses.replace(log, wall_s=wall_s, final_bias_m=operator.bias_m)
