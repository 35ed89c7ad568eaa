"""One operator browser's "Replay" folder: play, pause, speed, the position, the markers.

Shown only while the rig's status carries `Status.replay` (`biartic replay`,
docs/bus.md "Replays"). Every move becomes a control on biartic/<rig>/replay; one
worker per browser sends the newest control of each kind (play/pause, speed, seek), so
dragging the position sends the newest place, not a queue of stale ones. The folder
then follows the replay's status, except a control this browser moved in the last
`QUIET_S` or has not had answered yet: the slider does not jump back under the hand.
Dataflow position: the console, between a browser and the rig client.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from console.rig_client import RigClient
from console.status_view import error_markdown, position_line
from contract.messages import ReplayInfo

SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 10.0)
"""The speeds offered, times real time; the replay takes 0.1 to 10."""
QUIET_S = 1.0
"""A control follows the replay again this long after this browser last moved it."""
NO_MARKERS = "no markers in this file"


def speed_options(speed: float) -> tuple[str, ...]:
    """The offered speeds as labels, with the replay's own (`--speed 1.5`) among them."""
    values = sorted({*SPEEDS, speed})
    return tuple(f"{value:g}" for value in values)


def marker_options(markers: list[tuple[float, str]]) -> tuple[str, ...]:
    """One dropdown entry per marker, numbered so two alike stay apart."""
    if not markers:
        return (NO_MARKERS,)
    return tuple(f"{i}. {t_s:.3f} s · {text}" for i, (t_s, text) in enumerate(markers, 1))


def markers_markdown(markers: list[tuple[float, str]]) -> str:
    if not markers:
        return f"*{NO_MARKERS}*"
    return "  \n".join(
        f"{i}. **{t_s:.3f} s** {html.escape(text, quote=False)}"
        for i, (t_s, text) in enumerate(markers, 1)
    )


class ReplayPanel:
    def __init__(
        self,
        client: viser.ClientHandle,
        rig: RigClient,
        is_operator: Callable[[int | None], bool],
    ) -> None:
        self.rig = rig
        self._is_operator = is_operator
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._pending: dict[str, dict[str, object]] = {}
        """kind (playing, speed, seek): the newest control of that kind not sent yet."""
        self._in_flight: set[str] = set()
        self._moved_s: dict[str, float] = {}
        self._markers: list[tuple[float, str]] = []
        self._range = (0.0, 1.0)
        gui = client.gui
        self.folder = gui.add_folder("Replay", order=9, visible=False)
        with self.folder:
            self.info = gui.add_markdown("")
            self.play = gui.add_button("Play", color="green")
            self.pause = gui.add_button("Pause")
            self.speed: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Speed ×", speed_options(1.0), initial_value="1"
            )
            self.position = gui.add_slider(
                "Position [s]", min=0.0, max=1.0, step=0.001, initial_value=0.0
            )
            self.markers = gui.add_markdown(f"*{NO_MARKERS}*")
            self.marker_choice: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Markers", (NO_MARKERS,), disabled=True
            )
            self.go_to = gui.add_button("Go to marker", disabled=True)
            self.error = gui.add_markdown("")
        self.play.on_click(self._on_play)
        self.pause.on_click(self._on_play)
        self.speed.on_update(self._on_speed)
        self.position.on_update(self._on_position)
        self.go_to.on_click(self._on_go_to)
        self._worker = threading.Thread(target=self._send_loop, daemon=True)
        self._worker.start()

    # this browser's moves ---------------------------------------------------------------

    def _ask(self, kind: str, request: dict[str, object]) -> None:
        with self._lock:
            self._pending.pop(kind, None)  # re-inserted last: sent after older kinds
            self._pending[kind] = request
            self._moved_s[kind] = time.monotonic()
        self._wake.set()

    def _on_play(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if not self._is_operator(event.client_id):
            return
        command = "play" if event.target is self.play else "pause"
        self._ask("playing", {"command": command})

    def _on_speed(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None or not self._is_operator(event.client_id):
            return  # our own echo of the replay's speed, or not an operator
        try:
            speed = float(self.speed.value)
        except ValueError:
            return
        self._ask("speed", {"command": "speed", "speed": speed})

    def _on_position(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None or not self._is_operator(event.client_id):
            return
        self._ask("seek", {"command": "seek", "t_s": float(self.position.value)})

    def _on_go_to(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if not self._is_operator(event.client_id):
            return
        options = marker_options(self._markers)
        choice = self.marker_choice.value
        if not self._markers or choice not in options:
            return
        low, high = self._range
        t_s = min(max(self._markers[options.index(choice)][0], low), high)
        self._ask("seek", {"command": "seek", "t_s": t_s})
        self.position.value = round(t_s, 3)  # type: ignore[misc]  # (viser's setter)

    def forget_pending(self) -> None:
        """After a rig switch: nothing asked of the old rig goes to the new one."""
        with self._lock:
            self._pending.clear()

    def _send_loop(self) -> None:
        while True:
            self._wake.wait()
            with self._lock:
                requests, self._pending = self._pending, {}
                self._in_flight = set(requests)
                self._wake.clear()
            problems = [self.rig.replay_control(request) for request in requests.values()]
            with self._lock:
                self._in_flight = set()
                now = time.monotonic()
                for kind in requests:  # and from the answer on: the status comes after it
                    self._moved_s[kind] = now
            if requests:
                shown = "; ".join(problem for problem in problems if problem)
                self._show_error(f"Replay: {shown}" if shown else "")

    def _quiet(self, kind: str) -> bool:
        """Whether this browser moved `kind` lately: the page shows its move, not the bus."""
        with self._lock:
            busy = kind in self._pending or kind in self._in_flight
            return busy or time.monotonic() - self._moved_s.get(kind, 0.0) < QUIET_S

    # following the replay ---------------------------------------------------------------

    def show(self, info: ReplayInfo | None) -> None:
        """Follow the replay's status; hidden when the rig is not a replay."""
        if info is None:
            if self.folder.visible:
                self.folder.visible = False
                self._show_error("")
            return
        if not self.folder.visible:
            self.folder.visible = True
        state = f"playing at {info.speed:g}×" if info.playing else "paused"
        line = f"**{html.escape(position_line(info))}** · {state}"
        if self.info.content != line:
            self.info.content = line
        if self.play.disabled != info.playing:
            self.play.disabled = info.playing
            self.pause.disabled = not info.playing
        self._show_speed(info.speed)
        self._show_position(info)
        self._show_markers(info.markers)

    def _show_speed(self, speed: float) -> None:
        options = speed_options(speed)
        if self.speed.options != options:
            self.speed.options = options
        if not self._quiet("speed") and self.speed.value != f"{speed:g}":
            self.speed.value = f"{speed:g}"  # type: ignore[misc]  # (viser's setter)

    def _show_position(self, info: ReplayInfo) -> None:
        new_range = (info.start_t_s, info.end_t_s)
        if new_range != self._range:  # another file: the slider spans it
            self._range = new_range
            self.position.min, self.position.max = new_range
            self.position.value = round(info.position_s, 3)  # type: ignore[misc]
        if not self._quiet("seek"):
            position = round(info.position_s, 3)
            if self.position.value != position:
                self.position.value = position  # type: ignore[misc]  # (viser's setter)

    def _show_markers(self, markers: list[tuple[float, str]]) -> None:
        if markers == self._markers:
            return
        self._markers = list(markers)
        self.markers.content = markers_markdown(markers)
        self.marker_choice.options = marker_options(markers)
        self.marker_choice.disabled = not markers
        self.go_to.disabled = not markers

    def _show_error(self, text: str) -> None:
        shown = error_markdown(text)
        if self.error.content != shown:
            self.error.content = shown
