"""Which rigs are on the bus, and the operator's "Rig" dropdown that switches between them.

`LiveRigs` follows every liveliness token `biartic/*/alive` (a live server's or a
replay's) with a liveliness subscriber on the console's own session: its history gives
the rigs already there, then each token reports its coming (PUT) and going (DELETE).
`RigPicker` is one operator browser's dropdown: its options are the live rigs plus the
rig the console follows now (always listed, even while its server is away), and a
choice asks the console to switch; the console decides, and every browser's dropdown
then shows the console's rig.
Dataflow position: the console, between the bus's liveliness and the page.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any

import viser
import zenoh

from console.status_view import error_markdown
from contract.bus import ALL_SERVERS, rig_of_alive_key


def rig_choices(live: Iterable[str], current: str) -> tuple[str, ...]:
    """The dropdown's options: every live rig and the current one, sorted, each once."""
    return tuple(sorted({*live, current}))


class LiveRigs:
    """The rigs whose liveliness token is held now, kept up to date by Zenoh."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self._rigs: set[str] = set()
        self._subscriber = session.liveliness().declare_subscriber(
            ALL_SERVERS, self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        rig = rig_of_alive_key(str(sample.key_expr))
        if rig is None:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._rigs.add(rig)
            else:
                self._rigs.discard(rig)

    def names(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._rigs)

    def close(self) -> None:
        self._subscriber.undeclare()  # type: ignore[no-untyped-call]


SwitchRig = Callable[[str, int | None], str]
"""(rig, client id) -> why not, or empty when the console now follows that rig."""


class RigPicker:
    """One operator browser's "Rig" dropdown, and the reason a switch was refused."""

    def __init__(
        self,
        client: viser.ClientHandle,
        current: str,
        switch: SwitchRig,
        is_operator: Callable[[int | None], bool],
    ) -> None:
        gui = client.gui
        self._switch = switch
        self._is_operator = is_operator
        self._current = current
        self.dropdown: viser.GuiDropdownHandle[str] = gui.add_dropdown(
            "Rig", (current,), initial_value=current, order=2, hint="the rig this console shows"
        )
        self.error = gui.add_markdown("", order=3)
        self.dropdown.on_update(self._on_pick)

    def _on_pick(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None or not self._is_operator(event.client_id):
            return  # our own echo of the console's rig, or not an operator
        wanted = str(self.dropdown.value)
        if wanted == self._current:
            return
        problem = self._switch(wanted, event.client_id)
        if problem:
            self.dropdown.value = self._current  # type: ignore[misc]  # (viser's setter)
            self.error.content = error_markdown(problem)
        else:
            self._current = wanted
            self.error.content = ""

    def show(self, options: tuple[str, ...], current: str) -> None:
        """The live rigs and the console's rig (a switch made in any browser shows here)."""
        if self.dropdown.options != options:
            self.dropdown.options = options  # first: it may reset the value to options[0]
        self._current = current
        if self.dropdown.value != current:
            self.dropdown.value = current  # type: ignore[misc]  # (viser's setter)
