"""The console's rolling window of telemetry, and min/max decimation for the screen.

Samples arrive at 1 kHz, in batches; the plots redraw a few times a second with a few
hundred points per series. Decimation keeps each bucket's minimum and maximum (in time
order), so a peak one tick wide still reaches the screen: never an alias, never a
smoothed-away spike. The columns are the fields of the rig type's sample
(contract/rig_types.py), set when the console learns the type; until then the bypass
rig's. Dataflow position: the console, between the bus and the plots.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from contract.rig_types import DEFAULT_RIG_TYPE, sample_fields


class RollingColumns:
    """The newest `capacity` samples of a sample type's fields, thread-safe.

    Every field is a column (a flag as 0 or 1): a rig's plot groups may name any of them.
    """

    def __init__(self, capacity: int = 10_000, fields: tuple[str, ...] | None = None) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._count = 0
        self.fields: tuple[str, ...] = ()
        self.index: dict[str, int] = {}
        self._data = np.full((0, 0), np.nan)
        self.set_fields(sample_fields(DEFAULT_RIG_TYPE) if fields is None else fields)

    def set_fields(self, fields: tuple[str, ...]) -> None:
        """Keep these fields from now on (another rig type's samples); the same: nothing,
        others: the window starts empty."""
        with self._lock:
            if fields == self.fields:
                return
            self._data = np.full((self.capacity, len(fields)), np.nan)
            self._count = 0
            self.fields = fields
            self.index = {name: i for i, name in enumerate(fields)}

    def extend(self, samples: Sequence[object]) -> None:
        """Append samples that have every field of `fields` (a sample of another type
        raises AttributeError and is not kept)."""
        fields = self.fields
        rows = np.array([[getattr(s, f) for f in fields] for s in samples], float)
        rows = rows[-self.capacity :]
        with self._lock:
            if fields != self.fields or len(rows) == 0:
                return  # the fields changed under the batch: it is of the old type
            start = self._count % self.capacity
            first = min(len(rows), self.capacity - start)
            self._data[start : start + first] = rows[:first]
            self._data[: len(rows) - first] = rows[first:]
            self._count += len(rows)

    def clear(self) -> None:
        with self._lock:
            self._data[:] = np.nan
            self._count = 0

    def window(self, duration_s: float) -> NDArray[np.float64]:
        """Rows of the last `duration_s` of tick time, oldest first (a copy)."""
        return self.labelled_window(duration_s)[0]

    def labelled_window(self, duration_s: float) -> tuple[NDArray[np.float64], dict[str, int]]:
        """`window(duration_s)` and the column of each field, read together (the fields
        may change between two reads)."""
        with self._lock:
            index = self.index
            n = min(self._count, self.capacity)
            if n == 0:
                return self._data[:0].copy(), index
            end = self._count % self.capacity
            rows = (
                np.concatenate((self._data[end:], self._data[:end]))
                if n == self.capacity
                else self._data[:n].copy()
            )
        t = rows[:, index["t_s"]]
        selected: NDArray[np.float64] = rows[t >= t[-1] - duration_s]
        return selected, index


def minmax_decimate(
    x: NDArray[np.float64], ys: NDArray[np.float64], buckets: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x and every column of ys reduced to 2 points per bucket: each bucket's min and max.

    ys has one column per series. Each bucket keeps, per series, its minimum and its
    maximum in the order they occurred, at the x of the bucket's first and last sample,
    so the line passes through every extreme. Fewer samples than 2 * buckets pass as
    they are; otherwise the oldest n mod buckets samples are left out so every bucket
    holds the same count. A NaN (a broken reading) is ignored unless a whole bucket is.
    """
    n = len(x)
    if n <= 2 * buckets:
        return x.copy(), ys.copy()
    size = n // buckets
    start = n - size * buckets
    series = ys.shape[1]
    chunks = ys[start:].reshape(buckets, size, series)
    empty = np.all(np.isnan(chunks), axis=1)
    i_min = np.argmin(np.where(np.isnan(chunks), np.inf, chunks), axis=1)
    i_max = np.argmax(np.where(np.isnan(chunks), -np.inf, chunks), axis=1)
    first = np.minimum(i_min, i_max)[:, None, :]
    second = np.maximum(i_min, i_max)[:, None, :]
    out_y = np.concatenate(
        (np.take_along_axis(chunks, first, axis=1), np.take_along_axis(chunks, second, axis=1)),
        axis=1,
    )  # (buckets, 2, series)
    out_y[np.repeat(empty[:, None, :], 2, axis=1)] = np.nan
    xs = x[start:].reshape(buckets, size)
    out_x = np.stack((xs[:, 0], xs[:, -1]), axis=1)
    return out_x.reshape(-1), out_y.reshape(2 * buckets, series)
