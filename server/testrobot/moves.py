"""Smooth point-to-point moves of one stage: fifth-order polynomials in time.

Homing moves the robot to its hanging and start poses with them, and stopping takes the
leg from wherever it walks to its rest pose: from any position, rate and acceleration to
a position at rest, with continuous rate and acceleration, so the sliding-mode law's
feedforward (theta_d'' + lambda theta_d', eq. 23) never steps.
Dataflow position: inside the homing and stopping references, before eq. (23).
"""

from __future__ import annotations

MIN_JERK_PEAK = 1.875
"""Peak rate of a rest-to-rest quintic over its mean rate (distance / duration)."""


def move_duration_s(distance: float, peak_rate: float, shortest_s: float) -> float:
    """How long a rest-to-rest quintic over `distance` takes at `peak_rate` at most."""
    return max(shortest_s, MIN_JERK_PEAK * abs(distance) / peak_rate)


class Quintic:
    """From (p0, v0, a0) at t = 0 to (p1, v1, a1) at t = duration_s; afterwards it stays
    at its end (a move to rest holds p1)."""

    __slots__ = ("_c", "_end", "duration_s", "end")

    def __init__(
        self,
        p0: float,
        v0: float,
        a0: float,
        p1: float,
        duration_s: float,
        v1: float = 0.0,
        a1: float = 0.0,
    ) -> None:
        if not duration_s > 0.0:
            raise ValueError(f"duration_s={duration_s!r} must be positive")
        t = duration_s
        h = p1 - p0
        self._c = (
            p0,
            v0,
            0.5 * a0,
            (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t * t) / (2.0 * t**3),
            (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t * t)
            / (2.0 * t**4),
            (12.0 * h - 6.0 * (v1 + v0) * t + (a1 - a0) * t * t) / (2.0 * t**5),
        )
        self.duration_s = duration_s
        self.end = p1
        self._end = (p1, v1, a1)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(position, rate, acceleration) at t_s since the move began."""
        if t_s >= self.duration_s:
            return self._end
        t = max(t_s, 0.0)
        c0, c1, c2, c3, c4, c5 = self._c
        p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
        return p, v, a
