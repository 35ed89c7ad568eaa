"""Who may do what on a lab network, and the security events that say who was refused.

On loopback (the default) every local process is trusted. On a lab network every link is
TLS with the lab's certificates (`biartic lab init`), and the router's access control
gives each certificate's common name a role: the rig's server, operators, observers.
What a refusal looks like travels on biartic/<rig>/security, so the server's log and
every recording say who was refused, by whom and why.
"""

from __future__ import annotations

from typing import Literal

import msgspec

Role = Literal["rig", "operator", "observer"]
"""A rig's server may do everything on its rig's keys; an operator may command and set
parameters of every rig; an observer may only subscribe (and press E-STOP)."""

SecurityKind = Literal["wrong_pin", "pin_slowed", "unlocked", "token_expired", "refused"]
"""wrong_pin: an operator PIN failed at a console. pin_slowed: an attempt came before the
client's delay was over and was not checked. unlocked: a console client became operator.
token_expired: a reloaded page's unlock token was too old. refused: the router's access
control dropped a request (who, and what it tried)."""


class SecurityEvent(msgspec.Struct, frozen=True, kw_only=True):
    """One security-relevant event, on biartic/<rig>/security."""

    kind: SecurityKind
    source: str
    """Who reported it: `console/<console-id>` or `router`."""
    client: str
    """Who it is about: a browser's address at a console, or a certificate's common name
    and address at the router."""
    detail: str
    t_ns: int
    """Wall-clock time of the event (time.time_ns) at the source."""
    failures: int = 0
    """Consecutive wrong PINs from this client so far (wrong_pin, pin_slowed)."""
    retry_after_s: float = 0.0
    """How long this client must wait before its next attempt is checked."""
