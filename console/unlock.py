"""A browser that must unlock the controls: its PIN box, the guard, its token, the events.

Off the console's own loopback address only a browser that entered the operator PIN gets
the controls (console/app.py). Each attempt goes through the PIN guard under the browser's
address (console/pin_guard.py, console/client_address.py): a wrong PIN makes that address
wait longer each time, and an attempt before the wait is over is not checked. Behind the
HTTPS proxy a right PIN also issues an unlock token (console/unlock_tokens.py), fetched into
a cookie by an invisible image on that browser's page, so a reload of the page within the
token's lifetime comes back unlocked; an expired or unknown token shows the PIN box again.
An operator whose page stays open stays unlocked: the token only decides reloads.

Every wrong PIN, the first early attempt of each wait, every unlock and every expired
token is a `contract.access.SecurityEvent` on biartic/<rig>/security, published through
the console's Zenoh session (`publish`), with the browser's address and the wait.
Dataflow position: the console, between a browser's PIN box and the bus.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import viser

from console.client_address import (
    UNKNOWN_ADDRESS,
    ClientRequest,
    ViserInternalsError,
    client_request,
)
from console.https_proxy import UNLOCK_PATH
from console.pin_guard import PinGuard, PinVerdict
from console.unlock_tokens import UnlockTokens
from contract.access import SecurityEvent, SecurityKind

PIN_LABEL = "Operator PIN"
UNLOCK_LABEL = "Unlock controls"


class OperatorUnlock:
    """Shows the PIN box to a browser that needs it and grants it the controls once due.

    `tokens`, `proxy_key` and `cookie` only behind the HTTPS proxy (the cookie's name);
    `grant` builds the operator's controls; `source` names the console in the events.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        guard: PinGuard,
        grant: Callable[[viser.ClientHandle], None],
        publish: Callable[[SecurityEvent], None],
        source: str,
        *,
        tokens: UnlockTokens | None = None,
        proxy_key: str | None = None,
        cookie: str | None = None,
        wall_time_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self._server = server
        self._guard = guard
        self._grant = grant
        self._publish = publish
        self._source = source
        self._tokens = tokens
        self._proxy_key = proxy_key
        self._cookie = cookie
        self._wall_time_ns = wall_time_ns
        self._warned = False

    def on_connect(self, client: viser.ClientHandle) -> None:
        """A new browser: its valid token unlocks it at once, else it gets the PIN box."""
        who = self._request(client.client_id)
        token = who.cookies.get(self._cookie) if self._cookie is not None else None
        if self._tokens is not None and token:
            check = self._tokens.check(token)
            if check == "valid":
                self._event("unlocked", who.address, "a reloaded page's unlock token")
                self._grant(client)
                return
            if check == "expired":
                lifetime_h = self._tokens.lifetime_s / 3600.0
                self._event(
                    "token_expired", who.address, f"unlock token older than {lifetime_h:g} h"
                )
                client.add_notification(
                    "Unlock expired",
                    f"This browser's unlock is older than {lifetime_h:g} h: enter the PIN again.",
                    color="yellow",
                )
        self._ask_pin(client, who.address)

    def _ask_pin(self, client: viser.ClientHandle, address: str) -> None:
        pin = client.gui.add_text(PIN_LABEL, "", order=-10)
        unlock = client.gui.add_button(UNLOCK_LABEL, order=-9)

        @unlock.on_click
        def _(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            if event.client_id != client.client_id:
                return
            typed = pin.value
            if not typed:
                client.add_notification("No PIN", "Type the operator PIN first.", color="yellow")
                return
            verdict = self._guard.attempt(address, typed)
            if verdict.kind == "unlocked":
                pin.remove()
                unlock.remove()
                self._event("unlocked", address, "the operator PIN")
                self._remember(client)
                self._grant(client)
                return
            self._refused(client, address, verdict)

    def _refused(self, client: viser.ClientHandle, address: str, verdict: PinVerdict) -> None:
        wait = _wait_text(verdict.retry_after_s)
        if verdict.kind == "wrong_pin":
            later = f" The next try is checked in {wait}." if verdict.retry_after_s > 0 else ""
            client.add_notification("Wrong PIN", f"The controls stay locked.{later}", color="red")
            detail = f"wrong PIN {verdict.failures} in a row"
        else:
            client.add_notification(
                f"Wait {wait}",
                f"After {verdict.failures} wrong PINs this try was not checked: "
                f"wait {wait}, then type the PIN again.",
                color="orange",
            )
            detail = f"a try {verdict.retry_after_s:.1f} s before its wait was over"
        if verdict.report:
            self._event(verdict.kind, address, detail, verdict)

    def _remember(self, client: viser.ClientHandle) -> None:
        """Behind the proxy: a token, fetched into this browser's cookie by an image."""
        if self._tokens is None:
            return
        claim = self._tokens.issue()
        client.gui.add_html(
            f'<img src="{UNLOCK_PATH}?claim={claim}" alt="" width="1" height="1" '
            'style="position:absolute;opacity:0">',
            order=1000,
        )

    def _request(self, client_id: int) -> ClientRequest:
        try:
            return client_request(self._server, client_id, self._proxy_key)
        except ViserInternalsError as error:
            if not self._warned:  # every browser then shares one address: stricter, not looser
                print(f"biartic console: warning: {error}", file=sys.stderr, flush=True)
                self._warned = True
            return ClientRequest(UNKNOWN_ADDRESS)

    def _event(
        self, kind: SecurityKind, address: str, detail: str, verdict: PinVerdict | None = None
    ) -> None:
        self._publish(
            SecurityEvent(
                kind=kind,
                source=self._source,
                client=address,
                detail=detail,
                t_ns=self._wall_time_ns(),
                failures=0 if verdict is None else verdict.failures,
                retry_after_s=0.0 if verdict is None else verdict.retry_after_s,
            )
        )


def _wait_text(seconds: float) -> str:
    """A wait as the page says it: whole seconds, rounded up (never "0 s" for a wait)."""
    return f"{math.ceil(seconds)} s"
