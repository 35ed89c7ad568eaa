"""Identification experiments run on the simulated plant, written as session files.

The plant (drivers/sim/plant.py) is stepped at 1 ms with currents chosen here, the way
server/experiments/ would command them: current steps of both signs from rest (the foot
hanging free, or the cable detached) and force triangles tracked by a force-P /
velocity-PI cascade (knee straight, then bent). Each tick's telemetry carries the
current commanded at that tick and the sensors read before it, as the rig's loop does;
with `noisy`, velocities get the drive's quantised, filtered estimate plus white noise,
forces the load cell's noise, angles the encoders' quantisation.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Callable
from pathlib import Path

from contract.messages import Event, TelemetrySample
from contract.states import EventKind
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.plant import BiarticularPlant, PlantParams
from drivers.sim.wearer_params import WearerParams
from tests.session_files import new_writer

PERIOD_S = 0.001
BENT_KNEE_rad = math.radians(40.0)
ANKLE_STEPS_A = (0.3, -0.3, 0.6, -0.6, 1.0, -1.0)
BOWDEN_STEPS_A = (0.4, -0.4, 0.8, -0.8, 1.2, -1.2)
ENCODER_OFFSET_rad = 2.0
"""The Bowden encoder's unknown zero: the cable fit's offsets must absorb it."""

ANKLE_FACTORS = {
    "motor_inertia_kg_m2": 1.2,
    "motor_viscous_Nm_s_per_rad": 0.8,
    "motor_coulomb_Nm": 1.2,
}
"""c_P and k_P as the data sheet says: the measured spring torque carries the swinging
foot's joint damping (reflected q_P^2 c_j, as large as d_P itself), and an error in k_P/c_P
scales that load into d/c (docs/identification.md)."""
BOWDEN_FACTORS = {
    "motor_inertia_kg_m2": 0.8,
    "motor_viscous_Nm_s_per_rad": 1.2,
    "motor_coulomb_Nm": 0.8,
    "torque_constant_Nm_per_A": 1.15,
    "stiffness_quadratic_N_per_m2": 1.2,
    "stiffness_linear_N_per_m": 0.8,
}
"""The true plant off the data sheet by up to 20 %, the gear ratios and levers exact."""


def true_params() -> PlantParams:
    a, b = AnkleProsthesisParams(), BowdenActuatorParams()
    return PlantParams(
        ankle=dataclasses.replace(a, **{k: getattr(a, k) * f for k, f in ANKLE_FACTORS.items()}),
        bowden=dataclasses.replace(b, **{k: getattr(b, k) * f for k, f in BOWDEN_FACTORS.items()}),
        wearer=WearerParams(),
    )


def _quantise(value: float, counts_per_rev: int) -> float:
    step = 2.0 * math.pi / counts_per_rev
    return math.floor(value / step + 0.5) * step


class _Velocity:
    """The drive's estimate: quantised encoder, backward difference, first-order filter."""

    def __init__(self, cutoff_Hz: float) -> None:
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_Hz * PERIOD_S)
        self.last: float | None = None
        self.value = 0.0

    def sample(self, angle_rad: float) -> float:
        if self.last is not None:
            self.value += self.alpha * ((angle_rad - self.last) / PERIOD_S - self.value)
        self.last = angle_rad
        return self.value


class Run:
    """The plant, its sensors, and the telemetry and events recorded so far."""

    def __init__(self, params: PlantParams, noisy: bool, seed: int = 1) -> None:
        self.plant = BiarticularPlant(params)
        self.nominal = AnkleProsthesisParams()
        self.noisy = noisy
        self.rng = random.Random(seed)
        self.samples: list[TelemetrySample] = []
        self.events: list[Event] = []
        self.seq = 0
        self.stance = False
        self.knee_rad = 0.0
        self.velocities = (_Velocity(300.0), _Velocity(300.0))
        self.read()

    def settle(self, alpha_rad: float, knee_rad: float, cable_slack_m: float) -> None:
        """The rig placed at rest (the operator's doing between parts)."""
        self.plant.settle(alpha_rad, knee_rad, cable_slack_m)
        self.knee_rad = knee_rad
        self.velocities = (_Velocity(300.0), _Velocity(300.0))
        self.read()

    def read(self) -> None:
        """The sensors after the last physics step (what the next tick's loop reads)."""
        p, noisy = self.plant, self.noisy
        phi_P, phi_B = p.ankle_motor_angle_rad, p.bowden_motor_angle_rad + ENCODER_OFFSET_rad
        alpha = p.alpha_rad
        if noisy:
            phi_P, phi_B = _quantise(phi_P, 4096), _quantise(phi_B, 4096)
            alpha = _quantise(alpha, 16384)
            w_P = self.velocities[0].sample(phi_P) + self.rng.gauss(0.0, 0.5)
            w_B = self.velocities[1].sample(phi_B) + self.rng.gauss(0.0, 0.5)
            force = p.bowden_force_N + self.rng.gauss(0.0, 1.5)
        else:
            w_P, w_B = p.ankle_motor_velocity_rad_s, p.bowden_motor_velocity_rad_s
            force = p.bowden_force_N
        n = self.nominal  # the server estimates M_P with the data sheet's k_P and q_P
        torque = n.spring_stiffness_Nm_per_rad * (n.gear_ratio_rad_per_rad * phi_P + alpha)
        self.m = (phi_P, w_P, alpha, torque, phi_B, w_B, force)

    def tick(self, ankle_A: float, bowden_A: float, force_des_N: float = 0.0) -> None:
        phi_P, w_P, alpha, torque, phi_B, w_B, force = self.m
        self.samples.append(
            TelemetrySample(
                seq=self.seq, t_s=self.seq * PERIOD_S, gait_phase=0.0, touchdown=False,
                stride_time_s=1.0, ankle_angle_rad=alpha, ankle_angle_ref_rad=0.0,
                normative_torque_Nm=0.0, ankle_torque_ref_Nm=0.0, ankle_torque_Nm=0.0,
                prosthesis_torque_des_Nm=0.0, prosthesis_torque_Nm=torque,
                bowden_force_des_N=force_des_N, bowden_force_N=force, knee_torque_Nm=0.0,
                knee_angle_rad=self.knee_rad, shank_angular_velocity_rad_s=0.0,
                prosthesis_current_A=ankle_A, bowden_current_A=bowden_A, kappa=0.0,
                prosthesis_motor_angle_rad=phi_P, prosthesis_motor_velocity_rad_s=w_P,
                bowden_motor_angle_rad=phi_B, bowden_motor_velocity_rad_s=w_B,
            )
        )  # fmt: skip
        self.plant.step(
            PERIOD_S, ankle_A, bowden_A, self.stance, self.knee_rad, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        )
        self.seq += 1
        self.read()

    def event(self, detail: str, new: dict[str, float] | None = None) -> None:
        self.events.append(
            Event(seq=self.seq, kind=EventKind.EXPERIMENT, detail=detail, t_s=self.seq * PERIOD_S,
                  new=new)
        )  # fmt: skip

    def write(self, path: Path) -> Path:
        writer = new_writer(path)
        writer.add_samples(self.samples)
        for event in self.events:
            writer.add_event(event)
        writer.close("stopped")
        return path


def _steps(
    run: Run,
    name: str,
    amplitudes: tuple[float, ...],
    duration_s: float,
    command: Callable[[float], None],
    rest: Callable[[], None],
    cut: Callable[[], bool],
) -> None:
    run.event(f"begin {name}: current steps", {"amplitude": max(amplitudes)})
    run.event(f"part {name} 1 of 1: pose", {"part": 1, "parts": 1})
    for k, amplitude in enumerate(amplitudes, start=1):
        run.event(
            f"step {name} {k} of {len(amplitudes)}: {amplitude:g} A",
            {"step": k, "steps": len(amplitudes), "part": 1, "amplitude": amplitude,
             "duration_s": duration_s},
        )  # fmt: skip
        for _ in range(round(duration_s / PERIOD_S)):
            if cut():
                break
            command(amplitude)
        run.event(f"rest {name} {k} of {len(amplitudes)}: back to rest")
        rest()
    run.event(f"end {name}: done")


def ankle_steps(run: Run, amplitudes: tuple[float, ...] = ANKLE_STEPS_A) -> None:
    """Current steps with the foot hanging free, each cut at 0.35 rad; a PD brings it back."""
    run.settle(0.0, 0.0, 0.05)
    run.stance = False
    phi0 = run.m[0]
    for _ in range(200):
        run.tick(0.0, 0.0)

    def rest() -> None:
        for _ in range(1000):
            phi, w = run.m[0], run.m[1]
            run.tick(max(-2.0, min(2.0, -1.9 * (phi - phi0) - 0.03 * w)), 0.0)

    _steps(run, "ankle-steps", amplitudes, 0.5, lambda i: run.tick(i, 0.0), rest,
           lambda: abs(run.m[2]) > 0.35)  # fmt: skip


def bowden_steps(run: Run, amplitudes: tuple[float, ...] = BOWDEN_STEPS_A) -> None:
    """Current steps with the cable 20 m slack (detached); braking to rest between them."""
    run.settle(0.0, 0.0, 20.0)
    for _ in range(200):
        run.tick(0.0, 0.0)

    def rest() -> None:
        for _ in range(600):
            run.tick(0.0, max(-3.0, min(3.0, -0.05 * run.m[5])))

    _steps(run, "bowden-steps", amplitudes, 0.5, lambda i: run.tick(0.0, i), rest,
           lambda: False)  # fmt: skip


def cable_spring(run: Run, peak_N: float = 300.0, triangles: int = 3) -> None:
    """Force triangles by a force-P / velocity-PI cascade, knee straight then bent."""
    name, steps = "cable-spring", 2 * triangles
    run.stance = True
    run.event(f"begin {name}: force triangles", {"amplitude": peak_N})
    integral = 0.0
    k = 0
    for part, knee in ((1, 0.0), (2, BENT_KNEE_rad)):
        run.settle(0.0, knee, 0.003)
        run.event(f"part {name} {part} of 2: knee {math.degrees(knee):.0f} deg",
                  {"part": part, "parts": 2})  # fmt: skip
        for _ in range(triangles):
            k += 1
            run.event(
                f"step {name} {k} of {steps}: triangle to {peak_N:g} N",
                {"step": k, "steps": steps, "part": part, "amplitude": peak_N, "duration_s": 2.0},
            )
            for n in range(2000):
                ref = peak_N * (n / 1000 if n < 1000 else (2000 - n) / 1000)
                v_ref = 2.0 * (ref - run.m[6])
                error = v_ref - run.m[5]
                integral += 4.0 * error * PERIOD_S
                run.tick(0.0, max(-10.0, min(10.0, 0.064 * error + integral)), ref)
            run.event(f"rest {name} {k} of {steps}: slack")
            for _ in range(300):
                run.tick(0.0, 0.0)
            integral = 0.0
    run.event(f"end {name}: done")


def session_file(path: Path, *experiments: Callable[[Run], None], noisy: bool = False) -> Path:
    run = Run(true_params(), noisy)
    for experiment in experiments:
        experiment(run)
    return run.write(path)
