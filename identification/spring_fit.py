"""The Bowden cable's quadratic spring, eq. (7) of Zeiss et al. 2020, from force triangles.

A force cascade tracks triangular references with the knee straight (part 1) and bent
(part 2) while the prosthesis holds zero torque (sec. 3.2, Fig. 5). The deflection
dx_B = q_B phi_B - x_L, x_L = r_knee theta_knee - r_ankle alpha, is known only up to an
offset per part (the encoder's zero and the cable's slack), so with the measured
s = q_B phi_B - x_L the fit is

    F_B = a dx^2 + b dx,   dx = s - x0_p,

over the taut samples (F_B > TAUT_N), theta = [a, b, x0_1, ..., x0_n] by nonlinear least
squares (analytic Jacobian), standard errors from cov = s^2 (J^T J)^-1. a and b are
absolute: the load cell and the encoder are calibrated. The loading/unloading hysteresis
is the force by which loading (dF_ref/dt > 0) lies above unloading at equal deflection.
Dataflow position: after session_cut; its results go to the device file and the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from drivers.params.bowden_actuator import BowdenActuatorParams
from identification.errors import IdentificationError
from identification.session_cut import Columns, ExperimentRun

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

TAUT_N = 5.0
"""Above this the cable is taut: the load cell's noise (1.5 N) stays below it."""
MIN_SAMPLES_PER_PART = 100
MIN_FORCE_RANGE_N = 50.0
"""Triangles lower than this cannot tell the quadratic term from the linear one."""
MAX_NRMSE = 0.1
HYSTERESIS_BINS = 10
MIN_BIN_SAMPLES = 10


@dataclass(frozen=True, slots=True)
class Hysteresis:
    mean_gap_N: float
    """Mean loading residual minus mean unloading residual."""
    max_gap_N: float
    """The largest such gap of the deflection bins that hold both directions."""


@dataclass(frozen=True, slots=True)
class SpringData:
    """The taut samples of the experiment."""

    s_m: FloatArray
    """q_B phi_B - x_L measured: the deflection plus its part's offset."""
    force_N: FloatArray
    part: IntArray
    """Index into `parts` of each sample."""
    direction: IntArray
    """+1 loading, -1 unloading, 0 reference held (sign of d F_ref/dt)."""
    parts: tuple[int, ...]
    labels: tuple[str, ...]
    """The pose of each part, from its event."""


@dataclass(frozen=True, slots=True)
class SpringFit:
    a_N_per_m2: float
    b_N_per_m: float
    a_se: float
    b_se: float
    offsets_m: tuple[float, ...]
    """x0 of each part."""
    offsets_se: tuple[float, ...]
    nrmse: float
    data: SpringData
    hysteresis: Hysteresis | None
    part_hysteresis: tuple[Hysteresis | None, ...]

    def deflection_m(self) -> FloatArray:
        offsets = np.asarray(self.offsets_m, dtype=np.float64)
        return np.asarray(self.data.s_m - offsets[self.data.part], dtype=np.float64)

    def force_N(self, deflection_m: FloatArray) -> FloatArray:
        return (self.a_N_per_m2 * deflection_m + self.b_N_per_m) * deflection_m


def spring_data(run: ExperimentRun, columns: Columns, bowden: BowdenActuatorParams) -> SpringData:
    """The taut samples of the steps (the triangles), or of the parts if there are no steps."""
    windows = run.steps or run.parts
    if not windows:
        raise IdentificationError(f"{run.name}: no parts and no steps recorded")
    labels = {p.part: p.label for p in run.parts}
    s = (
        bowden.gear_ratio_m_per_rad * columns.bowden_angle_rad
        - bowden.knee_lever_arm_m * columns.knee_rad
        + bowden.ankle_lever_arm_m * columns.alpha_rad
    )
    rate = np.gradient(columns.bowden_force_des_N) if len(columns.seq) > 1 else np.zeros(1)
    chosen: dict[int, list[IntArray]] = {}
    for window in windows:
        span = columns.indices(window, run.name, "step" if run.steps else "part")
        index = np.arange(span.start, span.stop, dtype=np.int64)
        taut = index[columns.bowden_force_N[span] > TAUT_N]
        chosen.setdefault(window.part, []).append(taut)
    parts = tuple(sorted(chosen))
    picks = [np.concatenate(chosen[p]) for p in parts]
    for p, pick in zip(parts, picks, strict=True):
        if len(pick) < MIN_SAMPLES_PER_PART:
            raise IdentificationError(
                f"{run.name}: part {p} has {len(pick)} taut samples "
                f"(F_B > {TAUT_N:g} N), at least {MIN_SAMPLES_PER_PART} are needed"
            )
    every = np.concatenate(picks)
    return SpringData(
        s[every],
        columns.bowden_force_N[every],
        np.concatenate([np.full(len(pick), i, np.int64) for i, pick in enumerate(picks)]),
        np.sign(rate[every]).astype(np.int64),
        parts,
        tuple(labels.get(p, f"part {p}") for p in parts),
    )


def fit_spring(experiment: str, data: SpringData, nominal: BowdenActuatorParams) -> SpringFit:
    """[a, b, x0_1..x0_n], started from the nominal spring's deflection of each force."""
    F = data.force_N
    if float(np.max(F)) - TAUT_N < MIN_FORCE_RANGE_N:
        raise IdentificationError(
            f"{experiment}: the cable force reached only {np.max(F):.1f} N, "
            f"a range of {MIN_FORCE_RANGE_N:g} N above {TAUT_N:g} N is needed"
        )
    a0, b0 = nominal.stiffness_quadratic_N_per_m2, nominal.stiffness_linear_N_per_m
    dx0 = (np.sqrt(b0 * b0 + 4.0 * a0 * F) - b0) / (2.0 * a0)
    n = len(data.parts)
    x0 = [float(np.median((data.s_m - dx0)[data.part == i])) for i in range(n)]
    one_hot = np.eye(n)[data.part]

    def residuals(theta: FloatArray) -> FloatArray:
        dx = data.s_m - theta[2:][data.part]
        return np.asarray((theta[0] * dx + theta[1]) * dx - F, dtype=np.float64)

    def jacobian(theta: FloatArray) -> FloatArray:
        dx = data.s_m - theta[2:][data.part]
        slope = 2.0 * theta[0] * dx + theta[1]
        return np.column_stack([dx * dx, dx, -slope[:, None] * one_hot])

    start = np.array([a0, b0, *x0])
    scale = np.array([a0, b0, *([1e-3] * n)])
    result = least_squares(residuals, start, jac=jacobian, x_scale=scale, method="trf")
    if not result.success or not np.all(np.isfinite(result.x)):
        raise IdentificationError(f"{experiment}: the fit did not converge ({result.message})")
    a, b = float(result.x[0]), float(result.x[1])
    if b <= 0.0 or b * b + 4.0 * a * float(np.max(F)) <= 0.0:
        raise IdentificationError(
            f"{experiment}: non-physical spring, a = {a:.4g} N/m^2, b = {b:.4g} N/m"
        )
    J = result.jac
    dof = max(len(F) - len(result.x), 1)
    try:
        cov = np.linalg.inv(J.T @ J) * float(result.fun @ result.fun) / dof
    except np.linalg.LinAlgError:
        raise IdentificationError(
            f"{experiment}: the triangles do not determine a, b and the offsets"
        ) from None
    se = np.sqrt(np.abs(np.diag(cov)))
    nrmse = float(np.sqrt(np.mean(result.fun**2)) / np.ptp(F))
    if not nrmse <= MAX_NRMSE:
        raise IdentificationError(
            f"{experiment}: the quadratic spring does not fit (nrmse {nrmse:.3f} > {MAX_NRMSE})"
        )
    dx = data.s_m - result.x[2:][data.part]
    residual = F - (a * dx + b) * dx
    return SpringFit(
        a,
        b,
        float(se[0]),
        float(se[1]),
        tuple(float(v) for v in result.x[2:]),
        tuple(float(v) for v in se[2:]),
        nrmse,
        data,
        hysteresis(dx, residual, data.direction),
        tuple(
            hysteresis(dx[data.part == i], residual[data.part == i], data.direction[data.part == i])
            for i in range(n)
        ),
    )


def hysteresis(dx: FloatArray, residual: FloatArray, direction: IntArray) -> Hysteresis | None:
    """Loading minus unloading force at equal deflection; None without both directions."""
    up, down = direction > 0, direction < 0
    if not (np.any(up) and np.any(down)):
        return None
    mean_gap = float(np.mean(residual[up]) - np.mean(residual[down]))
    edges = np.linspace(float(np.min(dx)), float(np.max(dx)), HYSTERESIS_BINS + 1)
    bins = np.clip(np.digitize(dx, edges) - 1, 0, HYSTERESIS_BINS - 1)
    max_gap = math.nan
    for k in range(HYSTERESIS_BINS):
        rising, falling = residual[up & (bins == k)], residual[down & (bins == k)]
        if min(len(rising), len(falling)) >= MIN_BIN_SAMPLES:
            gap = float(np.mean(rising) - np.mean(falling))
            if math.isnan(max_gap) or abs(gap) > abs(max_gap):
                max_gap = gap
    return Hysteresis(mean_gap, mean_gap if math.isnan(max_gap) else max_gap)
