"""The operator PIN's attempt limit and the unlock tokens, with a clock the test moves.

console/pin_guard.py: the delays grow per address, an early attempt is not checked even
with the right PIN, another address still unlocks, memory stays bounded; the figure the
lab asked for: after 100 wrong PINs, 10,000 more tries take more than a day.
console/unlock_tokens.py: a claim is good once, a token until its lifetime is over.
"""

from __future__ import annotations

import pytest

from console.pin_guard import MAX_DELAY_S, PinGuard, delay_after_s
from console.unlock_tokens import CLAIM_LIFETIME_S, UnlockTokens

PIN = "4711"
DAY_S = 86_400.0


class Clock:
    """Monotonic seconds that move only when the test says."""

    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, seconds: float) -> None:
        self.now_s += seconds


@pytest.fixture
def clock() -> Clock:
    return Clock()


def test_the_first_wrong_pin_is_free_then_the_wait_doubles_from_1_s_to_5_min() -> None:
    waits = [delay_after_s(n) for n in range(12)]
    assert waits == [0, 0, 1, 2, 4, 8, 16, 32, 64, 128, 256, MAX_DELAY_S]
    assert delay_after_s(10_000) == MAX_DELAY_S == 300.0


def test_after_100_wrong_pins_the_next_10000_take_more_than_a_day(clock: Clock) -> None:
    guard = PinGuard(PIN, clock)
    for n in range(100):  # an attacker who waits out every delay, then tries again
        verdict = guard.attempt("10.0.0.66", f"{n:04d}x")
        assert verdict.kind == "wrong_pin"
        clock.advance(verdict.retry_after_s)
    assert guard.failures("10.0.0.66") == 100
    enforced_s = 0.0
    for n in range(10_000):
        verdict = guard.attempt("10.0.0.66", f"{n:04d}x")
        assert verdict.kind == "wrong_pin"  # every one checked: it came when it was due
        enforced_s += verdict.retry_after_s
        clock.advance(verdict.retry_after_s)
    assert enforced_s > DAY_S
    assert enforced_s == 10_000 * MAX_DELAY_S  # 34.7 days


def test_an_early_attempt_is_not_checked_even_with_the_right_pin(clock: Clock) -> None:
    guard = PinGuard(PIN, clock)
    assert guard.attempt("10.0.0.7", "0000").retry_after_s == 0.0  # a typo costs nothing
    second = guard.attempt("10.0.0.7", "1111")
    assert (second.kind, second.failures, second.retry_after_s) == ("wrong_pin", 2, 1.0)
    clock.advance(0.4)
    early = guard.attempt("10.0.0.7", PIN)
    assert early.kind == "pin_slowed"
    assert early.retry_after_s == pytest.approx(0.6)
    assert early.report  # the first early try of this wait is reported ...
    again = guard.attempt("10.0.0.7", PIN)
    assert again.kind == "pin_slowed"
    assert not again.report  # ... the ones after it are not: no flood of events
    assert guard.failures("10.0.0.7") == 2  # an unchecked try counts nothing either way
    clock.advance(0.6)
    unlocked = guard.attempt("10.0.0.7", PIN)
    assert (unlocked.kind, unlocked.failures, unlocked.retry_after_s) == ("unlocked", 0, 0.0)
    assert guard.failures("10.0.0.7") == 0  # the right PIN resets the count
    assert guard.attempt("10.0.0.7", "0000").retry_after_s == 0.0  # a fresh typo is free


def test_the_right_pin_from_another_address_works_while_one_waits(clock: Clock) -> None:
    guard = PinGuard(PIN, clock)
    for n in range(20):
        verdict = guard.attempt("10.0.0.66", f"{n:04d}x")
        assert verdict.kind == "wrong_pin"
        if n < 19:
            clock.advance(verdict.retry_after_s)
    assert guard.attempt("10.0.0.66", PIN).kind == "pin_slowed"  # it waits 5 min now
    assert guard.attempt("10.0.0.5", PIN).kind == "unlocked"
    assert guard.attempt("10.0.0.66", PIN).kind == "pin_slowed"
    assert guard.failures("10.0.0.66") == 20


def test_a_pin_that_only_starts_like_the_right_one_is_wrong(clock: Clock) -> None:
    guard = PinGuard(PIN, clock)
    for n, typed in enumerate(("471", "47111", "4711 ", " 4711", "4712", "")):
        assert guard.attempt(f"10.0.0.{n}", typed).kind == "wrong_pin"


def test_the_guard_holds_a_bounded_number_of_addresses(clock: Clock) -> None:
    guard = PinGuard(PIN, clock, max_addresses=3)
    for _ in range(5):
        guard.attempt("10.0.0.66", "0000")
        clock.advance(MAX_DELAY_S)
    for n in range(1000):  # a client that makes up addresses
        guard.attempt(f"10.1.{n // 256}.{n % 256}", "0000")
        guard.attempt("10.0.0.66", "0000")  # busy: it is the newest, never evicted
    assert len(guard) == 3
    assert guard.failures("10.0.0.66") >= 5
    assert guard.failures("10.1.0.0") == 0  # long gone


def test_a_guard_must_hold_one_address_at_least() -> None:
    with pytest.raises(ValueError, match="max_addresses 0"):
        PinGuard(PIN, max_addresses=0)


def test_a_claim_gives_its_token_once(clock: Clock) -> None:
    tokens = UnlockTokens(lifetime_s=3600.0, clock=clock)
    claim = tokens.issue()
    redeemed = tokens.redeem(claim)
    assert redeemed is not None
    token, left_s = redeemed
    assert left_s == 3600.0
    assert len(token) >= 40
    assert claim != token
    assert tokens.redeem(claim) is None
    assert tokens.check(token) == "valid"
    assert tokens.check("made-up") == "unknown"


def test_a_claim_left_unused_is_void(clock: Clock) -> None:
    tokens = UnlockTokens(lifetime_s=3600.0, clock=clock)
    claim = tokens.issue()
    clock.advance(CLAIM_LIFETIME_S)
    assert tokens.redeem(claim) is None


def test_a_token_expires_after_its_lifetime_and_is_reported_once(clock: Clock) -> None:
    tokens = UnlockTokens(lifetime_s=12 * 3600.0, clock=clock)
    redeemed = tokens.redeem(tokens.issue())
    assert redeemed is not None
    token = redeemed[0]
    clock.advance(12 * 3600.0 - 1.0)
    assert tokens.check(token) == "valid"
    clock.advance(1.0)
    assert tokens.check(token) == "expired"
    assert tokens.check(token) == "unknown"  # forgotten once reported


def test_revoking_forgets_every_token_and_claim(clock: Clock) -> None:
    tokens = UnlockTokens(clock=clock)
    redeemed = tokens.redeem(tokens.issue())
    claim = tokens.issue()
    assert redeemed is not None
    tokens.revoke_all()
    assert tokens.check(redeemed[0]) == "unknown"
    assert tokens.redeem(claim) is None
    assert len(tokens) == 0


def test_the_oldest_tokens_go_beyond_the_bound(clock: Clock) -> None:
    tokens = UnlockTokens(clock=clock, max_tokens=2)
    first = tokens.issue()
    second, third = tokens.issue(), tokens.issue()
    assert len(tokens) == 2
    assert tokens.redeem(first) is None
    assert tokens.redeem(second) is not None
    assert tokens.redeem(third) is not None


@pytest.mark.parametrize("lifetime_s", [0.0, -1.0, float("nan")])
def test_a_token_lifetime_must_be_positive(lifetime_s: float) -> None:
    with pytest.raises(ValueError, match="must be positive"):
        UnlockTokens(lifetime_s=lifetime_s)
