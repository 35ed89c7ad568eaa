"""The router's refusals, read from Zenoh's own log, as security events.

Zenoh's access control drops a denied message without a word to either side; the only
trace is its log (at `trace` level for the access-control module, which also names every
allowed message). The router reads its own log, keeps the certificate common name
behind each Zenoh id, and turns each denial into a `SecurityEvent` on the rig's
`security` key (not the verdicts Zenoh weighs when a client merely declares a key), at
most one a second for the same client, message and key (a client that hammers the
router cannot flood the bus; the next event counts what was held back).
A TLS handshake refused for want of a valid certificate is a refusal too.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass

from contract.access import SecurityEvent

ACCESS_LOG_FILTER = "warn,zenoh::net::routing::interceptor::access_control=trace"
"""The router's log filter: warnings, and every decision of the access control."""
REPEAT_PERIOD_S = 1.0
BATCH_WINDOW_S = 0.05
"""A first verdict alone this long is a message's; more on its key, a declaration's."""

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_DECISION = re.compile(
    r"(?:Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<subject>\S+))? is "
    r"(?P<verdict>unauthorized|authorized) to (?P<action>.+?) \((?P<flow>ingress|egress)\) "
    r"on (?P<key>\S+)"
)
_COMMON_NAME = re.compile(r"CertCommonName\(([^)]*)\)")
_INTERFACE = re.compile(r"Interface\(([^)]*)\)")
_TLS_REFUSALS = (
    "peer sent no certificates",
    "UnknownIssuer",
    "UnknownCA",
    "BadCertificate",
    "CertificateRequired",
)
"""What the TLS link's warnings say when a client holds no certificate of this lab."""


@dataclass(frozen=True, slots=True)
class Refusal:
    client: str
    """`operator` or `observer` (common name), with the interface: `observer on eth1`."""
    action: str
    key: str

    def rig(self) -> str | None:
        parts = self.key.split("/")
        return parts[1] if len(parts) > 1 and parts[0] == "biartic" else None


class RefusalReader:
    """Feed it the router's log lines; it calls `publish(rigs, event)` for each refusal
    worth telling (None for rigs: every rig the router serves)."""

    def __init__(
        self,
        publish: Callable[[str | None, SecurityEvent], None],
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self._publish = publish
        self._clock_s = clock_s
        self._who: dict[str, str] = {}
        self._last_s: dict[tuple[str, str, str], float] = {}
        self._held: dict[tuple[str, str, str], int] = {}
        self._pending: dict[tuple[str, str], tuple[float, Refusal]] = {}
        self._batches: dict[tuple[str, str], float] = {}
        self.refusals = 0

    def flush(self) -> None:
        """Tell the refusals that stood alone for `BATCH_WINDOW_S` (call it now and then:
        the log tap does, when the log is quiet)."""
        now = self._clock_s()
        for slot, (seen_s, refusal) in list(self._pending.items()):
            if now - seen_s >= BATCH_WINDOW_S:
                del self._pending[slot]
                self._tell(refusal)
        for slot, seen_s in list(self._batches.items()):
            if now - seen_s >= BATCH_WINDOW_S:
                del self._batches[slot]

    def _first_verdict(self, slot: tuple[str, str], refusal: Refusal | None) -> None:
        """A verdict not taken from the cache. When a client declares a key, the access
        control weighs every kind of message on it at once, a burst of verdicts for one
        key, and most of them "unauthorized" though nothing was sent; a refusal of a
        message actually sent stands alone. So a first verdict waits for the burst."""
        now = self._clock_s()
        if slot in self._batches:
            self._batches[slot] = now
            return
        if slot in self._pending:  # a second verdict on the same key: a declaration
            del self._pending[slot]
            self._batches[slot] = now
            return
        if refusal is not None:
            self._pending[slot] = (now, refusal)

    def line(self, text: str) -> bool:
        """Take one log line; True when it was the access control's (not for the log)."""
        plain = _ANSI.sub("", text)
        if "access_control" not in plain:
            reason = next((m for m in _TLS_REFUSALS if m in plain), None)
            if reason is not None and "tls" in plain.lower():
                self._tell(Refusal("a client without a valid lab certificate", reason, ""))
                return False  # a warning worth keeping in the log too
            return False
        decision = _DECISION.search(plain)
        if decision is None:
            return True
        zid, subject = decision["zid"], decision["subject"]
        if subject is not None:
            name = _COMMON_NAME.search(subject)
            interface = _INTERFACE.search(subject)
            who = name[1] if name else "a client without a certificate name"
            self._who[zid] = f"{who} on {interface[1]}" if interface else who
            if len(self._who) > 4096:  # ids of links long closed
                self._who.pop(next(iter(self._who)))
        refusal = None
        if decision["verdict"] == "unauthorized":
            who = self._who.get(zid, f"Zenoh id {zid}")
            action = f"{decision['action']} ({decision['flow']})"
            refusal = Refusal(who, action, decision["key"])
        if subject is not None:
            self._first_verdict((zid, decision["key"]), refusal)
        elif refusal is not None:  # from the cache: a message that was actually sent
            self._tell(refusal)
        self.flush()
        return True

    def _tell(self, refusal: Refusal) -> None:
        self.refusals += 1
        slot = (refusal.client, refusal.action, refusal.key)
        now = self._clock_s()
        if now - self._last_s.get(slot, -REPEAT_PERIOD_S) < REPEAT_PERIOD_S:
            self._held[slot] = self._held.get(slot, 0) + 1
            return
        if len(self._last_s) > 4096:
            self._last_s.clear()
            self._held.clear()
        self._last_s[slot] = now
        held = self._held.pop(slot, 0)
        more = f" ({held} more like it held back)" if held else ""
        what = (
            f"{refusal.action} on {refusal.key}"
            if refusal.key
            else f"a TLS link ({refusal.action})"
        )
        event = SecurityEvent(
            kind="refused",
            source="router",
            client=refusal.client,
            detail=f"refused {what}: not allowed for {refusal.client}{more}",
            t_ns=time.time_ns(),
        )
        self._publish(refusal.rig(), event)
