"""The identification experiments on the CAN backend, against the emulated rig.

The server's loop runs each experiment over python-can (tests/can_wire.py: the emulated
drives and sensor nodes, the simulated world behind them, its plant 20 % off nominal).
The CAN rig is hardware to the server: each part waits for the operator's confirm, and
the operator (this test) takes the pose in the emulated world first. The session's
telemetry and events, fitted as `biartic identify` fits a recording, recover what the
experiments determine within the limits of docs/identification.md.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from contract.experiments import ExperimentPhase, parse_experiment_detail
from contract.messages import Event, TelemetrySample
from contract.states import RigState
from identification.identify import identify_session
from recordings.session_reader import Session
from server.calibration import CalibrationLimits
from server.clock import Tick
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.safety import SafetyLimits
from tests.can_wire import EmulatedCanRig, register_wire, wire_config

PERIOD_S = 0.001
MISMATCH = 0.2
SEED = 4
"""A plant whose c_P and k_P are within 2 % of the data sheet (docs/identification.md: the
foot's damping reaches the ankle fit through them)."""


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> Iterator[EmulatedCanRig]:
    register_wire(monkeypatch)
    with EmulatedCanRig(wire_config(), seed=SEED, mismatch=MISMATCH) as emulated:
        yield emulated


class Operator:
    """Runs the loop tick by tick and does what a part's pose event asks, then confirms."""

    def __init__(self, rig: EmulatedCanRig) -> None:
        self.rig = rig
        self.events: list[Event] = []
        self.samples: list[TelemetrySample] = []
        limits = SafetyLimits(stale_after_s=0.05)
        calibration = CalibrationLimits(sample_age_max_s=0.05)
        spec = RigSpec(
            drivers="can", can=rig.config, realtime=False, limits=limits, calibration=calibration
        )
        self.loop = RigLoop(spec, self.events.append)
        self.seq = 0
        rig.world.hold_reference_pose(True)
        assert self.loop.command("calibrate", "test").ok
        self.run(round(spec.calibration.duration_s / PERIOD_S) + 1)
        rig.world.hold_reference_pose(False)
        assert self.events[-1].detail == "calibration done: kept in memory only", [
            e.detail for e in self.events[-3:]
        ]

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.samples.append(self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), 0.0))
            self.seq += 1

    def experiment(self, name: str) -> None:
        assert self.loop.experiment(name, None, "operator").ok
        answered, first = 0, len(self.events)
        while self.loop.state is RigState.EXPERIMENT:
            self.run(50)
            asks = [e for e in self.events[first:] if e.detail.endswith("confirm when ready")]
            if len(asks) > answered:
                parsed = parse_experiment_detail(asks[-1].detail)
                assert parsed is not None
                assert parsed[0] is ExperimentPhase.POSE
                pose = asks[-1].detail.split(": ")[1]
                self.rig.world.take_pose(pose)
                confirmed = self.loop.command("confirm", "operator")
                assert confirmed.ok, (confirmed.error, [e.detail for e in self.events[-4:]])
                answered += 1
        assert answered >= 1
        assert self.events[-2].detail == f"end {name}: done", self.events[-3:]


@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", ["ankle-steps", "bowden-steps"])
def test_the_step_experiments_on_the_can_rig_recover_the_plant(
    rig: EmulatedCanRig, name: str
) -> None:
    operator = Operator(rig)
    try:
        operator.experiment(name)
    finally:
        operator.loop.close()
    assert [e.detail for e in operator.events if e.kind == "fault"] == []
    session = Session(path=Path("can-rig"), samples=operator.samples, events=operator.events)
    found = identify_session(session)
    true = rig.world.true_params
    fit, plant = (found.ankle, true.ankle) if name == "ankle-steps" else (found.bowden, true.bowden)
    assert fit is not None
    c = plant.torque_constant_Nm_per_A
    inertia, viscous, coulomb = fit.theta
    assert inertia == pytest.approx(plant.motor_inertia_kg_m2 / c, rel=0.05)
    assert viscous == pytest.approx(plant.motor_viscous_Nm_s_per_rad / c, rel=0.05)
    assert coulomb == pytest.approx(plant.motor_coulomb_Nm / c, rel=0.20)


@pytest.mark.timeout(600)
def test_the_cable_spring_on_the_can_rig_recovers_a_and_b(rig: EmulatedCanRig) -> None:
    operator = Operator(rig)
    try:
        operator.experiment("cable-spring")
    finally:
        operator.loop.close()
    assert [e.detail for e in operator.events if e.kind == "fault"] == []
    session = Session(path=Path("can-rig"), samples=operator.samples, events=operator.events)
    fit = identify_session(session).cable
    assert fit is not None
    true = rig.world.true_params.bowden
    assert fit.a_N_per_m2 == pytest.approx(true.stiffness_quadratic_N_per_m2, rel=0.05)
    assert fit.b_N_per_m == pytest.approx(true.stiffness_linear_N_per_m, rel=0.05)
    assert len(fit.offsets_m) == 2  # knee straight, then bent: one slack each
