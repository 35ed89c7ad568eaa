"""One operator browser's controls: sliders, the mass, the buttons, and its E-STOP panel.

Built per browser (client.gui), only for operators. The parameters' controls are the
server's: one per `ParamInfo` of its status, in its order, with its label, range, step
and kind (a slider, or a typed number the page does not clamp); they are built when the
first status arrives and again when a status describes them differently (another rig,
a restarted server with other limits). A control's move becomes a params request; the
control then shows what the server confirms, or snaps back to the server's value with
the server's reason. Requests go through one worker per browser that sends
the newest value of each parameter, so a dragged slider never queues up stale ones.
While the rig is a replay the buttons and the recorder's controls are hidden and the
parameters only show the recorded values; E-STOP stays (a replay answers it with an
error, which shows here). The buttons follow the rig's type (`Status.rig_type`): the
bypass rig has Calibrate, the test robot Home (idle only) instead, and its Start is
disabled, with a hint and a note saying why, until its status says it is homed; the
server refuses both anyway, the page only does not offer what would be refused.
Dataflow position: the console, between a browser and the rig client.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from console.rig_client import RigClient
from console.status_view import error_markdown, needs_homing
from contract.description import LEGACY_RIG_TYPES
from contract.description import RIG_TYPE as BYPASS
from contract.messages import ParamInfo, RecorderStatus, Status
from contract.testrobot import RIG_TYPE as TESTROBOT

BUTTONS = ("Start", "Stop", "Reset", "Marker", "Calibrate", "Home")
"""Each sends its command (its label in lower case); "Calibrate" only while idle, which
the server checks: a refusal shows here, the calibration's result in the events."""
RIG_TYPE_BUTTONS = {"Calibrate": BYPASS, "Home": TESTROBOT}
"""The buttons only one rig type has; the others are every rig's."""
START_NOT_HOMED = "Home the robot first: the server refuses Start until it found its zero"
HOME_NOTE = "**Not homed:** press Home (in idle) before Start."
REPLAY_NOTE = "**Replay: controls of the live rig are off.**"


NOTES_QUIET_S = 3.0
"""The notes follow the recorder again this long after this browser last edited them."""
_STEPS_PER_RANGE = 100
"""A parameter whose step the server does not say moves in hundredths of its range."""

ParamInput = viser.GuiSliderHandle[float] | viser.GuiNumberHandle[float]
ControlShape = tuple[str, str, str, float, float, float]
"""(name, label, widget, min, max, step) of one parameter's control."""


def control_shapes(params: dict[str, ParamInfo]) -> tuple[ControlShape, ...]:
    """How each parameter of a status is shown: what the controls are built from."""
    shapes = []
    for name, info in params.items():
        span = info.max - info.min
        step = info.step if info.step > 0.0 else (span / _STEPS_PER_RANGE if span > 0.0 else 1.0)
        widget = "number" if info.widget == "number" else "slider"
        shapes.append((name, info.label or name, widget, info.min, info.max, step))
    return tuple(shapes)


class OperatorControls:
    def __init__(
        self,
        client: viser.ClientHandle,
        rig: RigClient,
        request_estop: Callable[[], None],
        is_operator: Callable[[int | None], bool],
    ) -> None:
        self.client = client
        self.rig = rig
        self._is_operator = is_operator
        self._pending: dict[str, float] = {}
        self._in_flight: set[str] = set()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        gui = client.gui
        self.inputs: dict[str, ParamInput] = {}
        """The parameters' controls, built from the server's status (`show_server_values`)."""
        self.shapes: tuple[ControlShape, ...] = ()
        """What the controls were built from."""
        self.buttons: list[viser.GuiButtonHandle] = []
        self.rig_type = BYPASS
        """The type of the rig the buttons are for, as its status says."""
        self.live = True
        """False while the rig is a replay: nothing here but E-STOP is sent."""
        # explicit orders: the parameters' controls come later, between note and error
        self._folder = gui.add_folder("Controls", order=10)
        with self._folder:
            self.replay_note = gui.add_markdown(REPLAY_NOTE, visible=False, order=0)
            self.error = gui.add_markdown("", order=2)
            self.home_note = gui.add_markdown(HOME_NOTE, visible=False, order=2.5)
            for k, label in enumerate(BUTTONS):
                button = gui.add_button(label, order=3 + k, visible=self._shown(label))
                button.on_click(self._on_button)
                self.buttons.append(button)
        self.recording = gui.add_folder("Recording", order=11)
        with self.recording:
            self.record = gui.add_checkbox("Record", initial_value=False)
            self.record.on_update(self._on_record)
            self.notes = gui.add_text("Session notes", initial_value="")
            self.notes.on_update(self._on_notes)
        self._notes_edited_s = 0.0
        # E-STOP in a panel of its own: its clicks never share the sliders' throttle
        self.estop_panel = gui.add_panel()
        with self.estop_panel.add_tab("Emergency stop"):
            estop = gui.add_button("E-STOP", color="red", hint="Esc also stops the rig")
        # floating over the 3D view's top edge, clear of the docked columns
        self.estop_panel.float(x=16, y=-16, width=320, height=120)

        @estop.on_click
        def _(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            if self._is_operator(event.client_id):
                request_estop()

        hotkey = gui.add_command("E-STOP", description="stop the rig now", hotkey="escape")

        @hotkey.on_trigger
        def _(event: viser.CommandEvent) -> None:
            if self._is_operator(event.client_id):
                request_estop()

        self._worker = threading.Thread(target=self._send_loop, daemon=True)
        self._worker.start()

    def _build_inputs(self, params: dict[str, ParamInfo]) -> None:
        """The parameters' controls as the server describes them; rebuilt when that changes."""
        shapes = control_shapes(params)
        if shapes == self.shapes:
            return
        gui = self.client.gui
        inputs: dict[str, ParamInput] = {}
        with self._folder:
            for k, (name, label, widget, low, high, step) in enumerate(shapes):
                value, order = params[name].value, 1 + k / 100
                handle: ParamInput
                if widget == "number":
                    # no min/max in the page: a typed value goes to the server, which decides
                    handle = gui.add_number(label, initial_value=value, step=step, order=order)
                else:
                    shown = min(max(value, low), high)
                    handle = gui.add_slider(
                        label, min=low, max=high, step=step, initial_value=shown, order=order
                    )
                handle.disabled = not self.live
                self._watch(name, handle)
                inputs[name] = handle
        old, self.inputs, self.shapes = self.inputs, inputs, shapes
        self.forget_pending()  # a value moved on the old controls is not for the new
        for handle in old.values():
            handle.remove()

    def _watch(self, name: str, handle: ParamInput) -> None:
        def on_update(event: viser.GuiEvent[Any]) -> None:
            if event.client is None or not self._is_operator(event.client_id) or not self.live:
                return  # our own echo of the server's value, not an operator, or a replay
            with self._lock:
                self._pending[name] = float(handle.value)
            self._wake.set()

        handle.on_update(on_update)

    def _on_button(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if not self._is_operator(event.client_id) or not self.live:
            return
        name = event.target.label.lower()
        extra = {"text": f"marker from {self.rig.console_id}"} if name == "marker" else {}
        reply = self.rig.command(name, **extra)
        if reply is None:
            self._show_error(self.rig.no_answer())
        elif not reply.ok:
            self._show_error(reply.error)
        else:
            self._show_error("")

    def _on_record(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        if event.client is None or not self._is_operator(event.client_id) or not self.live:
            return  # our own echo of the recorder's state, not an operator, or a replay
        wanted = bool(self.record.value)
        problem = self.rig.recorder_command({"command": "record", "on": wanted})
        self._show_error(f"Recorder: {problem}" if problem else "")

    def _on_notes(self, event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
        if event.client is None or not self._is_operator(event.client_id) or not self.live:
            return
        self._notes_edited_s = time.monotonic()
        problem = self.rig.recorder_command({"command": "notes", "text": self.notes.value})
        self._show_error(f"Recorder: {problem}" if problem else "")

    def show_recorder(self, recorder: RecorderStatus | None) -> None:
        """The Record toggle and the notes follow the recorder (and other consoles)."""
        armed = recorder is not None and recorder.armed
        if self.record.value != armed:
            self.record.value = armed  # type: ignore[misc]  # (viser's setter)
        self.record.disabled = recorder is None
        typing = time.monotonic() - self._notes_edited_s < NOTES_QUIET_S
        if recorder is not None and not typing and self.notes.value != recorder.notes:
            self.notes.value = recorder.notes  # type: ignore[misc]

    def show_live(self, live: bool) -> None:
        """A live rig gets every control; a replay only E-STOP and the recorded values."""
        if live == self.live:
            return
        self.live = live
        self.forget_pending()
        self.replay_note.visible = not live
        for button in self.buttons:
            button.visible = self._shown(button.label)
        if not live:
            self.home_note.visible = False
        for handle in list(self.inputs.values()):
            handle.disabled = not live
        self.recording.visible = live
        self._show_error("")

    def _shown(self, label: str) -> bool:
        only = RIG_TYPE_BUTTONS.get(label)
        return self.live and (only is None or only == self.rig_type)

    def button(self, label: str) -> viser.GuiButtonHandle:
        """The button of this label (BUTTONS)."""
        return next(button for button in self.buttons if button.label == label)

    def show_rig(self, status: Status) -> None:
        """The buttons of the rig's type; a test robot's Start only once it is homed, its
        Home only in idle."""
        rig_type = LEGACY_RIG_TYPES.get(status.rig_type, status.rig_type)
        if rig_type != self.rig_type:
            self.rig_type = rig_type
            for button in self.buttons:
                button.visible = self._shown(button.label)
        unhomed = needs_homing(status)
        start = self.button("Start")
        start.disabled = unhomed
        start.hint = START_NOT_HOMED if unhomed else None
        self.button("Home").disabled = status.state != "idle"
        self.home_note.visible = unhomed and self.live

    def forget_pending(self) -> None:
        """After a rig switch: no parameter moved for the old rig goes to the new one."""
        with self._lock:
            self._pending.clear()

    def show_error(self, text: str) -> None:
        """A problem for this operator to read, e.g. a replay's answer to E-STOP."""
        self._show_error(text)

    def _send_loop(self) -> None:
        while True:
            self._wake.wait()
            with self._lock:
                update, self._pending = self._pending, {}
                self._in_flight = set(update)
                self._wake.clear()
            if not update:
                continue
            answer = self.rig.params(update)
            with self._lock:
                self._in_flight = set()
            if answer.values:
                self._show_values(answer.values)
            self._show_error("" if answer.ok else f"Rejected: {answer.error}")

    def show_server_values(self, status: Status) -> None:
        """Follow the server: its parameters' controls, and their values (changes from
        other consoles), except what is being sent; the buttons of its type."""
        self.show_rig(status)
        self._build_inputs(status.params)
        self._show_values({name: info.value for name, info in status.params.items()})

    def _show_values(self, values: dict[str, float]) -> None:
        with self._lock:
            busy = set(self._pending) | self._in_flight
        for name, handle in list(self.inputs.items()):
            if name in values and name not in busy and handle.value != values[name]:
                handle.value = values[name]  # type: ignore[misc]  # (viser's setter)

    def _show_error(self, text: str) -> None:
        shown = error_markdown(text)
        if self.error.content != shown:
            self.error.content = shown
