"""Loop timing statistics for the status: the last second and everything since start.

Fed with the lateness and compute columns of the telemetry rows as they are published.
Since start is a histogram of 1 us bins up to 100 ms (and one bin beyond), so its
percentiles cost the same after a minute and after a day. Dataflow position: the bus
side, after the telemetry ring.
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np
from numpy.typing import NDArray

from contract.messages import LoopTiming

_BINS = 100_000


class LoopStats:
    def __init__(self, period_s: float, overrun_threshold_s: float) -> None:
        self._window: deque[tuple[NDArray[np.float64], NDArray[np.float64]]] = deque()
        self._window_ticks = round(1.0 / period_s)
        self._overrun_us = overrun_threshold_s * 1e6
        self._lateness_histogram = np.zeros(_BINS + 1, np.int64)
        self._compute_histogram = np.zeros(_BINS + 1, np.int64)
        self._max_lateness_us = 0.0
        self._overruns = 0
        self._lock = threading.Lock()
        """The telemetry pump adds while the status loop reads."""

    def add(self, lateness_ns: NDArray[np.float64], compute_ns: NDArray[np.float64]) -> None:
        with self._lock:
            self._add(lateness_ns * 1e-3, compute_ns * 1e-3)

    def _add(self, lateness_us: NDArray[np.float64], compute_us: NDArray[np.float64]) -> None:
        self._window.append((lateness_us, compute_us))
        while sum(len(a) for a, _ in self._window) - len(self._window[0][0]) >= self._window_ticks:
            self._window.popleft()
        np.add.at(self._lateness_histogram, np.minimum(lateness_us, _BINS).astype(np.int64), 1)
        np.add.at(self._compute_histogram, np.minimum(compute_us, _BINS).astype(np.int64), 1)
        if lateness_us.size:
            self._max_lateness_us = max(self._max_lateness_us, float(lateness_us.max()))
        self._overruns += int(np.count_nonzero(lateness_us > self._overrun_us))

    def last_second(self) -> LoopTiming:
        with self._lock:
            if not self._window:
                return _empty()
            lateness = np.concatenate([a for a, _ in self._window])[-self._window_ticks :]
            compute = np.concatenate([c for _, c in self._window])[-self._window_ticks :]
        return LoopTiming(
            ticks=int(lateness.size),
            lateness_p50_us=float(np.percentile(lateness, 50)),
            lateness_p99_us=float(np.percentile(lateness, 99)),
            lateness_max_us=float(lateness.max()),
            overruns=int(np.count_nonzero(lateness > self._overrun_us)),
            compute_p99_us=float(np.percentile(compute, 99)),
        )

    def since_start(self) -> LoopTiming:
        with self._lock:
            return self._since_start()

    def _since_start(self) -> LoopTiming:
        ticks = int(self._lateness_histogram.sum())
        if not ticks:
            return _empty()
        return LoopTiming(
            ticks=ticks,
            lateness_p50_us=_histogram_percentile(self._lateness_histogram, 50),
            lateness_p99_us=_histogram_percentile(self._lateness_histogram, 99),
            lateness_max_us=self._max_lateness_us,
            overruns=self._overruns,
            compute_p99_us=_histogram_percentile(self._compute_histogram, 99),
        )


def _histogram_percentile(histogram: NDArray[np.int64], percent: float) -> float:
    """The upper edge of the 1 us bin holding the percentile (a bound, never below it)."""
    cumulative = np.cumsum(histogram)
    index = int(np.searchsorted(cumulative, cumulative[-1] * percent / 100.0))
    return float(index + 1)


def _empty() -> LoopTiming:
    return LoopTiming(
        ticks=0,
        lateness_p50_us=0.0,
        lateness_p99_us=0.0,
        lateness_max_us=0.0,
        overruns=0,
        compute_p99_us=0.0,
    )
