"""How often a browser may try the operator PIN: a growing delay per client address.

A 4-digit PIN has 10,000 values; tried without limit it falls in minutes. The guard keys
every attempt by the client's address (console/client_address.py) and makes it wait after
each wrong PIN in a row: the first wrong PIN is free (a typo costs nothing), the second
waits `FIRST_DELAY_S` (1 s), each further one twice as long, up to `MAX_DELAY_S` (5 min).
From the eleventh wrong PIN in a row on every try waits 5 min, so a client that has tried
100 wrong PINs needs more than 34 days for the next 10,000 (the lab asked for a day).

An attempt that comes before its address's wait is over is not checked at all, not even
the right PIN: otherwise an attacker would lose nothing by ignoring the wait. It is
answered with the time left, and only the first such early attempt of each wait is worth
reporting (`PinVerdict.report`), so a client that hammers the button cannot flood the bus.
The right PIN from another address is checked as usual: one attacker cannot lock the
operators out. The right PIN resets its address's count. The comparison is constant-time
over digests of both PINs (hmac), so neither the PIN's characters nor its length leak.

Memory is bounded: at most `max_addresses` addresses are kept, and a new one evicts the
address whose last attempt is the oldest (an attacker's own address, being busy, stays).
Time is injected (`clock`, monotonic seconds), so tests walk the schedule without waiting.
Dataflow position: the console's operator unlock (console/unlock.py), pure logic.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

FIRST_DELAY_S = 1.0
"""The wait after the second wrong PIN in a row (the first is free)."""
MAX_DELAY_S = 300.0
"""The longest wait: from the eleventh wrong PIN in a row on (the tenth waits 256 s)."""
FREE_FAILURES = 1
"""Wrong PINs in a row that cost no wait: a typo."""
MAX_ADDRESSES = 4096
"""Addresses the guard remembers; the one idle longest goes first."""

VerdictKind = Literal["unlocked", "wrong_pin", "pin_slowed"]


@dataclass(frozen=True, slots=True)
class PinVerdict:
    """What one attempt got: its kind, the address's wrong PINs in a row, and its wait."""

    kind: VerdictKind
    failures: int
    """Wrong PINs in a row from this address (0 after the right one)."""
    retry_after_s: float
    """How long this address must wait before its next attempt is checked."""
    report: bool = True
    """Worth an event on the bus: every checked attempt, and the first early one of a wait."""


def delay_after_s(failures: int) -> float:
    """The wait after `failures` wrong PINs in a row: none for a typo, then doubling."""
    doublings = failures - FREE_FAILURES - 1
    if doublings < 0:
        return 0.0
    if doublings >= 32:  # far beyond the cap: no float overflow
        return MAX_DELAY_S
    return min(FIRST_DELAY_S * 2.0**doublings, MAX_DELAY_S)


@dataclass(slots=True)
class _Address:
    failures: int = 0
    not_before_s: float = 0.0
    """Clock time before which no attempt of this address is checked."""
    reported_early: bool = False
    """An early attempt of the current wait has been reported already."""


class PinGuard:
    """Checks PINs per client address; thread-safe (viser calls back from a pool)."""

    def __init__(
        self,
        pin: str,
        clock: Callable[[], float] = time.monotonic,
        max_addresses: int = MAX_ADDRESSES,
    ) -> None:
        if max_addresses < 1:
            raise ValueError(f"max_addresses {max_addresses} must be at least 1")
        self._digest = _digest(pin)
        self._clock = clock
        self._max_addresses = max_addresses
        self._addresses: collections.OrderedDict[str, _Address] = collections.OrderedDict()
        self._lock = threading.Lock()

    def attempt(self, address: str, pin: str) -> PinVerdict:
        """One try of `pin` from `address`: checked if its wait is over, else refused."""
        now = self._clock()
        with self._lock:
            record = self._addresses.get(address)
            if record is None:
                record = _Address()
                self._addresses[address] = record
                while len(self._addresses) > self._max_addresses:
                    self._addresses.popitem(last=False)
            self._addresses.move_to_end(address)
            if now < record.not_before_s:
                first = not record.reported_early
                record.reported_early = True
                return PinVerdict(
                    "pin_slowed", record.failures, record.not_before_s - now, report=first
                )
            if hmac.compare_digest(_digest(pin), self._digest):
                del self._addresses[address]
                return PinVerdict("unlocked", 0, 0.0)
            record.failures += 1
            wait_s = delay_after_s(record.failures)
            record.not_before_s = now + wait_s
            record.reported_early = False
            return PinVerdict("wrong_pin", record.failures, wait_s)

    def failures(self, address: str) -> int:
        """Wrong PINs in a row from `address` (0 for one the guard does not hold)."""
        with self._lock:
            record = self._addresses.get(address)
            return 0 if record is None else record.failures

    def __len__(self) -> int:
        """How many addresses the guard holds now."""
        with self._lock:
            return len(self._addresses)


def _digest(pin: str) -> bytes:
    """Equal-length digests: compare_digest then takes as long for any PIN typed."""
    return hashlib.sha256(pin.encode()).digest()
