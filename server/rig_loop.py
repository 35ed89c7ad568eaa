"""One rig's loop body with its state machine: what the loop process does every tick.

States: idle (currents zero, everything measured and published), running (the currents
fade in over `stop_ramp_s` after start), stopping (they fade to zero over `stop_ramp_s`,
then idle), estop and fault (zero current,
latched until `reset`). E-STOP is accepted in every state; `start` is refused from
estop and fault. Every change is an event with its tick seq.

Per tick: slew kappa and k_A towards their targets, `ControlStack.step` (sensors,
phase, reference, allocation, controllers; the currents pass `SafetyGate.apply`), then
`SafetyGate.check`; a fault zeroes both currents in the same tick, before the world
moves on. A driver that raises counts as a fault too. `RigLoop` knows nothing of
processes or the bus: the loop process (server/loop_process.py) feeds it messages and
ticks, and tests can drive it directly.
Dataflow position: the body of the real-time loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

from contract.messages import Event, TelemetrySample
from contract.states import FaultCode, RigState
from drivers.interfaces import DriverNotAnsweringError
from drivers.sim.faults import FaultyDevices, InjectedFault
from drivers.sim.rig import SimRigConfig, SimulatedRig
from drivers.sim.wearer import WearerGait
from drivers.sim.wearer_params import WearerParams
from server.clock import Tick
from server.control.design_summary import design_dict
from server.normative import ankle_reference, normative_curves
from server.params import PARAM_SPECS, params_as_dict
from server.reference import ReferenceTable
from server.safety import SafetyGate, SafetyLimits
from server.stack import ControllerKind, ControlParams, ControlStack

COMMANDS = ("start", "stop", "estop", "reset", "marker")


@dataclass(frozen=True, slots=True)
class RigSpec:
    """Everything the loop process needs to build its rig; picklable."""

    rig: str = "demo"
    params: ControlParams = field(default_factory=ControlParams)
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    controller: ControllerKind = ControllerKind.FF_PISF
    seed: int = 1
    mismatch: float = 0.0
    period_s: float = 0.001
    stop_ramp_s: float = 0.5
    realtime: bool = True
    """Ask for SCHED_FIFO, a pinned CPU and locked memory (server/realtime.py)."""
    cpu: int | None = None
    """The CPU to pin the loop to; None: the last one. Two loops on one machine need two."""


@dataclass(frozen=True, slots=True)
class ParamChange:
    """A validated parameter set from the bus side, with what it needs precomputed."""

    params: ControlParams
    who: str
    reference: ReferenceTable | None = None
    """New normative curves when the gait speed changed."""
    gait: WearerGait | None = None
    """The simulated wearer's new gait when the speed changed."""


def prepare_change(current: ControlParams, new: ControlParams, who: str) -> ParamChange:
    """Build the speed-dependent tables off the loop (they take milliseconds)."""
    if new.gait_speed_m_s == current.gait_speed_m_s:
        return ParamChange(new, who)
    speed = new.gait_speed_m_s
    return ParamChange(new, who, ReferenceTable(ankle_reference(speed)), normative_curves(speed))


@dataclass(slots=True)
class CommandResult:
    ok: bool
    error: str = ""


class RigLoop:
    """The simulated rig, its control stack and safety, and the state machine."""

    def __init__(self, spec: RigSpec, emit: Callable[[Event], None]) -> None:
        self.spec = spec
        self._emit = emit
        p = spec.params
        curves = normative_curves(p.gait_speed_m_s)
        wearer = WearerParams(user_mass_kg=p.user_mass_kg, gait_speed_m_s=p.gait_speed_m_s)
        config = SimRigConfig(
            wearer=wearer, seed=spec.seed, mismatch=spec.mismatch, period_s=spec.period_s
        )
        self.rig = SimulatedRig(config, curves)
        self._toe_off_phase = curves.toe_off_phase
        rig = self.rig
        self.faulty = FaultyDevices(rig.devices, clock_s=lambda: rig.time_s)
        self.stack = ControlStack(
            self.faulty.devices,
            config.ankle,
            config.bowden,
            p,
            ReferenceTable(ankle_reference(p.gait_speed_m_s)),
            curves.stride_time_s,
            spec.controller,
        )
        self.gate = SafetyGate(
            spec.limits, config.ankle, config.ankle.current_limit_A, config.bowden.current_limit_A
        )
        self.stack.gate = self.gate
        self.stack.start()
        self.state = RigState.IDLE
        self.faults: list[str] = []
        self.target = params_as_dict(p)
        self.applied = dict(self.target)
        self.applied_changed = True
        """The loop process copies `applied` to shared memory when this is set."""
        self._slew = {
            name: math.inf if param.slew_per_s is None else param.slew_per_s * spec.period_s
            for name, param in PARAM_SPECS.items()
        }
        self.seq = 0
        self.t_s = 0.0
        self._last_sample: TelemetrySample | None = None
        self._stop_step = spec.period_s / spec.stop_ramp_s
        self.driver_health = "ok"

    # commands ---------------------------------------------------------------------------

    def command(self, name: str, who: str, text: str = "") -> CommandResult:
        """One operator command; refused commands say why and change nothing."""
        if name == "estop":
            self._enter(RigState.ESTOP, f"E-STOP ({who})")
            return CommandResult(True)
        if name == "marker":
            self._event("marker", text or "marker", who=who)
            return CommandResult(True)
        handler = {"start": self._start, "stop": self._stop, "reset": self._reset}.get(name)
        if handler is None:
            return CommandResult(False, f"unknown command {name!r} (known: {', '.join(COMMANDS)})")
        return handler(who)

    def _start(self, who: str) -> CommandResult:
        state = self.state
        if state is not RigState.IDLE:
            why = ": reset first" if state in (RigState.ESTOP, RigState.FAULT) else ""
            return CommandResult(False, f"start refused in state {state}{why}")
        self.stack.start()
        self.gate.output_scale = 0.0  # fades in over stop_ramp_s: no torque step at start
        self.gate.enabled = True
        self._enter(RigState.RUNNING, f"start by {who}")
        return CommandResult(True)

    def _stop(self, who: str) -> CommandResult:
        if self.state is RigState.RUNNING:
            self._enter(RigState.STOPPING, f"stop by {who}")
        elif self.state is not RigState.STOPPING:
            return CommandResult(False, f"stop refused in state {self.state}: not running")
        return CommandResult(True)

    def _reset(self, who: str) -> CommandResult:
        if self.state in (RigState.ESTOP, RigState.FAULT):
            self.faults = []
            self.faulty.inject(InjectedFault.NONE)
            self.driver_health = "ok"
            self._enter(RigState.IDLE, f"reset by {who}")
        elif self.state is not RigState.IDLE:
            return CommandResult(False, f"reset refused in state {self.state}: stop first")
        return CommandResult(True)

    def change_params(self, change: ParamChange) -> None:
        """Take a validated set: mass and speed now, kappa and k_A slewed from here."""
        old = dict(self.target)
        new = params_as_dict(change.params)
        self.target = new
        for name, param in PARAM_SPECS.items():
            if param.slew_per_s is None:
                self.applied[name] = new[name]
        if change.reference is not None:
            self.stack.set_reference(change.reference)
        if change.gait is not None:
            self.rig.wearer.change_gait(change.gait)
        if new["user_mass_kg"] != old["user_mass_kg"]:
            wearer = self.rig.wearer
            wearer.params = dataclasses.replace(wearer.params, user_mass_kg=new["user_mass_kg"])
        self._apply_params()
        changed = {k: v for k, v in new.items() if v != old[k]}
        self._event(
            "param",
            ", ".join(f"{k} {old[k]:g} -> {v:g}" for k, v in changed.items()) or "no change",
            old={k: old[k] for k in changed},
            new=changed,
            who=change.who,
        )

    def design(self) -> dict[str, object]:
        """The controllers as designed, and what the stride metrics need to read a run."""
        stack = self.stack
        return {
            "controller": str(self.spec.controller),
            "period_s": self.spec.period_s,
            "ankle": design_dict(stack.ankle_controller),
            "bowden": design_dict(stack.bowden_controller),
            "toe_off_phase": self._toe_off_phase,
        }

    def inject(self, fault: InjectedFault, who: str = "") -> None:
        self.faulty.inject(fault)
        self._event("command", f"injected fault {fault}", who=who)

    def deadman(self) -> None:
        if self.state in (RigState.RUNNING, RigState.STOPPING):
            self.fault(FaultCode.DEADMAN, "every operator console's heartbeat is gone")

    def fault(self, code: FaultCode, detail: str) -> None:
        """Latch a fault: zero current now; each distinct fault is one event."""
        self.gate.enabled = False
        self._write_zero()
        entry = f"{code}: {detail}"
        if entry in self.faults:
            return
        self.faults.append(entry)
        self._event("fault", entry)
        if self.state is not RigState.ESTOP:
            self._enter(RigState.FAULT, entry)

    # the tick ---------------------------------------------------------------------------

    def tick(self, tick: Tick, lateness_s: float) -> TelemetrySample:
        """One tick: slews, the stack through the gate, the checks. Returns the sample."""
        self.seq = tick.seq
        self.t_s = tick.t_s
        if self.applied != self.target:
            self._slew_params()
        try:
            sample = self.stack.step(tick)
        except DriverNotAnsweringError as error:
            self.driver_health = f"not answering: {error}"
            self.fault(FaultCode.DRIVER_NOT_ANSWERING, str(error))
            return self._zero_currents(self._fallback_sample(tick))
        except Exception as error:  # any bug in a tick must end at zero current, latched
            self.fault(FaultCode.INTERNAL, f"{type(error).__name__}: {error}")
            return self._zero_currents(self._fallback_sample(tick))
        if self.state is RigState.STOPPING:
            self._ramp_down()
        elif self.state is RigState.RUNNING and self.gate.output_scale < 1.0:
            self.gate.output_scale = min(self.gate.output_scale + self._stop_step, 1.0)
        # overruns matter while currents flow; idle, a late tick harms nothing
        moving = self.state is RigState.RUNNING or self.state is RigState.STOPPING
        code = self.gate.check(
            self.stack.sensors.frame,
            lateness_s if moving else 0.0,
            self.stack.devices.sample_age_s(),
        )
        if code is not None and self.state not in (RigState.FAULT, RigState.ESTOP):
            self.fault(code, self.gate.fault_detail)
        if not self.gate.enabled and (
            sample.prosthesis_current_A != 0.0 or sample.bowden_current_A != 0.0
        ):
            sample = self._zero_currents(sample)
        self._last_sample = sample
        return sample

    def advance_world(self) -> None:
        self.rig.advance(self.spec.period_s)

    def close(self) -> None:
        self.gate.enabled = False
        self._write_zero()
        self.rig.__exit__(None, None, None)

    # internals --------------------------------------------------------------------------

    def _ramp_down(self) -> None:
        gate = self.gate
        gate.output_scale = max(gate.output_scale - self._stop_step, 0.0)
        if gate.output_scale == 0.0:
            gate.enabled = False
            self._enter(RigState.IDLE, "stop ramp finished")

    def _slew_params(self) -> None:
        for name, target in self.target.items():
            now = self.applied[name]
            step = self._slew[name]
            self.applied[name] = min(max(target, now - step), now + step)
        self._apply_params()

    def _apply_params(self) -> None:
        self.stack.set_params(ControlParams(**self.applied))
        self.applied_changed = True

    def _enter(self, state: RigState, why: str) -> None:
        if state in (RigState.ESTOP, RigState.FAULT, RigState.IDLE):
            self.gate.enabled = False
            self._write_zero()
        previous = self.state
        self.state = state
        if previous is not state:
            self._event("state", f"{previous} -> {state}: {why}")

    def _write_zero(self) -> None:
        devices = self.rig.devices  # the real drives, under any injected fault
        for drive in (devices.ankle_drive, devices.bowden_drive):
            drive.command_current(0.0)

    def _zero_currents(self, sample: TelemetrySample) -> TelemetrySample:
        self._write_zero()
        return msgspec.structs.replace(sample, prosthesis_current_A=0.0, bowden_current_A=0.0)

    def _fallback_sample(self, tick: Tick) -> TelemetrySample:
        last = self._last_sample
        if last is None:
            return _empty_sample(tick, self.applied["kappa"])
        return msgspec.structs.replace(
            last, seq=tick.seq, t_s=tick.t_s, touchdown=False, tick_monotonic_ns=tick.monotonic_ns
        )

    def _event(
        self,
        kind: str,
        detail: str,
        old: dict[str, float] | None = None,
        new: dict[str, float] | None = None,
        who: str = "",
    ) -> None:
        self._emit(
            Event(
                seq=self.seq,
                kind=kind,
                detail=detail,
                t_s=self.t_s,
                old=old,
                new=new,
                who=who,
                state=str(self.state),
            )
        )


def _empty_sample(tick: Tick, kappa: float) -> TelemetrySample:
    zero = dict.fromkeys(TelemetrySample.__struct_fields__, 0.0)
    zero |= {"seq": tick.seq, "t_s": tick.t_s, "touchdown": False, "kappa": kappa}
    zero["tick_monotonic_ns"] = tick.monotonic_ns
    return msgspec.convert(zero, TelemetrySample)
