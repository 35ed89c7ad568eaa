"""The server's identification experiments, driven tick by tick in this process.

Each experiment runs to its end on the simulated rig, announced by events in order; a
stop, an E-STOP or a fault ends it at zero current with an event that says how; every
bad request is refused with its reason and leaves the state as it was. On hardware (a
backend without simulation controls) each part waits for the operator's confirm.
"""

from __future__ import annotations

import math
from types import TracebackType
from typing import Self

import pytest

from contract.experiments import (
    ExperimentName,
    ExperimentPhase,
    Pose,
    parse_experiment_detail,
)
from contract.messages import Event, TelemetrySample
from contract.states import RigState
from drivers.backends import SimSettings
from drivers.interfaces import SimulationControls
from drivers.sim.backend import SimulatedBackend
from server.clock import Tick
from server.experiments.catalogue import EXPERIMENTS
from server.normative import normative_curves
from server.rig_loop import RigLoop, bring_up
from server.rig_spec import RigSpec

PERIOD_S = 0.001


class Rig:
    def __init__(self, loop: RigLoop, events: list[Event]) -> None:
        self.loop = loop
        self.events = events
        self.seq = 0

    def run(self, ticks: int) -> list[TelemetrySample]:
        samples = []
        for _ in range(ticks):
            samples.append(self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), 0.0))
            self.seq += 1
        return samples

    def run_experiment(self, limit_s: float = 60.0) -> list[TelemetrySample]:
        samples: list[TelemetrySample] = []
        while self.state() is RigState.EXPERIMENT and len(samples) < limit_s / PERIOD_S:
            samples += self.run(100)
        return samples

    def state(self) -> RigState:
        return self.loop.state

    def experiment_events(self) -> list[tuple[ExperimentPhase, Event]]:
        found = []
        for event in self.events:
            parsed = parse_experiment_detail(event.detail)
            if event.kind == "experiment" and parsed is not None:
                found.append((parsed[0], event))
        return found


def _rig(spec: RigSpec | None = None) -> Rig:
    events: list[Event] = []
    rig = Rig(RigLoop(spec or RigSpec(realtime=False, mismatch=0.2, seed=5), events.append), events)
    rig.run(100)
    return rig


@pytest.mark.parametrize("name", list(ExperimentName))
def test_each_experiment_runs_to_its_end_announced_step_by_step(name: ExperimentName) -> None:
    rig = _rig()
    assert rig.loop.experiment(name, None, "test").ok
    assert rig.state() is RigState.EXPERIMENT
    samples = rig.run_experiment()
    assert rig.state() is RigState.IDLE
    assert rig.loop.faults == []
    phases = [phase for phase, _ in rig.experiment_events()]
    info = EXPERIMENTS[name]
    assert phases[0] is ExperimentPhase.BEGIN
    assert phases[-1] is ExperimentPhase.END
    assert rig.experiment_events()[-1][1].detail == f"end {name}: done"
    assert phases.count(ExperimentPhase.PART) == len(info.poses)
    steps = [e for phase, e in rig.experiment_events() if phase is ExperimentPhase.STEP]
    assert len(steps) == (6 if name != ExperimentName.CABLE_SPRING else 3 * len(info.poses))
    # each step's input is commanded from the tick of its event on
    by_seq = {s.seq: s for s in samples}
    for event in steps:
        assert event.new is not None
        sample = by_seq[event.seq]
        if name is ExperimentName.ANKLE_STEPS:
            assert sample.prosthesis_current_A == pytest.approx(event.new["amplitude"])
            assert sample.bowden_current_A == 0.0
        elif name is ExperimentName.BOWDEN_STEPS:
            assert sample.bowden_current_A == pytest.approx(event.new["amplitude"])
            assert sample.prosthesis_current_A == 0.0
    if name is ExperimentName.CABLE_SPRING:
        peak = max(s.bowden_force_N for s in samples)
        assert 0.9 * info.amplitude_default < peak < 1.2 * info.amplitude_default
        assert max(s.bowden_force_des_N for s in samples) == pytest.approx(info.amplitude_default)
    # back at zero current, the simulated wearer walking again
    assert all(s.prosthesis_current_A == s.bowden_current_A == 0.0 for s in rig.run(50))


def test_ankle_steps_keep_the_foot_inside_its_range() -> None:
    rig = _rig()
    assert rig.loop.experiment("ankle-steps", 0.8, "test").ok
    samples = rig.run_experiment()
    assert rig.state() is RigState.IDLE
    assert rig.loop.faults == []
    a = rig.loop.backend.ankle
    assert all(a.ankle_min_rad < s.ankle_angle_rad < a.ankle_max_rad for s in samples)


@pytest.mark.parametrize(
    ("name", "amplitude", "why"),
    [
        ("ankle-jumps", None, "unknown experiment 'ankle-jumps' (known: ankle-steps"),
        ("ankle-steps", 1.6, "amplitude 1.6 A is outside (0, 1.5] A"),
        ("bowden-steps", 0.0, "amplitude 0 A is outside (0, 2] A"),
        ("cable-spring", -5.0, "amplitude -5 N is outside (0, 600] N"),
        ("cable-spring", math.nan, "amplitude must be finite, got nan"),
        ("cable-spring", math.inf, "amplitude must be finite, got inf"),
    ],
)
def test_bad_experiment_requests_are_refused_and_change_nothing(
    name: str, amplitude: float | None, why: str
) -> None:
    rig = _rig()
    before = len(rig.events)
    result = rig.loop.experiment(name, amplitude, "test")
    assert not result.ok
    assert why in result.error
    assert rig.state() is RigState.IDLE
    assert len(rig.events) == before
    assert all(s.prosthesis_current_A == s.bowden_current_A == 0.0 for s in rig.run(20))


def test_an_experiment_is_refused_while_running_in_fault_or_in_another() -> None:
    rig = _rig()
    assert rig.loop.command("start", "test").ok
    rig.run(10)
    refused = rig.loop.experiment("ankle-steps", None, "test")
    assert not refused.ok
    assert "refused in state running: stop first" in refused.error
    assert rig.state() is RigState.RUNNING
    rig.loop.command("estop", "test")
    refused = rig.loop.experiment("ankle-steps", None, "test")
    assert not refused.ok
    assert "refused in state estop: reset first" in refused.error
    assert rig.state() is RigState.ESTOP
    rig.loop.command("reset", "test")
    assert rig.loop.experiment("bowden-steps", None, "test").ok
    refused = rig.loop.experiment("ankle-steps", None, "test")
    assert not refused.ok
    assert "refused in state experiment" in refused.error
    assert not rig.loop.command("start", "test").ok
    assert rig.state() is RigState.EXPERIMENT
    assert not rig.loop.command("confirm", "test").ok  # a simulated rig takes its poses


@pytest.mark.parametrize(
    ("command", "ending", "state"),
    [
        ("stop", "end bowden-steps: stopped by test", RigState.IDLE),
        ("estop", "end bowden-steps: aborted: E-STOP (test)", RigState.ESTOP),
    ],
)
def test_stop_and_estop_end_an_experiment_at_zero_current(
    command: str, ending: str, state: RigState
) -> None:
    rig = _rig()
    assert rig.loop.experiment("bowden-steps", None, "test").ok
    rig.run(1500)
    assert any(s.bowden_current_A != 0.0 for s in rig.run(100))
    assert rig.loop.command(command, "test").ok
    assert rig.state() is state
    assert rig.experiment_events()[-1][1].detail == ending
    assert all(s.bowden_current_A == s.prosthesis_current_A == 0.0 for s in rig.run(200))
    assert rig.experiment_events()[-1][0] is ExperimentPhase.END  # nothing after the end


def test_a_fault_ends_an_experiment_and_latches() -> None:
    rig = _rig()
    assert rig.loop.experiment("ankle-steps", None, "test").ok
    rig.run(900)
    rig.loop.inject("nan_ankle_angle", "test")
    rig.run(5)
    assert rig.state() is RigState.FAULT
    last = rig.experiment_events()[-1][1].detail
    assert last.startswith("end ankle-steps: aborted: non_finite_sensor")
    assert all(s.bowden_current_A == s.prosthesis_current_A == 0.0 for s in rig.run(200))


class _HardwareLike:
    """The simulated rig seen as hardware: no simulation controls, so the operator (this
    test) takes each pose on the simulator by hand and confirms it."""

    def __init__(self, inner: SimulatedBackend) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    @property
    def simulation(self) -> SimulationControls | None:
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.inner.close()


def test_on_hardware_each_part_waits_for_the_operators_confirm() -> None:
    spec = RigSpec(realtime=False)
    inner = SimulatedBackend(SimSettings(), normative_curves(1.0))
    bring_up(inner)
    events: list[Event] = []
    rig = Rig(RigLoop(spec, events.append, backend=_HardwareLike(inner)), events)  # type: ignore[arg-type]
    rig.run(100)
    assert rig.loop.experiment("cable-spring", 100.0, "test").ok
    samples = rig.run(2000)
    assert all(s.bowden_current_A == 0.0 for s in samples)  # waiting: nothing moves
    phase, event = rig.experiment_events()[-1]
    assert phase is ExperimentPhase.POSE
    assert event.detail.startswith("pose cable-spring 1 of 2: standing-knee-straight: attach")
    inner.take_pose(Pose.STANDING_KNEE_STRAIGHT)
    assert rig.loop.command("confirm", "operator").ok
    assert not rig.loop.command("confirm", "operator").ok  # nothing more to confirm
    rig.run(3000)
    assert any(s.bowden_force_N > 50.0 for s in rig.run(1000))
    while rig.experiment_events()[-1][0] is not ExperimentPhase.POSE:
        rig.run(100)
    assert "standing-knee-bent" in rig.experiment_events()[-1][1].detail
    inner.take_pose(Pose.STANDING_KNEE_BENT)
    assert rig.loop.command("confirm", "operator").ok
    rig.run_experiment()
    assert rig.experiment_events()[-1][1].detail == "end cable-spring: done"
    rig.loop.close()
