"""One rig's loop body with its state machine: what the loop process does every tick.

States (contract/states.py): idle (currents zero, everything measured and published),
running (the currents fade in over `stop_ramp_s` after start), stopping (they fade to
zero over `stop_ramp_s`, then idle), estop and fault (zero current, latched until
`reset`). E-STOP is accepted in every state; `start` is refused from estop and fault,
and on a backend that is not calibrated. `calibrate` (idle only) collects a run of
readings over the next ticks, at the end of each, and then computes and applies the
offsets (server/calibration.py); its start, each offset and its end or failure are
events. Every change is an event with its tick seq.

`RigLoop.tick` is the whole tick in dataflow order: the backend's `sync`, read every
device once -> check that frame and the tick's timing -> the stack computes both
currents (it writes nothing) -> the gate limits them -> write once. A check that finds a
fault latches it before the write, so that tick writes zero and nothing else; a driver
that raises counts as a fault too. State changes between ticks (E-STOP, the deadman)
write nothing themselves: the next tick writes zero. `RigLoop` knows nothing of
processes or the bus: the loop process (server/loop_process.py) feeds it messages and
ticks, and tests can drive it directly. It reaches the hardware only through a
`RigBackend` (drivers/interfaces/), chosen by `drivers.backends.open_backend`.
Dataflow position: the body of the real-time loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import msgspec

from contract.design import ControllerDesign
from contract.experiments import ExperimentName
from contract.messages import Event, TelemetrySample
from contract.states import FaultCode, RigState
from drivers.backends import (
    SimSettings,
    load_device_params,
    open_backend,
)
from drivers.interfaces import BusCounts, DriverNotAnsweringError, RigBackend, WearerGait
from server.calibration import Calibrator
from server.clock import Tick
from server.control.design_cache import DesignCache
from server.control.design_summary import controller_design
from server.experiments.catalogue import EXPERIMENTS, amplitude_refusal, experiment_names
from server.experiments.context import ExperimentContext
from server.experiments.runner import ExperimentRunner
from server.loop_body import CommandResult, ReadyReport, loop_event
from server.normative import ankle_reference, normative_curves
from server.params import ControlParams, params_as_dict
from server.reference import ReferenceTable
from server.rig_spec import RigSpec
from server.safety import SafetyGate
from server.stack import ControlStack

COMMANDS = ("start", "stop", "estop", "reset", "marker", "calibrate", "experiment", "confirm")


def not_calibrated(what: str) -> str:
    """Why `what` (start, an experiment) is refused on a rig that is not calibrated."""
    return (
        f"{what} refused: the rig is not calibrated; send calibrate with the cable slack, "
        "the shank still and the foot in the reference pose"
    )


NOT_CALIBRATED = not_calibrated("start")


@dataclass(frozen=True, slots=True)
class ParamChange:
    """A validated parameter set from the bus side, with what it needs precomputed."""

    params: ControlParams
    who: str
    reference: ReferenceTable | None = None
    """New normative curves when the gait speed changed."""
    gait: WearerGait | None = None
    """The new gait a simulated wearer walks by when the speed changed."""


def prepare_change(current: ControlParams, new: ControlParams, who: str) -> ParamChange:
    """Build the speed-dependent tables off the loop (they take milliseconds)."""
    if new.gait_speed_m_s == current.gait_speed_m_s:
        return ParamChange(new, who)
    speed = new.gait_speed_m_s
    return ParamChange(new, who, ReferenceTable(ankle_reference(speed)), normative_curves(speed))


class RigLoop:
    """One rig's backend, control stack and safety, and the state machine."""

    def __init__(
        self,
        spec: RigSpec,
        emit: Callable[[Event], None],
        backend: RigBackend | None = None,
    ) -> None:
        """Brings the backend up (open, configure, calibrate, then enable as the last
        step, once the controllers are built) unless it is given already running;
        `backend` None: the one `spec.drivers` names."""
        self.spec = spec
        self._emit = emit
        p = spec.params
        curves = normative_curves(p.gait_speed_m_s)
        self._toe_off_phase = curves.toe_off_phase
        device_params = load_device_params(spec.device_params_file)  # before any backend
        if backend is None:
            settings = SimSettings(
                seed=spec.seed,
                mismatch=spec.mismatch,
                user_mass_kg=p.user_mass_kg,
                gait_speed_m_s=p.gait_speed_m_s,
                period_s=spec.period_s,
            )
            backend = open_backend(spec.drivers, settings, curves, spec.can, spec.calibration_file)
            # the drives are enabled last: from then on they want the loop's heartbeat
            # (a CAN drive's consumer times out in 50 ms), and the controllers' designs
            # can take seconds on a cold cache
            bring_up(backend, enable=False)
            enable_when_built = True
        else:
            enable_when_built = False
        self.backend = backend
        self.designs = DesignCache(spec.design_cache)
        ankle, bowden = device_params.apply(backend.ankle, backend.bowden)
        self.ankle, self.bowden = ankle, bowden
        """The device parameters the controllers, the gate and the experiments work with."""
        self.stack = ControlStack(
            backend.devices,
            ankle,
            bowden,
            p,
            ReferenceTable(ankle_reference(p.gait_speed_m_s)),
            curves.stride_time_s,
            spec.controller,
            designs=self.designs,
        )
        self.gate = SafetyGate(
            spec.limits,
            ankle,
            ankle.current_limit_A,
            bowden.current_limit_A,
            spec.period_s,
        )
        self.stack.start()
        self.state = RigState.IDLE
        self.experiment_runner: ExperimentRunner | None = None
        """The experiment of the `experiment` state; None in every other."""
        self.faults: list[str] = []
        self.target = params_as_dict(p)
        self.applied = dict(self.target)
        self.applied_changed = True
        """The loop process copies `applied` to shared memory when this is set."""
        self._slew = {
            name: math.inf if param.slew_per_s is None else param.slew_per_s * spec.period_s
            for name, param in spec.param_table.by_name.items()
        }
        self.seq = 0
        self.t_s = 0.0
        self._last_sample: TelemetrySample | None = None
        self._stop_step = spec.period_s / spec.stop_ramp_s
        self.driver_health = "ok"
        self.oldest_sample_age_s = 0.0
        """Age of this tick's oldest reading, for the status and the start."""
        self.oldest_sample_device = ""
        """The device it came from."""
        self.calibrator = Calibrator(
            backend,
            spec.calibration,
            spec.period_s,
            lambda detail, who: self._event("calibration", detail, who=who),
        )
        if enable_when_built:
            backend.enable()

    # what the loop process asks of every rig type's body (server/loop_body.py) ------------

    def ready(self) -> ReadyReport:
        """The backend's kind, its calibration and drills, the design, and the devices and
        segments the description is built from."""
        simulation = self.backend.simulation
        return ReadyReport(
            drivers=self.backend.kind,
            calibration=self.calibrator.status(),
            faults=None if simulation is None else tuple(simulation.faults),
            design=self.design(),
            devices={
                "ankle": self.backend.ankle,
                "bowden": self.backend.bowden,
                "segments": self.backend.segments,
            },
        )

    def counts(self) -> BusCounts:
        return self.backend.counts

    def status_changed(self) -> tuple[object, ...] | None:
        if not self.calibrator.changed:
            return None
        self.calibrator.changed = False
        return ("calibration", *self.calibrator.status())

    # commands ---------------------------------------------------------------------------

    def command(self, name: str, who: str, text: str = "") -> CommandResult:
        """One operator command; refused commands say why and change nothing."""
        if name == "estop":
            self._enter(RigState.ESTOP, f"E-STOP ({who})")
            return CommandResult(True)
        if name == "marker":
            self._event("marker", text or "marker", who=who)
            return CommandResult(True)
        handler = {
            "start": self._start,
            "stop": self._stop,
            "reset": self._reset,
            "calibrate": self._calibrate,
            "confirm": self._confirm,
        }.get(name)
        if handler is None:
            return CommandResult(False, f"unknown command {name!r} (known: {', '.join(COMMANDS)})")
        return handler(who)

    def _start(self, who: str) -> CommandResult:
        state = self.state
        if state is not RigState.IDLE:
            why = ": reset first" if state in (RigState.ESTOP, RigState.FAULT) else ""
            return CommandResult(False, f"start refused in state {state}{why}")
        refusal = self._not_ready("start")
        if refusal:
            return CommandResult(False, refusal)
        self.stack.start()
        self.gate.output_scale = 0.0  # fades in over stop_ramp_s: no torque step at start
        self.gate.enabled = True
        self._enter(RigState.RUNNING, f"start by {who}")
        return CommandResult(True)

    def _not_ready(self, what: str) -> str:
        """Why the rig may not drive its actuators now (from idle); empty if it may."""
        if self.calibrator.running:
            return f"{what} refused: a calibration is running"
        stale_after_s = self.spec.limits.stale_after_s
        if not self.oldest_sample_age_s <= stale_after_s:
            return (
                f"{what} refused: {self.oldest_sample_device}'s newest sample is "
                f"{self.oldest_sample_age_s * 1e3:.1f} ms old (limit {stale_after_s * 1e3:.1f} ms)"
            )
        calibration = self.backend.calibration
        if calibration is not None and not calibration.calibrated:
            return not_calibrated(what)
        return ""

    def experiment(self, name: str, amplitude: float | None, who: str) -> CommandResult:
        """Idle only: run an identification experiment (server/experiments/); it is
        announced by events and ends by itself, by stop or by E-STOP."""
        try:
            info = EXPERIMENTS[ExperimentName(name)]
        except ValueError:
            return CommandResult(
                False, f"unknown experiment {name[:64]!r} (known: {experiment_names()})"
            )
        state = self.state
        if state is not RigState.IDLE:
            why = "reset first" if state in (RigState.ESTOP, RigState.FAULT) else "stop first"
            return CommandResult(False, f"{name} refused in state {state}: {why}")
        value = info.amplitude_default if amplitude is None else float(amplitude)
        refusal = amplitude_refusal(info, value) or self._not_ready(name)
        if refusal:
            return CommandResult(False, refusal)
        stack = self.stack

        def emit(detail: str, numbers: dict[str, float] | None) -> None:
            self._event("experiment", detail, new=numbers, who=who)

        context = ExperimentContext(
            info.name,
            stack.sensors.frame,
            self.spec.period_s,
            self.ankle,
            self.bowden,
            stack.ankle_controller,
            emit,
        )
        self.gate.output_scale = 1.0  # a step is a step: no fade-in
        self.gate.enabled = True
        self._enter(RigState.EXPERIMENT, f"{name} by {who}")
        self.experiment_runner = ExperimentRunner(
            info, value, context, self.backend.simulation, emit
        )
        return CommandResult(True)

    def _confirm(self, who: str) -> CommandResult:
        runner = self.experiment_runner
        if self.state is not RigState.EXPERIMENT or runner is None:
            return CommandResult(False, f"confirm refused in state {self.state}: no experiment")
        refusal = runner.confirm(who)
        return CommandResult(not refusal, refusal)

    def _stop(self, who: str) -> CommandResult:
        if self.state is RigState.EXPERIMENT:
            self._enter(RigState.IDLE, f"stop by {who}", ended=f"stopped by {who}")
            return CommandResult(True)
        if self.state is RigState.RUNNING:
            self._enter(RigState.STOPPING, f"stop by {who}")
        elif self.state is not RigState.STOPPING:
            return CommandResult(False, f"stop refused in state {self.state}: not running")
        return CommandResult(True)

    def _reset(self, who: str) -> CommandResult:
        if self.state in (RigState.ESTOP, RigState.FAULT):
            self.faults = []
            simulation = self.backend.simulation
            if simulation is not None:
                simulation.inject("none")
            self.backend.clear_faults()
            self.driver_health = "ok"
            self._enter(RigState.IDLE, f"reset by {who}")
        elif self.state is not RigState.IDLE:
            return CommandResult(False, f"reset refused in state {self.state}: stop first")
        return CommandResult(True)

    def _calibrate(self, who: str) -> CommandResult:
        """Start collecting a calibration's readings; its result comes as events."""
        state = self.state
        if state is not RigState.IDLE:
            why = "reset first" if state in (RigState.ESTOP, RigState.FAULT) else "stop first"
            return CommandResult(False, f"calibrate refused in state {state}: {why}")
        refusal = self.calibrator.start(who)
        return CommandResult(not refusal, refusal)

    def change_params(self, change: ParamChange) -> None:
        """Take a validated set: mass and speed now, kappa and k_A slewed from here."""
        old = dict(self.target)
        new = params_as_dict(change.params)
        self.target = new
        for name, param in self.spec.param_table.by_name.items():
            if param.slew_per_s is None:
                self.applied[name] = new[name]
        if change.reference is not None:
            self.stack.set_reference(change.reference)
        simulation = self.backend.simulation
        if simulation is not None:  # a simulated wearer walks as the operator says
            if change.gait is not None:
                simulation.change_gait(change.gait)
            if new["user_mass_kg"] != old["user_mass_kg"]:
                simulation.set_user_mass(new["user_mass_kg"])
        self._apply_params()
        changed = {k: v for k, v in new.items() if v != old[k]}
        self._event(
            "param",
            ", ".join(f"{k} {old[k]:g} -> {v:g}" for k, v in changed.items()) or "no change",
            old={k: old[k] for k in changed},
            new=changed,
            who=change.who,
        )

    def design(self) -> ControllerDesign:
        """The controllers as designed, and what the stride metrics need to read a run."""
        stack = self.stack
        cache = msgspec.convert(self.designs.report(), dict[str, str | list[str]])
        return controller_design(
            stack.ankle_controller,
            stack.bowden_controller,
            self.spec.period_s,
            self._toe_off_phase,
            cache,
        )

    def inject(self, fault: str, who: str = "") -> None:
        """A fault drill of a simulated backend; ValueError on hardware or for a fault
        the backend does not know (its message names the choices)."""
        simulation = self.backend.simulation
        if simulation is None:
            raise ValueError(f"the {self.backend.kind} rig has no fault drills")
        simulation.inject(fault)
        self._event("command", f"injected fault {fault}", who=who)

    def deadman(self) -> None:
        if self.state in (RigState.RUNNING, RigState.STOPPING):
            self.fault(FaultCode.DEADMAN, "every operator console's heartbeat is gone")

    def fault(self, code: FaultCode, detail: str) -> None:
        """Latch a fault: the gate passes no current from now on (within a tick, from
        this tick's write on); each distinct fault is one event."""
        self.gate.enabled = False
        entry = f"{code}: {detail}"
        if entry in self.faults:
            return
        self.faults.append(entry)
        self._event("fault", entry)
        if self.state is not RigState.ESTOP:
            self._enter(RigState.FAULT, entry)

    # the tick ---------------------------------------------------------------------------

    def tick(self, tick: Tick, lateness_s: float) -> TelemetrySample:
        """One tick: sync, read, check, compute, limit, write. Returns its sample."""
        since_last_s = tick.t_s - self.t_s if tick.seq else None
        self.seq = tick.seq
        self.t_s = tick.t_s
        if self.applied != self.target:
            self._slew_params()
        backend, sensors, gate, stack = self.backend, self.stack.sensors, self.gate, self.stack
        try:
            # read every device once, each reading with the time its device sampled it
            backend.sync(tick.t_s)
            frame = sensors.read(since_last_s)
            # check that frame, the bus and this tick's timing: a fault latches before any
            # write
            age_s, device, missed_ticks = sensors.oldest_sample(backend.now_ns())
            self.oldest_sample_age_s = age_s
            self.oldest_sample_device = device
            moving = self.state in _MOVING
            # overruns and stale readings matter while currents flow; idle, a late tick or
            # a late frame harms nothing, and start is refused while a device is stale
            code = gate.check(
                frame,
                lateness_s if moving else 0.0,
                age_s if moving else 0.0,
                device,
                missed_ticks if moving else 0,
            )
            detail = gate.fault_detail
            reported = backend.check()
            if reported is not None and code is None:
                code, detail = FaultCode(reported.code), reported.detail
            if code is not None and self.state not in (RigState.FAULT, RigState.ESTOP):
                self.fault(code, detail)
            # compute both currents (the stack, or an experiment); neither writes
            runner = self.experiment_runner
            if runner is None:
                prosthesis_A, bowden_A = stack.compute(tick.t_s, frame)
            else:
                (prosthesis_A, bowden_A), ended = runner.compute(frame)
                stack.report_experiment(
                    runner.ctx.prosthesis_torque_des_Nm, runner.ctx.bowden_force_des_N
                )
                if ended is not None:  # before the write: this tick writes zero
                    self._enter(RigState.IDLE, f"{runner.info.name} {ended}")
            # limit: enable, start and stop ramps, end-stop ramps, saturation
            self._advance_ramp()
            prosthesis_A, bowden_A = gate.apply(prosthesis_A, bowden_A, frame)
            # write, once
            devices = backend.devices
            devices.ankle_drive.command_current(prosthesis_A)
            devices.bowden_drive.command_current(bowden_A)
        except DriverNotAnsweringError as error:
            self.driver_health = f"not answering: {error}"
            self.fault(FaultCode.DRIVER_NOT_ANSWERING, str(error))
            return self._write_zero(tick)
        except Exception as error:  # any bug in a tick must end at zero current, latched
            self.fault(FaultCode.INTERNAL, f"{type(error).__name__}: {error}")
            return self._write_zero(tick)
        if self.calibrator.running:  # after the write: nothing here delays a drive
            why_not = "" if self.state is RigState.IDLE else f"the rig left idle: {self.state}"
            if why_not and self.faults:
                why_not += f" ({self.faults[-1]})"
            self.calibrator.tick(frame, age_s, why_not)
        sample = stack.sample(tick, frame, prosthesis_A, bowden_A)
        self._last_sample = sample
        return sample

    def close(self) -> None:
        """Disable and close the backend, which leaves every drive at zero current."""
        self.gate.enabled = False
        self.backend.close()

    # internals --------------------------------------------------------------------------

    def _advance_ramp(self) -> None:
        """The start ramp up to full current, the stop ramp down to idle."""
        gate = self.gate
        if self.state is RigState.STOPPING:
            gate.output_scale = max(gate.output_scale - self._stop_step, 0.0)
            if gate.output_scale == 0.0:
                gate.enabled = False
                self._enter(RigState.IDLE, "stop ramp finished")
        elif self.state is RigState.RUNNING and gate.output_scale < 1.0:
            gate.output_scale = min(gate.output_scale + self._stop_step, 1.0)

    def _slew_params(self) -> None:
        for name, target in self.target.items():
            now = self.applied[name]
            step = self._slew[name]
            self.applied[name] = min(max(target, now - step), now + step)
        self._apply_params()

    def _apply_params(self) -> None:
        self.stack.set_params(ControlParams(**self.applied))
        self.applied_changed = True

    def _enter(self, state: RigState, why: str, ended: str = "") -> None:
        """`ended`: how a running experiment ended, when this leaves it (else `why`)."""
        if state in (RigState.ESTOP, RigState.FAULT, RigState.IDLE):
            self.gate.enabled = False  # the next write is zero
        runner = self.experiment_runner
        if runner is not None and state is not RigState.EXPERIMENT:
            self.experiment_runner = None
            runner.end(ended or f"aborted: {why}")
        previous = self.state
        self.state = state
        if previous is not state:
            self._event("state", f"{previous} -> {state}: {why}")

    def _write_zero(self, tick: Tick) -> TelemetrySample:
        """After a fault inside the tick: zero to every drive that takes it, and the
        sample that says so."""
        devices = self.backend.devices
        for drive in (devices.ankle_drive, devices.bowden_drive):
            try:
                drive.command_current(0.0)
            except Exception as error:  # a drive that cannot take zero: nothing more to do
                self.driver_health = f"zero current not taken: {type(error).__name__}: {error}"
        return msgspec.structs.replace(
            self._fallback_sample(tick), prosthesis_current_A=0.0, bowden_current_A=0.0
        )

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
        self._emit(loop_event(self, kind, detail, old, new, who))


_MOVING = (RigState.RUNNING, RigState.STOPPING, RigState.EXPERIMENT)
"""The states in which currents flow: overruns and stale readings matter."""


def bring_up(backend: RigBackend, *, enable: bool = True) -> None:
    """Open, configure, calibrate and (unless told not to) enable: outside the tick,
    each step may take its time and fails with an error naming the device and the step."""
    backend.open()
    backend.configure()
    backend.calibrate()
    if enable:
        backend.enable()


def _empty_sample(tick: Tick, kappa: float) -> TelemetrySample:
    zero = dict.fromkeys(TelemetrySample.__struct_fields__, 0.0)
    zero |= {"seq": tick.seq, "t_s": tick.t_s, "touchdown": False, "kappa": kappa}
    zero["tick_monotonic_ns"] = tick.monotonic_ns
    return msgspec.convert(zero, TelemetrySample)
