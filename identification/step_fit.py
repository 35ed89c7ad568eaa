"""Current-step responses of a motor: J/c, d/c and M_C/c by output-error minimisation.

Eq. (1) (and (5)) of Zeiss et al. 2020 divided by the torque constant c:

    (J/c) phi'' = i - (d/c) phi' - (M_C/c) sign(phi') - q M / c,

where q M is the load the motor feels (the ankle's spring torque q_P M_P measured from the
spring's deflection; nothing for the Bowden actuator with its cable detached). A current
step fixes J, d and M_C only relative to c, so theta = [J/c, d/c, M_C/c] is fitted and c
comes from the data sheet. Over each 1 ms sample the ODE is linear with the input held,

    w[k+1] = e^(-T d/J) w[k] + (1 - e^(-T d/J)) / (d/c) * u[k],
    u[k] = i[k] - q M[k] / c - (M_C/c) sign(I),

simulated from each step's first measured velocity; theta minimises the squared output
error over all steps at once (eq. 4 with the square) with scipy's least_squares, started
from an equation-error (ARX) estimate. Standard errors: cov = s^2 (J^T J)^-1 at the
solution. Quality: the RMSE over the range of the measured velocity (nrmse).
Dataflow position: after session_cut; its results go to the device file and the figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import lfilter

from identification.errors import IdentificationError
from identification.session_cut import Columns, ExperimentRun

FloatArray = NDArray[np.float64]

MIN_STEPS = 3
"""n > 2 step heights (sec. 3.1): fewer cannot separate d from M_C."""
MIN_TICKS = 10
"""A step shorter than this (cut at once) carries no transient."""
MAX_NRMSE = 0.1
"""A fit worse than this does not describe the motor: its values are not written."""


@dataclass(frozen=True, slots=True)
class StepData:
    """One step's input and measured output, as the fit uses them."""

    index: int
    amplitude_A: float
    t_s: FloatArray
    """Since the step's first tick, one per output (the first is the initial velocity)."""
    velocity_rad_s: FloatArray
    """Measured, the first one the initial condition; one more than the inputs."""
    current_A: FloatArray
    """Commanded, tick by tick."""
    load_A: FloatArray
    """q M / c: the load expressed as the current that balances it."""


@dataclass(frozen=True, slots=True)
class StepFit:
    experiment: str
    theta: tuple[float, float, float]
    """J/c (A s^2/rad), d/c (A s/rad), M_C/c (A)."""
    standard_errors: tuple[float, float, float]
    nrmse: float
    torque_constant_Nm_per_A: float
    """The data sheet's c the values are scaled by."""
    steps: tuple[StepData, ...]
    fitted_rad_s: tuple[FloatArray, ...]
    """The model's velocity of each step, aligned with its measured one."""
    notes: tuple[str, ...] = ()

    def value(self, i: int) -> tuple[float, float]:
        """Parameter i (J, d, M_C) in SI units and its standard error: ratio x c."""
        c = self.torque_constant_Nm_per_A
        return self.theta[i] * c, self.standard_errors[i] * c


def step_data(
    run: ExperimentRun,
    columns: Columns,
    current_A: FloatArray,
    velocity_rad_s: FloatArray,
    load_A: FloatArray,
) -> list[StepData]:
    """Each step's samples: inputs at the ticks of the window, outputs one tick later."""
    if len(run.steps) < MIN_STEPS:
        raise IdentificationError(
            f"{run.name}: {len(run.steps)} steps recorded, at least {MIN_STEPS} are needed"
        )
    data = []
    for window in run.steps:
        window_slice = columns.indices(window, run.name, "step")
        lo, hi = window_slice.start, window_slice.stop
        # the velocity of tick k+1 answers the current of tick k: one output past the window
        if hi < len(columns.seq) and columns.seq[hi] == columns.seq[hi - 1] + 1:
            hi += 1
        if hi - lo - 1 < MIN_TICKS:
            raise IdentificationError(
                f"{run.name}: step {window.index} lasts {hi - lo} ticks, too short to fit"
            )
        amplitude = window.amplitude or float(np.mean(current_A[lo : hi - 1]))
        data.append(
            StepData(
                window.index,
                amplitude,
                columns.t_s[lo:hi] - columns.t_s[lo],
                velocity_rad_s[lo:hi].copy(),
                current_A[lo : hi - 1].copy(),
                load_A[lo : hi - 1].copy(),
            )
        )
    return data


def simulate_step(
    step: StepData, theta: Sequence[float] | FloatArray, period_s: float
) -> FloatArray:
    """The model's velocity of one step from its first measured velocity (exact ZOH)."""
    inertia, viscous, coulomb = theta
    x = period_s * viscous / inertia
    a = math.exp(-x)
    gain = period_s / inertia * (-math.expm1(-x) / x if abs(x) > 1e-12 else 1.0)
    u = step.current_A - step.load_A - coulomb * float(np.sign(step.amplitude_A))
    w0 = float(step.velocity_rad_s[0])
    out = np.empty(len(u) + 1)
    out[0] = w0
    out[1:] = lfilter([gain], [1.0, -a], u, zi=[a * w0])[0]
    return out


def _arx_start(steps: Sequence[StepData], period_s: float) -> tuple[float, float, float] | None:
    """Equation error: w[k+1] = A w[k] + B (i - load) - B M_C/c sign, linear in A, B, B M_C/c."""
    rows = [
        np.column_stack(
            [
                s.velocity_rad_s[:-1],
                s.current_A - s.load_A,
                np.full(len(s.current_A), -float(np.sign(s.amplitude_A))),
            ]
        )
        for s in steps
    ]
    target = np.concatenate([s.velocity_rad_s[1:] for s in steps])
    (A, B, C), *_ = np.linalg.lstsq(np.vstack(rows), target, rcond=None)
    if not (0.0 < A < 1.0 and B > 0.0):
        return None
    viscous = (1.0 - A) / B
    inertia = viscous * period_s / -math.log(A)
    start = (float(inertia), float(viscous), float(C / B))
    return start if all(math.isfinite(v) for v in start) else None


def fit_steps(
    experiment: str,
    steps: Sequence[StepData],
    period_s: float,
    torque_constant_Nm_per_A: float,
    nominal: tuple[float, float, float],
) -> StepFit:
    """theta = [J/c, d/c, M_C/c] of all steps at once; `nominal` starts it if ARX cannot."""
    start = _arx_start(steps, period_s) or nominal
    measured = np.concatenate([s.velocity_rad_s[1:] for s in steps])

    def residuals(theta: FloatArray) -> FloatArray:
        simulated = np.concatenate([simulate_step(s, theta, period_s)[1:] for s in steps])
        return np.asarray(simulated - measured, dtype=np.float64)

    scale = np.abs(np.array(start)) + 1e-3 * np.abs(np.array(nominal))
    try:
        result = least_squares(residuals, np.array(start), x_scale=scale, method="trf")
    except (ValueError, FloatingPointError, ZeroDivisionError) as error:
        raise IdentificationError(f"{experiment}: the fit failed ({error})") from None
    if not result.success or not np.all(np.isfinite(result.x)):
        raise IdentificationError(f"{experiment}: the fit did not converge ({result.message})")
    theta = tuple(float(v) for v in result.x)
    names = ("J/c", "d/c")
    for name, value in zip(names, theta, strict=False):
        if value <= 0.0:
            raise IdentificationError(f"{experiment}: non-physical fit, {name} = {value:.3g}")
    if theta[2] < 0.0:
        raise IdentificationError(f"{experiment}: non-physical fit, M_C/c = {theta[2]:.3g} A")
    errors = _standard_errors(experiment, result.fun, result.jac)
    spread = float(np.ptp(measured))
    nrmse = float(np.sqrt(np.mean(result.fun**2)) / spread) if spread > 0 else math.inf
    if not nrmse <= MAX_NRMSE:
        raise IdentificationError(
            f"{experiment}: the model does not fit the steps (nrmse {nrmse:.3f} > {MAX_NRMSE})"
        )
    return StepFit(
        experiment,
        (theta[0], theta[1], theta[2]),
        errors,
        nrmse,
        torque_constant_Nm_per_A,
        tuple(steps),
        tuple(simulate_step(s, theta, period_s) for s in steps),
    )


def _standard_errors(
    experiment: str, residual: FloatArray, jacobian: FloatArray
) -> tuple[float, float, float]:
    """sqrt of the diagonal of s^2 (J^T J)^-1."""
    dof = len(residual) - jacobian.shape[1]
    try:
        cov = np.linalg.inv(jacobian.T @ jacobian) * float(residual @ residual) / max(dof, 1)
    except np.linalg.LinAlgError:
        raise IdentificationError(
            f"{experiment}: the steps do not determine J, d and M_C (singular Jacobian)"
        ) from None
    se = np.sqrt(np.abs(np.diag(cov)))
    return float(se[0]), float(se[1]), float(se[2])
