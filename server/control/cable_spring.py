"""The Bowden cable's quadratic spring, seen by the torque controller as the linear one.

The controller's design uses the stiffness linearised at F_0 = 100 N, eq. (10), but the
cable's stiffness grows with force, eq. (7): 5400 N/m slack, 8875 N/m at 100 N and
26000 N/m at 1300 N, so a fixed linear design is three times too soft at push-off
(an extension of the paper, docs/control.md). The controller therefore works on the
deflection, expressed as the force the design's linear spring would make:
y = k_0 dx(F), dx(F) the inverse of eq. (7). In y the spring is exactly the model's; the
force the motor actually feels differs from y by F - y, which the controller adds as the
current (F - y) / c. Allocation-light: plain floats, one square root per call.
Dataflow position: `step controllers`, around the Bowden torque controller.
"""

from __future__ import annotations

import math

from drivers.interfaces import BowdenActuatorParams
from server.control.sea_model import SeaModel


class CableSpringLinearisation:
    """F <-> y = k_0 dx(F) for the model's stiffness k_0."""

    __slots__ = ("_a", "_b", "_current_gain", "_k0")

    def __init__(self, params: BowdenActuatorParams, model: SeaModel) -> None:
        self._a = params.stiffness_quadratic_N_per_m2
        self._b = params.stiffness_linear_N_per_m
        self._k0 = model.stiffness
        self._current_gain = model.current_gain

    def linear_force_N(self, force_N: float) -> float:
        """y = k_0 dx(F); below zero (a slack cable's sensor noise) with the slope at 0."""
        a, b = self._a, self._b
        if force_N <= 0.0:
            return self._k0 * force_N / b
        deflection_m = 2.0 * force_N / (b + math.sqrt(b * b + 4.0 * a * force_N))
        return self._k0 * deflection_m

    def bias_current_A(self, force_N: float, linear_force_N: float) -> float:
        """(F - y) / c: the current for the part of the load force the model does not see."""
        return (force_N - linear_force_N) / self._current_gain
