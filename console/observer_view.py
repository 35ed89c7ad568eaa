"""One browser of a console that holds an observer's certificate: a note and E-STOP.

A console opened with a lab's observer file (`--zenoh-config observer.json5`, whose
Zenoh metadata says "observer") may only watch and E-STOP on the bus: the router drops
everything else it would send. So no browser of it gets the operator controls or the
PIN box (their every request would be refused); each gets this note saying why, and an
E-STOP that works for every browser, as it does on the bus for every authenticated
client. The button lives in a panel of its own and Escape triggers it unthrottled, as an
operator's (console/operator_controls.py); the console sends it on the server's estop key.
Dataflow position: the console, between a browser and the console's E-STOP sender.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from console.status_view import error_markdown

OBSERVER_NOTE = (
    "**Observer's certificate.** This console holds an observer's certificate of the lab: "
    "it may watch the rig and E-STOP it, nothing else. The controls need a console "
    "opened with the operator's file (`--zenoh-config operator.json5`)."
)


class ObserverView:
    """The note, E-STOP (button and Escape) and E-STOP's problem, for one browser."""

    def __init__(self, client: viser.ClientHandle, request_estop: Callable[[], None]) -> None:
        gui = client.gui
        self.note = gui.add_markdown(OBSERVER_NOTE, order=-10)
        self.error = gui.add_markdown("", order=-9)
        self.estop_panel = gui.add_panel()
        with self.estop_panel.add_tab("Emergency stop"):
            estop = gui.add_button("E-STOP", color="red", hint="Esc also stops the rig")
        self.estop_panel.float(x=16, y=-16, width=320, height=120)

        @estop.on_click
        def _(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            request_estop()  # every browser: E-STOP is open to everyone on the bus too

        hotkey = gui.add_command("E-STOP", description="stop the rig now", hotkey="escape")

        @hotkey.on_trigger
        def _(event: viser.CommandEvent) -> None:
            request_estop()

    def show_error(self, text: str) -> None:
        """A problem of this console's E-STOP, e.g. that the rig is a replay."""
        shown = error_markdown(text)
        if self.error.content != shown:
            self.error.content = shown
