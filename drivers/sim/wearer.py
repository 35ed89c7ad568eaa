"""The simulated wearer: gait kinematics and the load the person puts on the prosthesis.

The person's thigh and knee follow normative kinematics over the true gait phase; the
shank angle (thigh minus knee) gives what the shank gyroscope sees. In stance the person
loads the prosthesis with a fraction of the normative ankle moment. The wearer is told
its gait curves (injected: this package imports nothing of the project) and advances its
true gait phase with a seeded stride-to-stride variation of the stride time. Asked to
(`hold`), it stands still in the reference pose of a calibration instead, its phase
held, and walks on from there when released.
Dataflow position: the world behind the simulated devices.
"""

from __future__ import annotations

import random

import numpy as np
from numpy.typing import NDArray

from drivers.interfaces import WearerGait
from drivers.sim.wearer_params import WearerParams

__all__ = ["SimulatedWearer", "WearerGait"]


_CHANNELS = (
    "thigh_angle_rad",
    "thigh_angle_rad_per_phase",
    "thigh_angle_rad_per_phase2",
    "knee_angle_rad",
    "knee_angle_rad_per_phase",
    "knee_angle_rad_per_phase2",
    "ankle_angle_rad",
    "ankle_angle_rad_per_phase",
    "ankle_moment_Nm_per_kg",
)


class _GaitTable:
    """The gait's channels as plain-float rows, for cheap per-tick interpolation."""

    __slots__ = ("mean_stride_time_s", "rows", "samples", "toe_off_phase")

    def __init__(self, gait: WearerGait) -> None:
        columns = [np.asarray(getattr(gait, name), dtype=np.float64) for name in _CHANNELS]
        samples = len(columns[0])
        if samples < 100 or any(len(c) != samples for c in columns):
            raise ValueError("wearer gait channels must share one phase grid of >= 100 samples")
        rows: list[list[float]] = np.stack(columns, axis=1).tolist()
        rows.append(rows[0])  # periodic: the sample at phase 1 is the one at phase 0
        self.rows = rows
        self.samples = samples
        self.mean_stride_time_s = float(gait.stride_time_s)
        self.toe_off_phase = _unloaded_phase(columns[_CHANNELS.index("ankle_moment_Nm_per_kg")])


def _unloaded_phase(moment: NDArray[np.float64]) -> float:
    """Toe-off: where the normative ankle moment has fallen to 3 % of its peak.

    The foot can carry no moment in the air, so the wearer lifts it where the moment it
    walks by ends (about 0.65 of the stride; 1-2 % later than the overground toe-off of
    other data sets).
    """
    peak = int(np.argmax(moment))
    below = np.nonzero(moment[peak:] < 0.03 * moment[peak])[0]
    index = peak + int(below[0]) if below.size else len(moment) - 1
    return index / len(moment)


class SimulatedWearer:
    """Advances the true gait phase and exposes the kinematics of this instant."""

    __slots__ = (
        "_next_table",
        "_rng",
        "_table",
        "ankle_angle_kin_rad",
        "ankle_velocity_kin_rad_s",
        "holding",
        "knee_angle_rad",
        "knee_velocity_rad_s",
        "load_moment_Nm",
        "params",
        "phase",
        "shank_acceleration_rad_s2",
        "shank_angle_rad",
        "shank_velocity_rad_s",
        "stance",
        "stride_time_s",
        "strides_completed",
        "thigh_acceleration_rad_s2",
        "thigh_angle_rad",
        "thigh_velocity_rad_s",
        "time_s",
    )

    def __init__(self, params: WearerParams, gait: WearerGait, seed: int) -> None:
        self.params = params
        self._rng = random.Random(seed)
        self._table = _GaitTable(gait)
        self._next_table: _GaitTable | None = None
        self.time_s = 0.0
        self.phase = 0.0
        self.strides_completed = 0
        self.stride_time_s = self._draw_stride_time()
        self.stance = True
        self.thigh_angle_rad = 0.0
        self.thigh_velocity_rad_s = 0.0
        self.thigh_acceleration_rad_s2 = 0.0
        self.knee_angle_rad = 0.0
        self.knee_velocity_rad_s = 0.0
        self.shank_angle_rad = 0.0
        self.shank_velocity_rad_s = 0.0
        self.shank_acceleration_rad_s2 = 0.0
        self.ankle_angle_kin_rad = 0.0
        self.ankle_velocity_kin_rad_s = 0.0
        self.load_moment_Nm = 0.0
        self.holding = False
        """Standing still in the reference pose (`hold`)."""
        self._evaluate()

    def hold(self, hold: bool) -> None:
        """Stand still with the knee extended, the shank vertical and the foot neutral on
        the ground carrying no weight (True); walk on from the held phase (False)."""
        if hold:
            self.stand(0.0, foot_on_ground=True)
        else:
            self.holding = False
            self._evaluate()

    def stand(self, knee_angle_rad: float, *, foot_on_ground: bool) -> None:
        """Stand still, the shank vertical and the knee flexed by `knee_angle_rad` (the
        thigh inclined as much), the foot neutral on the ground carrying no weight or
        held off it, free to move; the phase is held until `hold(False)`."""
        self.holding = True
        for name in (
            "thigh_angle_rad",
            "thigh_velocity_rad_s",
            "thigh_acceleration_rad_s2",
            "knee_angle_rad",
            "knee_velocity_rad_s",
            "shank_angle_rad",
            "shank_velocity_rad_s",
            "shank_acceleration_rad_s2",
            "ankle_angle_kin_rad",
            "ankle_velocity_kin_rad_s",
            "load_moment_Nm",
        ):
            setattr(self, name, 0.0)
        self.knee_angle_rad = knee_angle_rad
        self.thigh_angle_rad = knee_angle_rad
        self.stance = foot_on_ground

    def change_gait(self, gait: WearerGait) -> None:
        """Walk a new gait (e.g. another treadmill speed) from the next heel strike on."""
        self._next_table = _GaitTable(gait)

    @property
    def toe_off_phase(self) -> float:
        return self._table.toe_off_phase

    def advance(self, dt_s: float) -> bool:
        """Move time on by dt_s; returns True when a heel strike happened in this step."""
        self.time_s += dt_s
        if self.holding:
            return False
        self.phase += dt_s / self.stride_time_s
        heel_strike = self.phase >= 1.0
        if heel_strike:
            self.phase -= 1.0
            self.strides_completed += 1
            if self._next_table is not None:
                self._table, self._next_table = self._next_table, None
            self.stride_time_s = self._draw_stride_time()
        self._evaluate()
        return heel_strike

    def _draw_stride_time(self) -> float:
        cv = self.params.stride_time_cv
        factor = 1.0 + cv * max(-3.0, min(3.0, self._rng.gauss(0.0, 1.0)))
        return self._table.mean_stride_time_s * factor

    def _evaluate(self) -> None:
        table = self._table
        position = self.phase * table.samples
        index = int(position)
        if index >= table.samples:
            index = table.samples - 1
        frac = position - index
        low = table.rows[index]
        high = table.rows[index + 1]
        v = [a + frac * (b - a) for a, b in zip(low, high, strict=True)]
        rate = 1.0 / self.stride_time_s
        rate2 = rate * rate
        self.thigh_angle_rad = v[0]
        self.thigh_velocity_rad_s = v[1] * rate
        self.thigh_acceleration_rad_s2 = v[2] * rate2
        self.knee_angle_rad = v[3]
        self.knee_velocity_rad_s = v[4] * rate
        knee_acceleration = v[5] * rate2
        # Shank segment angle = thigh - knee (distal end anterior positive).
        self.shank_angle_rad = v[0] - v[3]
        self.shank_velocity_rad_s = self.thigh_velocity_rad_s - self.knee_velocity_rad_s
        self.shank_acceleration_rad_s2 = self.thigh_acceleration_rad_s2 - knee_acceleration
        self.ankle_angle_kin_rad = v[6]
        self.ankle_velocity_kin_rad_s = v[7] * rate
        self.stance = self.phase < table.toe_off_phase
        p = self.params
        self.load_moment_Nm = p.loading_factor * p.user_mass_kg * v[8] if self.stance else 0.0
