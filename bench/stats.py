"""Summaries of repeated measurements: tail percentiles of many, the spread of a few."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Percentiles:
    """Distribution of per-call durations, in microseconds."""

    count: int
    mean_us: float
    p50_us: float
    p99_us: float
    p999_us: float
    max_us: float
    limit_us: float
    over_limit: int
    """Calls that took longer than `limit_us`."""

    @classmethod
    def of_ns(cls, durations_ns: Sequence[int], limit_ns: int = 1_000_000) -> Percentiles:
        """Percentiles are observed values (inverted CDF), not interpolated between them.

        The default limit is the control period of 1 ms.
        """
        values = np.asarray(durations_ns, dtype=np.int64)
        if values.size == 0:
            raise ValueError("no durations to summarise")
        p50, p99, p999 = np.percentile(values, [50.0, 99.0, 99.9], method="inverted_cdf")
        return cls(
            count=int(values.size),
            mean_us=float(values.mean()) / 1e3,
            p50_us=float(p50) / 1e3,
            p99_us=float(p99) / 1e3,
            p999_us=float(p999) / 1e3,
            max_us=float(values.max()) / 1e3,
            limit_us=limit_ns / 1e3,
            over_limit=int(np.count_nonzero(values > limit_ns)),
        )


@dataclass(frozen=True, slots=True)
class Spread:
    """Median, minimum and maximum of a few repetitions."""

    median: float
    low: float
    high: float
    repetitions: int

    @classmethod
    def of(cls, values: Sequence[float]) -> Spread:
        if not values:
            raise ValueError("no values to summarise")
        return cls(statistics.median(values), min(values), max(values), len(values))
