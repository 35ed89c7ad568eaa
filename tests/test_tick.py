"""The server's tick against a backend: checks before the write, true time, sample ages.

A recording backend wraps the simulated one and logs every current written to each
drive with the tick it was written in, as a CAN bus would carry it: a frame once sent
cannot be taken back, so no non-zero current may be written in or after the tick that
finds a fault. The ticks come from `deadline_ticks`, the real-time loop's own clock,
over scripted deadlines, so a stall skips deadlines exactly as it does on the wall clock.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

import pytest

from contract.messages import Event, TelemetrySample
from contract.states import TESTROBOT_FAULT_CODES, FaultCode, RigState
from drivers.backends import SimSettings
from drivers.interfaces import (
    AnkleProsthesisParams,
    BackendFault,
    BowdenActuatorParams,
    BusCounts,
    ImuSample,
    LegSegments,
    MotorDrive,
    MotorDriveState,
    RigCalibration,
    RigDevices,
    SimulationControls,
    SimulationTruth,
)
from drivers.sim.backend import SimulatedBackend
from server.clock import deadline_ticks
from server.normative import normative_curves
from server.rig_loop import RigLoop, bring_up
from server.rig_spec import RigSpec
from server.safety import SafetyGate, SafetyLimits
from server.sensing import SensorFrame

PERIOD_S = 0.001


class ScriptedDeadlines:
    """Deadlines that pass at once; `stall(n)` makes the next wake-up miss n of them."""

    def __init__(self) -> None:
        self.deadline_index = -1
        self._missed = 0

    def stall(self, deadlines: int) -> None:
        self._missed = deadlines

    def wait(self) -> int:
        missed, self._missed = self._missed, 0
        self.deadline_index += 1 + missed
        return round(missed * PERIOD_S * 1e9)


@dataclass
class Written:
    """Every current written: (tick seq, drive, current)."""

    rows: list[tuple[int, str, float]] = field(default_factory=list)
    seq: int = -1


class RecordingDrive:
    def __init__(self, inner: MotorDrive, name: str, written: Written) -> None:
        self._inner = inner
        self._name = name
        self._written = written

    @property
    def current_limit_A(self) -> float:
        return self._inner.current_limit_A

    def read(self) -> MotorDriveState:
        return self._inner.read()

    def command_current(self, current_A: float) -> None:
        self._written.rows.append((self._written.seq, self._name, current_A))
        self._inner.command_current(current_A)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.command_current(0.0)


class BrokenImu:
    """An IMU whose driver has a bug once armed: it raises something no driver should."""

    def __init__(self, inner: RigDevices) -> None:
        self._inner = inner.shank_imu
        self.broken = False

    def read(self) -> ImuSample:
        if self.broken:
            raise KeyError("imu frame decoder")
        return self._inner.read()


class RecordingBackend:
    """The simulated backend with every drive write recorded."""

    def __init__(self) -> None:
        p = RigSpec().params
        self.sim = SimulatedBackend(SimSettings(), normative_curves(p.gait_speed_m_s))
        self.sim.open()
        self.written = Written()
        self.fault: BackendFault | None = None
        """What the bus reports, as a CAN backend would (an EMCY, bus-off)."""
        inner = self.sim.devices
        self.imu = BrokenImu(inner)
        self._devices = dataclasses.replace(
            inner,
            ankle_drive=RecordingDrive(inner.ankle_drive, "ankle", self.written),
            bowden_drive=RecordingDrive(inner.bowden_drive, "bowden", self.written),
            shank_imu=self.imu,
        )

    kind = "sim"

    @property
    def devices(self) -> RigDevices:
        return self._devices

    @property
    def ankle(self) -> AnkleProsthesisParams:
        return self.sim.ankle

    @property
    def bowden(self) -> BowdenActuatorParams:
        return self.sim.bowden

    @property
    def segments(self) -> LegSegments:
        return self.sim.segments

    @property
    def simulation(self) -> SimulationControls:
        return self.sim

    @property
    def calibration(self) -> RigCalibration:
        return self.sim.calibration

    def open(self) -> None:
        self.sim.open()

    def configure(self) -> None:
        self.sim.configure()

    def calibrate(self) -> None:
        self.sim.calibrate()

    def enable(self) -> None:
        self.sim.enable()

    def sync(self, t_s: float) -> None:
        self.sim.sync(t_s)

    def now_ns(self) -> int:
        return self.sim.now_ns()

    @property
    def counts(self) -> BusCounts:
        return self.sim.counts

    def check(self) -> BackendFault | None:
        return self.fault

    def clear_faults(self) -> None:
        self.fault = None

    def close(self) -> None:
        for drive in (self._devices.ankle_drive, self._devices.bowden_drive):
            drive.command_current(0.0)
        self.sim.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Walk:
    """A RigLoop on a backend, ticked by `deadline_ticks` over scripted deadlines."""

    def __init__(self, backend: RecordingBackend, limits: SafetyLimits | None = None) -> None:
        self.events: list[Event] = []
        self.backend = backend
        spec = RigSpec(realtime=False, limits=limits or SafetyLimits())
        bring_up(backend)
        self.loop = RigLoop(spec, self.events.append, backend)
        self.deadlines = ScriptedDeadlines()
        self._ticks = deadline_ticks(self.deadlines, PERIOD_S)
        self.truth: list[SimulationTruth] = []

    def run(self, ticks: int) -> list[TelemetrySample]:
        samples = []
        for _ in range(ticks):
            tick, lateness_s = next(self._ticks)
            self.backend.written.seq = tick.seq
            samples.append(self.loop.tick(tick, lateness_s))
            self.truth.append(self.backend.sim.truth())
        return samples

    def fault_seq(self) -> int:
        return next(e.seq for e in self.events if e.kind == "fault")


def _inject(name: str) -> Callable[[Walk], None]:
    return lambda walk: walk.loop.inject(name)


def _stall(walk: Walk) -> None:
    walk.deadlines.stall(25)  # one wake-up 25 ms late: past the 20 ms stall limit


def _deadman(walk: Walk) -> None:
    walk.loop.deadman()


def _bug(walk: Walk) -> None:
    walk.backend.imu.broken = True


def _emcy(walk: Walk) -> None:
    walk.backend.fault = BackendFault("drive_fault", "ankle_drive: EMCY 0x2310 (overcurrent)")


def _bus_off(walk: Walk) -> None:
    walk.backend.fault = BackendFault("bus_error", "drives: bus-off")


FAULTS: dict[FaultCode, Callable[[Walk], None]] = {
    FaultCode.NON_FINITE_SENSOR: _inject("nan_ankle_angle"),
    FaultCode.STALE_SENSOR: _inject("stale_force"),
    FaultCode.DRIVER_NOT_ANSWERING: _inject("bowden_drive_silent"),
    FaultCode.OVERRUNS: _stall,
    FaultCode.TORQUE_LIMIT: _inject("prosthesis_overload"),
    FaultCode.CABLE_FORCE_LIMIT: _inject("cable_overload"),
    FaultCode.ANKLE_RANGE: _inject("ankle_out_of_range"),
    FaultCode.DEADMAN: _deadman,
    FaultCode.INTERNAL: _bug,
    FaultCode.DRIVE_FAULT: _emcy,
    FaultCode.BUS_ERROR: _bus_off,
}


BYPASS_FAULT_CODES = [code for code in FaultCode if code not in TESTROBOT_FAULT_CODES]
"""The bypass rig's codes; the test robot's own are caused in tests/test_robot_loop.py."""


def test_every_fault_code_of_the_bypass_rig_has_a_way_to_be_caused() -> None:
    assert set(FAULTS) == set(BYPASS_FAULT_CODES)


@pytest.mark.parametrize("code", BYPASS_FAULT_CODES, ids=[c.value for c in BYPASS_FAULT_CODES])
def test_no_nonzero_current_is_written_in_or_after_the_tick_that_finds_a_fault(
    code: FaultCode,
) -> None:
    walk = Walk(RecordingBackend())
    assert walk.loop.command("start", "test").ok
    walk.run(1500)  # mid-stride, currents well away from zero
    FAULTS[code](walk)
    next_tick = walk.backend.written.seq + 1
    walk.run(200)
    assert walk.loop.state is RigState.FAULT
    assert walk.loop.faults[0].startswith(f"{code.value}:")
    # a fault latched between ticks (the deadman) carries the last tick's seq
    found = max(walk.fault_seq(), next_tick)
    rows = walk.backend.written.rows
    before = [current for seq, _, current in rows if 0 <= seq < found]
    assert any(abs(current) > 0.5 for current in before)  # the drives were driven
    late = [(seq, drive, current) for seq, drive, current in rows if seq >= found]
    assert late
    assert all(current == 0.0 for _, _, current in late), late[:5]
    # one write per drive per tick, the faulting tick included: zero and nothing else
    per_tick = [(seq, drive) for seq, drive, _ in late if seq >= 0]
    assert len(per_tick) == len(set(per_tick))


def test_a_stall_past_the_limit_faults_at_once_only_while_currents_flow() -> None:
    idle = Walk(RecordingBackend())
    idle.run(100)
    idle.deadlines.stall(100)
    idle.run(10)
    assert idle.loop.state is RigState.IDLE
    walk = Walk(RecordingBackend(), SafetyLimits(stall_limit_s=0.030))
    walk.loop.command("start", "test")
    walk.run(1000)
    walk.deadlines.stall(25)  # 25 ms: under this rig's 30 ms limit
    walk.run(10)
    assert walk.loop.state is RigState.RUNNING
    walk.deadlines.stall(35)
    walk.run(1)
    assert _state(walk) is RigState.FAULT
    assert "woke 35.0 ms late (stall limit 30 ms)" in walk.loop.faults[0]


def _state(walk: Walk) -> RigState:
    """Read through a call, so a type checker does not narrow it across ticks."""
    return walk.loop.state


def test_stale_sensor_names_the_device_that_went_stale() -> None:
    walk = Walk(RecordingBackend())
    walk.loop.command("start", "test")
    walk.run(100)
    walk.loop.inject("stale_force")
    walk.run(10)
    detail = walk.loop.faults[0]
    assert detail.startswith("stale_sensor: bowden_force_sensor: newest sample is"), detail
    assert walk.loop.oldest_sample_age_s > SafetyLimits().stale_after_s
    missed = re.search(r"none new in (\d+) ticks \(limit 5\.0 ms\)", detail)
    assert missed is not None, detail
    assert int(missed.group(1)) >= 5, detail


def test_a_late_tick_is_the_loops_not_a_device_that_answered_the_tick_before() -> None:
    """The loop woke 4 ms late and this tick's frame is not in yet: the newest sample is
    older than the 3 ms limit, but the device missed one tick, not the limit's three."""
    gate = SafetyGate(SafetyLimits(stale_after_s=0.003), AnkleProsthesisParams(), 30.0, 40.0)
    frame = SensorFrame()
    assert gate.check(frame, 0.0, 0.0042, "ankle_drive", missed_ticks=1) is None
    assert gate.check(frame, 0.0, 0.0042, "ankle_drive", missed_ticks=2) is None
    # silent for three ticks on time, and older than the limit: stale
    assert gate.check(frame, 0.0, 0.0034, "ankle_drive", missed_ticks=3) is FaultCode.STALE_SENSOR
    assert "ankle_drive: newest sample is 3.4 ms old, none new in 3 ticks" in gate.fault_detail
    # a stuck sensor's frames come on time, each the same: three ticks without a new
    # sample are the limit, whatever the age
    assert gate.check(frame, 0.0, 0.0030, "shank_imu", missed_ticks=3) is FaultCode.STALE_SENSOR


def test_idle_a_stale_device_latches_nothing_but_start_is_refused_naming_it() -> None:
    walk = Walk(RecordingBackend())
    walk.run(100)
    walk.loop.inject("stale_force")
    walk.run(10)  # zero current: a late frame harms nothing, like a late tick
    assert _state(walk) is RigState.IDLE
    refused = walk.loop.command("start", "test")
    assert not refused.ok
    assert refused.error.startswith("start refused: bowden_force_sensor's newest sample is")
    walk.loop.inject("none")  # the load cell sends again
    walk.run(2)
    assert walk.loop.command("start", "test").ok
    walk.loop.inject("stale_force")
    walk.run(10)
    assert _state(walk) is RigState.FAULT  # while currents flow, it latches


def _touchdown_errors_s(walk: Walk, samples: list[TelemetrySample]) -> list[tuple[float, float]]:
    """(t_s, detected touchdown time minus the true one) for each detected touchdown."""
    truth = walk.truth
    true_touchdowns = [
        now.time_s
        for before, now in itertools.pairwise(truth)
        if now.stride_index > before.stride_index
    ]
    return [
        (s.t_s, s.t_s - min(true_touchdowns, key=lambda t: abs(t - s.t_s)))
        for s in samples
        if s.touchdown
    ]


def test_a_50_ms_stall_leaves_stride_time_and_gait_phase_on_the_simulators_time() -> None:
    limits = SafetyLimits(stall_limit_s=0.1)  # the stall itself must not fault here
    steady, stalled = Walk(RecordingBackend(), limits), Walk(RecordingBackend(), limits)
    for walk in (steady, stalled):
        walk.loop.command("start", "test")
    # mid-stance of the fifth stride, away from a touchdown
    before_steady, before_stalled = steady.run(5500), stalled.run(5500)
    stalled.deadlines.stall(50)
    after_stalled = stalled.run(6000 - 50)
    after_steady = steady.run(6000)[50:]  # the same deadlines as the stalled walk's
    assert stalled.loop.state is RigState.RUNNING
    assert [s.t_s for s in after_stalled] == pytest.approx([s.t_s for s in after_steady])
    # the world ran on through the stall: the simulator's truth is at the tick's time
    assert stalled.truth[-1].time_s == pytest.approx(after_stalled[-1].t_s)
    # the estimate's error against the truth is what it is without the stall, within 1 ms
    steady_errors = _touchdown_errors_s(steady, before_steady + after_steady)
    stalled_errors = _touchdown_errors_s(stalled, before_stalled + after_stalled)
    after = [(t, e) for t, e in stalled_errors if t > 5.55]
    assert len(after) >= 4
    for (t_a, e_a), (t_b, e_b) in zip(steady_errors[-len(after) :], after, strict=True):
        assert t_a == pytest.approx(t_b, abs=1e-3)
        assert abs(e_a - e_b) <= 1e-3
    for steady_sample, stalled_sample in zip(after_steady, after_stalled, strict=True):
        stride_s = steady_sample.stride_time_s
        assert abs(stalled_sample.stride_time_s - stride_s) <= 1e-3
        phase_error_s = abs(stalled_sample.gait_phase - steady_sample.gait_phase) * stride_s
        assert phase_error_s <= 1e-3
