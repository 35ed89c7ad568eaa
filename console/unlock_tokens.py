"""Unlock tokens: an operator who reloads the page stays unlocked, for a while.

When a browser behind the console's HTTPS proxy enters the right PIN, the console issues a
token (32 random bytes, `secrets`) that expires `lifetime_s` after the unlock (12 h by
default, `[console] unlock_token_lifetime_s`). The page never sees it: the console puts an
invisible image on that browser's page whose address carries a one-time claim
(console/https_proxy.py `UNLOCK_PATH`), the proxy exchanges the claim for the token and
answers with a Secure HttpOnly SameSite=Strict cookie, and the browser sends the cookie with
the websocket upgrade of its next page load. A claim is good once and for `CLAIM_LIFETIME_S`.

Tokens live only in this process's memory with their expiry: a console that exits (or
`revoke_all`) takes every one with it. An expired token is reported once as expired (for
the `token_expired` security event) and then forgotten; an unknown one is just unknown.
At most `max_tokens` are held (only a right PIN makes one); the oldest goes first.
Time is injected (`clock`, monotonic seconds).
Dataflow position: the console's operator unlock, between console/unlock.py and the proxy.
"""

from __future__ import annotations

import collections
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

DEFAULT_LIFETIME_S = 12 * 3600.0
"""An operator's shift: a reload the next morning asks for the PIN again."""
CLAIM_LIFETIME_S = 60.0
"""The page loads the claim's image at once; a claim left unused this long is void."""
MAX_TOKENS = 256

TokenCheck = Literal["valid", "expired", "unknown"]


@dataclass(slots=True)
class _Token:
    expires_s: float
    claim: str | None
    """The one-time claim that fetches this token into a cookie; None once redeemed."""
    claim_expires_s: float


class UnlockTokens:
    """Issued tokens and their expiry, in memory only; thread-safe."""

    def __init__(
        self,
        lifetime_s: float = DEFAULT_LIFETIME_S,
        clock: Callable[[], float] = time.monotonic,
        max_tokens: int = MAX_TOKENS,
    ) -> None:
        if not lifetime_s > 0.0:
            raise ValueError(f"an unlock token's lifetime {lifetime_s} s must be positive")
        self.lifetime_s = lifetime_s
        self._clock = clock
        self._max_tokens = max_tokens
        self._tokens: collections.OrderedDict[str, _Token] = collections.OrderedDict()
        self._claims: dict[str, str] = {}
        """claim -> token, while the claim is unredeemed."""
        self._lock = threading.Lock()

    def issue(self) -> str:
        """A new token, valid for `lifetime_s` from now; returns its one-time claim."""
        now = self._clock()
        token, claim = secrets.token_urlsafe(32), secrets.token_urlsafe(32)
        with self._lock:
            self._tokens[token] = _Token(now + self.lifetime_s, claim, now + CLAIM_LIFETIME_S)
            self._claims[claim] = token
            while len(self._tokens) > self._max_tokens:
                _, oldest = self._tokens.popitem(last=False)
                if oldest.claim is not None:
                    self._claims.pop(oldest.claim, None)
        return claim

    def redeem(self, claim: str) -> tuple[str, float] | None:
        """The token of an unused, fresh claim and its seconds left; None otherwise (once)."""
        now = self._clock()
        with self._lock:
            token = self._claims.pop(claim, None)
            entry = None if token is None else self._tokens.get(token)
            if token is None or entry is None:
                return None
            entry.claim = None
            if now >= entry.claim_expires_s or now >= entry.expires_s:
                return None
            return token, entry.expires_s - now

    def check(self, token: str) -> TokenCheck:
        """Whether a page's token still unlocks; an expired one is reported once."""
        now = self._clock()
        with self._lock:
            entry = self._tokens.get(token)
            if entry is None:
                return "unknown"
            if now < entry.expires_s:
                return "valid"
            del self._tokens[token]
            return "expired"

    def revoke_all(self) -> None:
        with self._lock:
            self._tokens.clear()
            self._claims.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._tokens)
