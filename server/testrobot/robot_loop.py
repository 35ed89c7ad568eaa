"""The hip test robot's loop body: its state machine and its tick, at 1 kHz.

States (contract/states.py): idle (zero volts, the amplifiers' servo off, so the
vertical stage's brake and the worm gear hold the robot), homing (`home`, from idle
only: server/testrobot/homing.py finds the encoders' zero on the limit switches, then
idle), running (`start`, refused until the robot is homed: a lead-in move from where the
robot stands to the start pose, then the gait; the voltages fade in over `stop_ramp_s`),
stopping (the references leave the gait for the hanging rest pose, the foot lifted
clear of the belt, in `stop_move_s`; then idle), estop and fault (zero volts, servo off,
latched until `reset`; reset keeps the homing). E-STOP is accepted in every state; every
change is an event with its tick seq.

`RobotLoop.tick` is the whole tick in dataflow order: read the backend once -> check
that reading (robot_checks.py) -> the references (the trajectory, the operator's bias,
the landing's bias of server/testrobot/simulate.py's `LandingOperator`), homing's or
the stop's moves -> the sliding-mode law of eq. (23) (sliding_mode.py) -> saturate ->
one write. A check that faults writes zero in that same tick, and so does a tick that
raises. After the write the backend's time advances to the next deadline (a simulator's
plant runs; hardware's time passes by itself), so the loop process's wall clock drives
simulated time 1:1.
With the biarticular prosthesis (`[testrobot] prosthesis = "biarticular"`) the leg ends
in its foot (the references: prosthesis_body.py's `FootedReferences`) and the tick also
runs the prosthesis's part (server/testrobot/prosthesis_body.py): its devices are read
with the robot's, the safety gate checks their frame with the robot's checks, the
control stack computes both currents beside eq. (23), and the two voltages and the two
currents are written once, after every check; a fault of either latches the whole rig.
Dataflow position: the body of the real-time loop, for `[rig] type = "testrobot"`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from contract.messages import Event
from contract.states import FaultCode, RigState
from contract.testrobot import RobotGeometry, RobotSample
from drivers.backends import RobotSimSettings, open_robot_backend
from drivers.interfaces import BusCounts, RobotReadings, TestRobotBackend
from server.clock import Tick
from server.loop_body import CommandResult, ReadyReport, loop_event
from server.params import check_params, params_as_dict
from server.testrobot.homing import UNHOMED, Homing, HomingStatus, RobotZero
from server.testrobot.prosthesis_body import ProsthesisBody, landed
from server.testrobot.references import RobotReferences
from server.testrobot.robot_checks import DRIVING, WALKING, check_reading
from server.testrobot.robot_params import RobotParamChange, RobotParams, robot_param_table
from server.testrobot.settings import TestRobotSettings
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)
from server.testrobot.walk import Walk

COMMANDS = ("start", "stop", "estop", "reset", "marker", "home")
NOT_HOMED = (
    "start refused: the robot is not homed (its encoders count from where it was powered "
    "up); send home first"
)


class RobotLoop:
    """The test robot's backend, homing, references, controller and safety checks."""

    def __init__(
        self,
        spec: Any,
        emit: Callable[[Event], None],
        backend: TestRobotBackend | None = None,
    ) -> None:
        """`spec` is a server.rig_loop.RigSpec whose `params` are RobotParams and whose
        `rig_settings` are TestRobotSettings (None: the defaults); `backend` None: the one
        `spec.drivers` names, opened here."""
        settings = TestRobotSettings() if spec.rig_settings is None else spec.rig_settings
        if not isinstance(settings, TestRobotSettings):
            raise TypeError(f"the test robot's settings are TestRobotSettings, not {settings!r}")
        params = spec.params
        if not isinstance(params, RobotParams):
            raise TypeError(f"the test robot's parameters are RobotParams, not {params!r}")
        self.spec = spec
        self.settings = settings
        self._emit = emit
        self.period_s: float = spec.period_s
        self.table = table = robot_param_table(settings)
        """The robot's parameters, with the prosthesis's where it carries one."""
        self.backend = backend = self._open(spec, settings, params, backend)
        self.robot = backend.params
        self.layout = backend.layout
        self.controller = SlidingModeController(SlidingModeGains())
        self.references = RobotReferences(params.gait_speed_m_s, self.robot)
        self.target = params_as_dict(params, table)
        self._carry(spec, settings)
        self.state = RigState.IDLE
        self.seq = 0
        self.t_s = 0.0
        self.faults: list[str] = []
        self.applied = dict(self.target)
        self.applied_changed = True
        self._slew = {
            spec_.name: math.inf if spec_.slew_per_s is None else spec_.slew_per_s * self.period_s
            for spec_ in table.specs
        }
        self.oldest_sample_age_s = 0.0
        self.zero: RobotZero = UNHOMED
        self.homed = False
        self._homed_reported = False
        self.homing: Homing | None = None
        self.walk: Walk | None = None
        """The run of the running and stopping states; None in every other."""
        self._counts = BusCounts()
        self._fade_step = self.period_s / spec.stop_ramp_s
        p = self.robot
        self._hold_V = (
            -p.gravity_m_per_s2
            * (p.vertical_mass_kg + p.thigh_mass_kg + p.shank_mass_kg)
            / p.vertical_gain_N_per_V
        )
        """u1 that holds the carriage still against gravity, eq. (11): -0.655 V."""
        self._scale = 0.0
        self._ref = (0.0, 0.0)
        """q1_d, q2_d the last tick drove to: this tick's tracking error is from them."""
        self._joints = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        """q1, q1', q2, q2', q3, tared force of this tick's reading."""
        self._amplifiers_on = False
        self._backend_time_s = 0.0
        self._belt_m_s = self.applied["treadmill_speed_m_s"]  # as last written
        backend.set_treadmill_speed(self._belt_m_s)
        backend.set_amplifiers_enabled(False)
        backend.command_voltages(0.0, 0.0)

    def _open(
        self, spec: Any, settings: TestRobotSettings, params: RobotParams,
        backend: TestRobotBackend | None,
    ) -> TestRobotBackend:  # fmt: skip
        """The backend, opened here unless given; with the prosthesis, the parameters
        must be its table's (the landing target on the belt), named if not."""
        carrying = settings.prosthesis == "biarticular"
        if carrying:
            check_params(params, self.table)
        if backend is None:
            sim = RobotSimSettings(settings.seed, carrying, spec.period_s)
            backend = open_robot_backend(spec.drivers, sim)
            backend.open()
        return backend

    def _carry(self, spec: Any, settings: TestRobotSettings) -> None:
        """The prosthesis's part of the tick, its leg and its references, if it has one."""
        self._leg = self.robot
        """The robot as the walk's rest pose sees it: its leg down to the sole."""
        self.prosthesis: ProsthesisBody | None = None
        """The prosthesis's stack and gate; None: the robot swings its passive knee."""
        if settings.prosthesis == "biarticular":
            pros = self.prosthesis = ProsthesisBody(
                self.backend, self.target, spec.limits, spec.period_s, spec.stop_ramp_s,
                spec.design_cache,
            )  # fmt: skip
            self._leg, self.references = pros.leg, pros.references

    # what the server asks -------------------------------------------------------------------

    def ready(self) -> ReadyReport:
        p, layout, pros = self._leg, self.layout, self.prosthesis
        geometry = RobotGeometry(
            thigh_length_m=p.thigh_length_m,
            shank_length_m=p.shank_com_m + p.load_cell_x_m,
            hip_offset_m=p.link2_offset_m,
            standoff_m=p.standoff_m,
            carriage_travel_m=(layout.upper_switch_m, layout.lower_switch_m),
            ankle_height_m=0.0 if pros is None else pros.backend.foot.ankle_height_m,
        )
        devices = {"geometry": geometry} | ({} if pros is None else pros.devices())
        kind = self.backend.kind
        return ReadyReport(
            drivers="simulated" if kind == "sim" else kind,
            faults=self.backend.faults or None,
            design=None,
            devices=devices,
            drivers_status={"homed": "yes" if self.homed else "no"},
        )

    def status_changed(self) -> tuple[str, ...] | None:
        if self.homed == self._homed_reported:
            return None
        self._homed_reported = self.homed
        return ("drivers", "homed", "yes" if self.homed else "no")

    def counts(self) -> BusCounts:
        """No bus: always zero."""
        return self._counts

    # commands ---------------------------------------------------------------------------------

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
            "home": self._home,
        }.get(name)
        if handler is None:
            if name in ("calibrate", "confirm"):
                return CommandResult(
                    False, f"{name} refused: the test robot has nothing to calibrate; home "
                    "finds its zero"
                )  # fmt: skip
            return CommandResult(False, f"unknown command {name!r} (known: {', '.join(COMMANDS)})")
        return handler(who)

    def experiment(self, name: str, amplitude: float | None, who: str) -> CommandResult:
        del amplitude, who
        return CommandResult(
            False, f"{name[:64]!r} refused: the test robot has no identification experiments"
        )

    def _refused(self, what: str) -> CommandResult:
        state = self.state
        why = "reset first" if state in (RigState.ESTOP, RigState.FAULT) else "stop first"
        return CommandResult(False, f"{what} refused in state {state}: {why}")

    def _home(self, who: str) -> CommandResult:
        if self.state is not RigState.IDLE:
            return self._refused("home")
        q = self.references.at(0.0)
        start_pose = (q[0] + self.applied["vertical_bias_m"], q[3])
        self.controller.reset()
        self.homing = Homing(self.layout, self.controller, start_pose)
        self.homed = False
        self._enter(RigState.HOMING, f"home by {who}")
        return CommandResult(True)

    def _start(self, who: str) -> CommandResult:
        if self.state is not RigState.IDLE:
            return self._refused("start")
        if not self.homed:
            return CommandResult(False, NOT_HOMED)
        q1, _, q2, _, _, _ = self._joints
        applied = self.applied
        self.walk = Walk(
            self._leg, self.references, q1, q2, applied["vertical_bias_m"],
            applied["force_peak_N"], self.settings.stop_move_s,
        )  # fmt: skip
        self._scale = 0.0  # the voltages fade in over stop_ramp_s: no step at start
        self._ref = (q1, q2)
        self.controller.reset()
        self._enter(RigState.RUNNING, f"start by {who}")
        return CommandResult(True)

    def _stop(self, who: str) -> CommandResult:
        state = self.state
        if state is RigState.HOMING:
            self._enter(RigState.IDLE, f"homing stopped by {who}, not homed")
            return CommandResult(True)
        if state is RigState.RUNNING:
            assert self.walk is not None
            self.walk.stop()
            self._enter(RigState.STOPPING, f"stop by {who}")
        elif state is not RigState.STOPPING:
            return CommandResult(False, f"stop refused in state {state}: not running")
        return CommandResult(True)

    def _reset(self, who: str) -> CommandResult:
        if self.state in (RigState.ESTOP, RigState.FAULT):
            self.faults = []
            if self.backend.faults:
                self.backend.inject("none")
            self._enter(RigState.IDLE, f"reset by {who}")
        elif self.state is not RigState.IDLE:
            return CommandResult(False, f"reset refused in state {self.state}: stop first")
        return CommandResult(True)

    def change_params(self, change: RobotParamChange) -> None:
        """Take a validated set: speed, landing target and treadmill now (the belt's
        speed is written by the next tick), the bias (and the prosthesis's kappa and k_A)
        slewed."""
        old = dict(self.target)
        new = params_as_dict(change.params, self.table)
        self.target = new
        for spec in self.table.specs:
            if spec.slew_per_s is None:
                self.applied[spec.name] = new[spec.name]
        pros = self.prosthesis
        references = change.references if pros is None else change.footed
        if pros is not None:
            if change.ankle_reference is not None:
                pros.set_reference(change.ankle_reference)
            pros.set_params(self.applied)
        if references is not None:
            self.references = references
            if self.walk is not None:  # the phase carries on: no step in time
                self.walk.references = references
        if self.walk is not None:
            self.walk.set_force_peak(new["force_peak_N"])
        self.applied_changed = True
        changed = {k: v for k, v in new.items() if v != old[k]}
        self._event(
            "param",
            ", ".join(f"{k} {old[k]:g} -> {v:g}" for k, v in changed.items()) or "no change",
            old={k: old[k] for k in changed},
            new=changed,
            who=change.who,
        )

    def inject(self, fault: str, who: str = "") -> None:
        """A fault drill of a simulated backend; ValueError naming the known ones."""
        if not self.backend.faults:
            raise ValueError(f"the {self.backend.kind} test robot has no fault drills")
        self.backend.inject(fault)
        self._event("command", f"injected fault {fault}", who=who)

    def deadman(self) -> None:
        if self.state in DRIVING:
            self.fault(FaultCode.DEADMAN, "every operator console's heartbeat is gone")

    def fault(self, code: FaultCode, detail: str) -> None:
        """Latch a fault: zero volts from this tick's write on; each distinct fault is
        one event."""
        entry = f"{code}: {detail}"
        if entry not in self.faults:
            self.faults.append(entry)
            self._event("fault", entry)
        if self.state not in (RigState.ESTOP, RigState.FAULT):
            self._enter(RigState.FAULT, entry)

    # the tick ---------------------------------------------------------------------------------

    def tick(self, tick: Tick, lateness_s: float) -> RobotSample:
        """One tick: read, check, compute, saturate, write once; then time advances."""
        dt_s = tick.t_s - self.t_s if tick.seq and tick.t_s > self.t_s else self.period_s
        self.seq, self.t_s = tick.seq, tick.t_s
        if self.applied != self.target:
            self._slew_params()
        backend, pros = self.backend, self.prosthesis
        u1_V = u2_V = i_ankle_A = i_bowden_A = 0.0
        r: RobotReadings | None = None
        try:
            # read once
            r = backend.read()
            age_s = (backend.now_ns() - r.time_ns) * 1e-9
            self.oldest_sample_age_s = age_s
            self._sense(r)
            found_p = None if pros is None else pros.read(dt_s)  # the prosthesis's devices
            # check it: a fault latches before the write, which is then zero
            q1, _, q2, _, _, force_N = self._joints
            found = check_reading(
                self.settings, self.state, r, age_s, force_N,
                self._ref[0] - q1, self._ref[1] - q2,
            )  # fmt: skip
            if found is None and pros is not None:  # the bypass rig's gate on its frame
                found = found_p or pros.check(lateness_s, backend.now_ns(), self.state in DRIVING)
            if found is not None and self.state not in (RigState.ESTOP, RigState.FAULT):
                self.fault(*found)
            # compute: homing, the gait or the stop, each through eq. (23)
            u1_V, u2_V = self._compute(r, dt_s)
            # saturate at the amplifiers' ranges (sec. 6); zero unless driving
            p = self.robot
            lim1, lim2 = p.vertical_voltage_limit_V, p.rotary_voltage_limit_V
            drive = self.state in DRIVING
            u1_V = min(max(u1_V, -lim1), lim1) if drive else 0.0
            u2_V = min(max(u2_V, -lim2), lim2) if drive else 0.0
            if pros is not None:  # the stack's currents once landed, through the gate
                state = self.state
                i_ankle_A, i_bowden_A = pros.compute(
                    tick.t_s, state in WALKING, state is RigState.STOPPING, landed(self.walk)
                )
            # write, once
            if drive != self._amplifiers_on:
                backend.set_amplifiers_enabled(drive)
                self._amplifiers_on = drive
            backend.command_voltages(u1_V, u2_V)
            if pros is not None:
                pros.write(i_ankle_A, i_bowden_A)
            belt_m_s = self.applied["treadmill_speed_m_s"]
            if belt_m_s != self._belt_m_s:  # a new speed set between ticks goes out here
                backend.set_treadmill_speed(belt_m_s)
                self._belt_m_s = belt_m_s
            # then time passes up to the next deadline
            next_s = tick.t_s + self.period_s
            backend.advance(next_s - self._backend_time_s)
            self._backend_time_s = next_s
        except Exception as error:  # any bug in a tick ends at zero volts, latched
            self.fault(FaultCode.INTERNAL, f"{type(error).__name__}: {error}")
            u1_V = u2_V = i_ankle_A = i_bowden_A = 0.0
            self._write_zero()
        return self._sample(tick, r, u1_V, u2_V, i_ankle_A, i_bowden_A)

    def close(self) -> None:
        """Zero volts, servo off, and the backend closed."""
        self._write_zero()
        self.backend.close()

    # internals --------------------------------------------------------------------------------

    def _sense(self, r: RobotReadings) -> None:
        """The joints from the counts: counts x step + the homing's offset."""
        self._joints = self.zero.joints(r, self.layout)

    def _compute(self, r: RobotReadings, dt_s: float) -> tuple[float, float]:
        state = self.state
        if state is RigState.HOMING:
            return self._homing_step(r, dt_s)
        walk = self.walk
        if state not in WALKING or walk is None:
            q1, _, q2, _, _, _ = self._joints
            self._ref = (q1, q2)  # at rest the references are where the robot is
            return 0.0, 0.0
        q1, w1, q2, w2, _, force_N = self._joints
        refs = walk.step(dt_s, self.applied["vertical_bias_m"], force_N)
        if walk.at_rest:
            self._enter(RigState.IDLE, "at rest")  # this tick writes zero
        out = self.controller.step(
            SlidingModeInputs(refs[0], refs[1], refs[2], refs[3], refs[4], refs[5],
                              q1, w1, q2, w2),
            dt_s,
        )  # fmt: skip
        self._ref = (refs[0], refs[3])
        # fade in: the rotary stage from zero, the vertical one from the voltage that
        # holds the carriage against gravity (eq. 11), or it would sag while the brake
        # is off and the voltage still small
        scale = self._scale = min(self._scale + self._fade_step, 1.0)
        hold_V = self._hold_V
        return hold_V + scale * (out.vertical_V - hold_V), scale * out.rotary_V

    def _homing_step(self, r: RobotReadings, dt_s: float) -> tuple[float, float]:
        homing = self.homing
        assert homing is not None
        u1_V, u2_V, status = homing.step(r, dt_s)
        if status is HomingStatus.RUNNING:
            return u1_V, u2_V
        if status is HomingStatus.FAILED:
            self.fault(FaultCode.HOMING_FAILED, homing.failure)
            return 0.0, 0.0
        assert homing.result is not None
        self.zero = z = homing.result
        self.homed = True
        self._sense(r)
        self._enter(
            RigState.IDLE,
            f"homed: q1 {z.vertical_offset_m * 1e3:+.3f} mm, q2 {z.rotary_offset_rad:+.5f} rad, "
            f"q3 {z.knee_offset_rad:+.4f} rad from the counts, load cell tare "
            f"{z.load_cell_tare_N:.1f} N",
        )
        return 0.0, 0.0

    def _slew_params(self) -> None:
        for name, target in self.target.items():
            now = self.applied[name]
            step = self._slew[name]
            self.applied[name] = min(max(target, now - step), now + step)
        if self.prosthesis is not None:
            self.prosthesis.set_params(self.applied)
        self.applied_changed = True

    def _write_zero(self) -> None:
        """Zero volts and the servo off (and zero current), whatever else failed."""
        if self.prosthesis is not None:
            problem = self.prosthesis.write_zero()
            if problem:
                self.faults.append(f"{FaultCode.INTERNAL}: {problem}")
        try:
            self.backend.command_voltages(0.0, 0.0)
            self.backend.set_amplifiers_enabled(False)
            self._amplifiers_on = False
        except Exception as error:  # nothing more to do than say so
            self.faults.append(f"{FaultCode.INTERNAL}: zero not taken: {error}")

    def _sample(
        self, tick: Tick, r: RobotReadings | None, u1_V: float, u2_V: float,
        i_ankle_A: float, i_bowden_A: float,
    ) -> RobotSample:  # fmt: skip
        q1, _, q2, _, q3, force_N = self._joints
        walk = self.walk
        sample = RobotSample(
            seq=tick.seq,
            t_s=tick.t_s,
            gait_phase=0.0 if walk is None else walk.phase,
            stance=force_N > self.settings.stance_threshold_N,
            carriage_ref_m=self._ref[0],
            carriage_m=q1,
            thigh_angle_ref_rad=self._ref[1],
            thigh_angle_rad=q2,
            knee_angle_rad=q3,
            ground_force_N=force_N,
            vertical_voltage_V=u1_V,
            rotary_voltage_V=u2_V,
            vertical_bias_m=0.0 if walk is None else walk.bias_m,
            treadmill_speed_m_s=self.applied["treadmill_speed_m_s"],
            limit_switches=0 if r is None else r.limit_switches,
            tick_monotonic_ns=tick.monotonic_ns,
        )
        pros = self.prosthesis
        return sample if pros is None else pros.sample(sample, tick, i_ankle_A, i_bowden_A)

    def _enter(self, state: RigState, why: str) -> None:
        if state is not RigState.HOMING:
            self.homing = None
        if state not in WALKING:
            self.walk = None
            if self.prosthesis is not None:  # the next write is zero current
                self.prosthesis.halt()
        previous = self.state
        self.state = state
        if previous is not state:
            self._event("state", f"{previous} -> {state}: {why}")

    def _event(
        self,
        kind: str,
        detail: str,
        old: dict[str, float] | None = None,
        new: dict[str, float] | None = None,
        who: str = "",
    ) -> None:
        self._emit(loop_event(self, kind, detail, old, new, who))
