"""The loop body's state machine and safety, driven tick by tick in this process.

Each safety mechanism is triggered by injecting its fault at the hardware boundary of
the simulated rig (drivers/sim/faults.py) and must end in `fault` with both currents
zero, latched until `reset`. The real server process is tested in test_server_bus.py.
"""

from __future__ import annotations

import itertools
import math

import pytest

from contract.messages import Event, TelemetrySample
from contract.states import FaultCode, RigState
from drivers.sim.faults import InjectedFault
from server.clock import Tick
from server.params import ControlParams
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.safety import SafetyLimits

PERIOD_S = 0.001


class Rig:
    """A RigLoop with a tick counter and the events it emitted."""

    def __init__(self, spec: RigSpec | None = None) -> None:
        self.events: list[Event] = []
        self.loop = RigLoop(spec or RigSpec(realtime=False), self.events.append)
        self.seq = 0

    def run(self, ticks: int, lateness_s: float = 0.0) -> list[TelemetrySample]:
        samples = []
        for _ in range(ticks):
            samples.append(self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), lateness_s))
            self.seq += 1
        return samples


def _state(rig: Rig) -> RigState:
    """Read through a call, so a type checker does not narrow it across commands."""
    return rig.loop.state


@pytest.fixture
def rig() -> Rig:
    return Rig()


def _currents(samples: list[TelemetrySample]) -> list[tuple[float, float]]:
    return [(s.prosthesis_current_A, s.bowden_current_A) for s in samples]


def test_idle_commands_no_current_and_running_does(rig: Rig) -> None:
    assert all(c == (0.0, 0.0) for c in _currents(rig.run(500)))
    assert rig.loop.command("start", "test").ok
    assert _state(rig) is RigState.RUNNING
    running = rig.run(3000)
    assert any(abs(p) > 0.5 for p, _ in _currents(running))


def test_estop_zeroes_currents_from_the_next_tick_and_latches(rig: Rig) -> None:
    rig.loop.command("start", "test")
    rig.run(2000)
    assert rig.loop.command("estop", "test").ok
    after = rig.run(2000)
    assert _state(rig) is RigState.ESTOP
    assert all(c == (0.0, 0.0) for c in _currents(after))
    refused = rig.loop.command("start", "test")
    assert not refused.ok
    assert "reset" in refused.error
    assert rig.loop.command("reset", "test").ok
    assert _state(rig) is RigState.IDLE
    assert rig.loop.command("start", "test").ok


def test_estop_is_accepted_in_every_state(rig: Rig) -> None:
    for prepare in ((), ("start",), ("start", "stop")):
        for name in prepare:
            rig.loop.command(name, "test")
        rig.run(10)
        assert rig.loop.command("estop", "test").ok
        assert _state(rig) is RigState.ESTOP
        rig.loop.command("reset", "test")
    rig.loop.fault(FaultCode.INTERNAL, "drill")
    assert rig.loop.command("estop", "test").ok
    assert _state(rig) is RigState.ESTOP


def test_stop_fades_the_currents_to_zero_then_idles(rig: Rig) -> None:
    rig.loop.command("start", "test")
    rig.run(2000)
    assert rig.loop.command("stop", "test").ok
    assert _state(rig) is RigState.STOPPING
    ramp = rig.run(round(rig.loop.spec.stop_ramp_s / PERIOD_S) + 5)
    assert _state(rig) is RigState.IDLE
    assert _currents(ramp)[-1] == (0.0, 0.0)
    states = [e.detail for e in rig.events if e.kind == "state"]
    assert any("stopping -> idle" in d for d in states)


@pytest.mark.parametrize(
    ("fault", "code"),
    [
        (InjectedFault.NAN_ANKLE_ANGLE, FaultCode.NON_FINITE_SENSOR),
        (InjectedFault.STALE_FORCE, FaultCode.STALE_SENSOR),
        (InjectedFault.BOWDEN_DRIVE_SILENT, FaultCode.DRIVER_NOT_ANSWERING),
        (InjectedFault.CABLE_OVERLOAD, FaultCode.CABLE_FORCE_LIMIT),
        (InjectedFault.PROSTHESIS_OVERLOAD, FaultCode.TORQUE_LIMIT),
        (InjectedFault.ANKLE_OUT_OF_RANGE, FaultCode.ANKLE_RANGE),
    ],
)
def test_each_injected_fault_latches_a_fault_with_zero_current(
    rig: Rig, fault: InjectedFault, code: FaultCode
) -> None:
    rig.loop.command("start", "test")
    rig.run(1500)
    rig.loop.inject(fault.value)
    after = rig.run(50)
    assert _state(rig) is RigState.FAULT
    assert any(f.startswith(code.value) for f in rig.loop.faults)
    first_fault = next(i for i, s in enumerate(after) if s.prosthesis_current_A == 0.0)
    assert all(c == (0.0, 0.0) for c in _currents(after[first_fault:]))
    # latched: clearing the cause does not clear the fault
    rig.loop.inject(InjectedFault.NONE.value)
    rig.run(100)
    assert _state(rig) is RigState.FAULT
    assert not rig.loop.command("start", "test").ok
    assert rig.loop.command("reset", "test").ok
    rig.run(10)
    assert _state(rig) is RigState.IDLE


def test_consecutive_overruns_fault(rig: Rig) -> None:
    limits = rig.loop.spec.limits
    rig.loop.command("start", "test")
    rig.run(100)
    rig.run(limits.max_consecutive_overruns, lateness_s=2 * limits.overrun_threshold_s)
    assert _state(rig) is RigState.RUNNING  # up to the limit is tolerated
    rig.run(1, lateness_s=2 * limits.overrun_threshold_s)
    assert _state(rig) is RigState.FAULT
    assert rig.loop.faults[0].startswith(FaultCode.OVERRUNS.value)


def test_deadman_faults_only_a_rig_that_moves(rig: Rig) -> None:
    rig.loop.deadman()
    assert _state(rig) is RigState.IDLE
    rig.loop.command("start", "test")
    rig.run(10)
    rig.loop.deadman()
    after = rig.run(10)
    assert _state(rig) is RigState.FAULT
    assert all(c == (0.0, 0.0) for c in _currents(after))


def test_kappa_steps_are_slewed(rig: Rig) -> None:
    from server.rig_loop import ParamChange  # noqa: PLC0415

    rig.loop.command("start", "test")
    rig.run(100)
    rig.loop.change_params(ParamChange(ControlParams(kappa=1.0), "test"))
    kappas = [s.kappa for s in rig.run(2000)]
    steps = [b - a for a, b in itertools.pairwise(kappas)]
    assert max(steps) <= 0.5 * PERIOD_S + 1e-12
    assert kappas[-1] == pytest.approx(1.0)
    event = next(e for e in rig.events if e.kind == "param")
    assert event.old == {"kappa": 0.3}
    assert event.new == {"kappa": 1.0}
    assert event.who == "test"


def test_unknown_command_is_refused(rig: Rig) -> None:
    result = rig.loop.command("launch", "test")
    assert not result.ok
    assert "launch" in result.error


def test_end_stop_ramp_fades_current_pushing_into_the_stop() -> None:
    from drivers.params.ankle_prosthesis import AnkleProsthesisParams  # noqa: PLC0415
    from server.safety import SafetyGate  # noqa: PLC0415
    from server.sensing import SensorFrame  # noqa: PLC0415

    ankle = AnkleProsthesisParams()
    gate = SafetyGate(SafetyLimits(), ankle, 30.0, 40.0)
    gate.enabled = True
    frame = SensorFrame()
    frame.ankle_angle_rad = 0.0
    assert gate.apply(10.0, 10.0, frame) == (10.0, 10.0)
    assert gate.apply(100.0, -100.0, frame) == (30.0, -40.0)  # saturated
    frame.ankle_angle_rad = ankle.ankle_min_rad + math.radians(2.5)  # halfway into the ramp
    prosthesis, bowden = gate.apply(10.0, 10.0, frame)
    assert prosthesis == pytest.approx(5.0)
    assert bowden == pytest.approx(5.0)
    assert gate.apply(-10.0, 0.0, frame) == (-10.0, 0.0)  # away from the stop passes
    frame.ankle_angle_rad = ankle.ankle_max_rad
    assert gate.apply(-10.0, 10.0, frame) == (0.0, 10.0)
    gate.enabled = False
    assert gate.apply(10.0, 10.0, frame) == (0.0, 0.0)
    frame.ankle_angle_rad = math.nan
    gate.enabled = True
    assert all(math.isfinite(c) for c in gate.apply(math.nan, 5.0, frame))


def test_safety_limits_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="bowden_force_limit_N"):
        SafetyLimits(bowden_force_limit_N=math.nan)
    with pytest.raises(ValueError, match="max_consecutive_overruns"):
        SafetyLimits(max_consecutive_overruns=0)
    with pytest.raises(ValueError, match="deadman_timeout_s"):
        SafetyLimits(deadman_timeout_s=-1.0)
