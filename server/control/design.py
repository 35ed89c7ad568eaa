"""LQR design of the SEA torque controller of sec. 4 of Zeiss et al. 2020, with python-control.

Given target bandwidths, the weights are chosen (sec. 4.3) so that
- the model-based feedforward loop, eq. (14)-(16), has `feedforward_bandwidth_Hz` (8 Hz):
  Q = diag(q11, q22), R = 1; q22 is raised from zero until the closed loop's damping ratio
  reaches `feedforward_damping_ratio`, q11 sets the bandwidth;
- the PI state-feedback loop, eq. (17)-(21), has `feedback_bandwidth_Hz` (2.5 Hz):
  Q_e = q_e11 diag(1, 0, w_I^2), R_e = 1; q_e11 sets the bandwidth, w_I the share of the
  integrator (q_e33 / q_e11 = w_I^2 has units of 1/s^2, so it means the same for torque
  and force). K_p follows eq. (20).
Bandwidths are measured on the discretised (1 kHz) closed loops that the controller runs:
the feedforward model exactly as implemented, the feedback on the ZOH plant with the
forward-Euler integrator. python-control and scipy are imported only when a design is
computed: importing them takes seconds, and a server that finds its designs in the cache
(server/control/design_cache.py) never needs them. Dataflow position: offline, before
the loop starts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from server.control.sea_model import SeaModel

Matrix = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class DesignTargets:
    """What sec. 4.3 asks of both actuators' controllers."""

    feedforward_bandwidth_Hz: float = 8.0
    feedback_bandwidth_Hz: float = 2.5
    feedforward_damping_ratio: float = 0.75
    integral_weight_rad_s: float = 10.0
    period_s: float = 0.001
    feedforward_current_fraction: float = 0.75
    """i_FF,sat of eq. (15) as a fraction of the maximum current."""
    antiwindup_time_constant_s: float = 0.01
    """T_aw of eq. (22)."""


@dataclass(frozen=True, slots=True)
class SeaDesign:
    """Gains and discrete matrices of one actuator's controller, and what they achieve."""

    model: SeaModel
    period_s: float
    feedforward_gain: tuple[float, float]
    """k_FF^T of eq. (14), on x_FF = [M_FF, phi'_FF]."""
    prefilter: float
    """f of eq. (14): zero steady-state error of the discrete feedforward loop."""
    feedforward_transition: tuple[tuple[float, float], tuple[float, float]]
    """ZOH transition of eq. (16) over one tick, on [phi_FF, phi'_FF]."""
    feedforward_input_current: tuple[float, float]
    feedforward_input_load: tuple[float, float]
    feedforward_current_limit_A: float
    feedback_gain: tuple[float, float, float]
    """k_e^T of eq. (19)/(21) on x_e = [M, phi', x_I]."""
    proportional_gain: float
    """K_p of eq. (20)."""
    antiwindup_time_constant_s: float
    current_limit_A: float
    feedforward_weights: tuple[float, float]
    feedback_weights: tuple[float, float, float]
    feedforward_bandwidth_Hz: float
    feedback_bandwidth_Hz: float
    feedforward_poles_Hz: tuple[complex, ...]
    feedback_poles_Hz: tuple[complex, ...]
    feedforward_group_delay_s: float
    """Low-frequency delay of M_FF behind M_des, which the reference preview may offset."""

    @property
    def integral_gain(self) -> float:
        """K_i of eq. (19)."""
        return self.feedback_gain[2]

    def to_dict(self) -> dict[str, object]:
        def poles(values: tuple[complex, ...]) -> list[list[float]]:
            return [[round(p.real, 4), round(p.imag, 4)] for p in values]

        return {
            "model": {
                "inertia": self.model.inertia,
                "damping": self.model.damping,
                "current_gain_per_A": self.model.current_gain,
                "stiffness": self.model.stiffness,
                "output_unit": self.model.output_unit,
                "current_limit_A": self.model.current_limit_A,
            },
            "period_s": self.period_s,
            "feedforward_gain": list(self.feedforward_gain),
            "prefilter": self.prefilter,
            "feedforward_current_limit_A": self.feedforward_current_limit_A,
            "feedback_gain": list(self.feedback_gain),
            "proportional_gain": self.proportional_gain,
            "integral_gain": self.integral_gain,
            "antiwindup_time_constant_s": self.antiwindup_time_constant_s,
            "feedforward_weights": list(self.feedforward_weights),
            "feedback_weights": list(self.feedback_weights),
            "feedforward_bandwidth_Hz": self.feedforward_bandwidth_Hz,
            "feedback_bandwidth_Hz": self.feedback_bandwidth_Hz,
            "feedforward_poles_Hz": poles(self.feedforward_poles_Hz),
            "feedback_poles_Hz": poles(self.feedback_poles_Hz),
            "feedforward_group_delay_s": self.feedforward_group_delay_s,
        }


def zoh(A: Matrix, B: Matrix, period_s: float) -> tuple[Matrix, Matrix]:
    """Exact zero-order-hold discretisation of x' = A x + B u."""
    from scipy.linalg import expm  # noqa: PLC0415 (seconds to import; only when designing)

    n, m = A.shape[0], B.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    e = expm(block * period_s)
    return e[:n, :n], e[:n, n:]


def frequency_gain(Ad: Matrix, Bd: Matrix, Cd: Matrix, period_s: float, f_Hz: float) -> complex:
    """H(e^{j w T}) of a discrete SISO system."""
    z = np.exp(1j * 2.0 * math.pi * f_Hz * period_s)
    n = Ad.shape[0]
    return complex((Cd @ np.linalg.solve(z * np.eye(n) - Ad, Bd))[0, 0])


def bandwidth_Hz(Ad: Matrix, Bd: Matrix, Cd: Matrix, period_s: float) -> float:
    """First frequency where |H| falls 3 dB below its DC gain."""
    from scipy.optimize import brentq  # noqa: PLC0415 (seconds to import; only when designing)

    level = abs(frequency_gain(Ad, Bd, Cd, period_s, 0.0)) / math.sqrt(2.0)
    nyquist = 0.5 / period_s
    grid = np.geomspace(1e-2, 0.99 * nyquist, 400)
    z = np.exp(1j * 2.0 * math.pi * grid * period_s)
    n = Ad.shape[0]
    resolvent = z[:, None, None] * np.eye(n)[None, :, :] - Ad[None, :, :]
    gains = np.abs((Cd[None, :, :] @ np.linalg.solve(resolvent, Bd[None, :, :]))[:, 0, 0])
    below = np.nonzero(gains < level)[0]
    if below.size == 0:
        return nyquist
    i = int(below[0])
    if i == 0:
        return float(grid[0])

    def excess(f: float) -> float:
        return abs(frequency_gain(Ad, Bd, Cd, period_s, f)) - level

    return float(brentq(excess, float(grid[i - 1]), float(grid[i]), xtol=1e-10))


def _solve_log(fn: Callable[[float], float], target: float, lo: float, hi: float) -> float:
    """The smallest x in [lo, hi] (log-spaced scan, then bisection) with fn(x) = target."""
    from scipy.optimize import brentq  # noqa: PLC0415 (seconds to import; only when designing)

    xs = np.geomspace(lo, hi, 37)
    values = [fn(float(x)) - target for x in xs]
    for i in range(len(xs) - 1):
        if values[i] == 0.0:
            return float(xs[i])
        if values[i] * values[i + 1] < 0.0:
            root = brentq(
                lambda u: fn(math.exp(u)) - target,
                math.log(xs[i]),
                math.log(xs[i + 1]),
                xtol=1e-12,
            )
            return math.exp(float(root))
    raise ValueError(f"no weight in [{lo:g}, {hi:g}] reaches {target:g}")


def _lqr_gain(A: Matrix, B: Matrix, Q: Matrix) -> tuple[Matrix, NDArray[np.complex128]]:
    """State feedback u = k^T x (the paper's sign; python-control returns u = -K x)."""
    import control  # noqa: PLC0415 (seconds to import: scipy.signal, matplotlib)

    K, _, poles = control.lqr(A, B, Q, np.eye(1))
    return -np.asarray(K, dtype=np.float64), np.asarray(poles, dtype=np.complex128)


def _min_damping(poles: NDArray[np.complex128]) -> float:
    return float(min(-p.real / abs(p) for p in poles))


def _feedforward_loop(
    model: SeaModel, gain: Matrix, period_s: float
) -> tuple[Matrix, Matrix, Matrix, float]:
    """The discrete feedforward model of eq. (16) under the feedback of eq. (14)."""
    A, b_i, _ = model.position_state_space()
    Phi, Gamma = zoh(A, b_i, period_s)
    to_output_states = np.diag([model.stiffness, 1.0])  # [phi, phi'] -> [M, phi'] (phi_L = 0)
    closed = Phi + Gamma @ gain @ to_output_states
    out = np.array([[model.stiffness, 0.0]])
    dc = float((out @ np.linalg.solve(np.eye(2) - closed, Gamma))[0, 0])
    prefilter = 1.0 / dc
    return closed, Gamma * prefilter, out, prefilter


def _feedback_loop(model: SeaModel, gain: Matrix, period_s: float) -> tuple[Matrix, Matrix, Matrix]:
    """The discrete PI state-feedback loop of eq. (18)-(19): M_FF -> M."""
    A, b, _ = model.state_space()
    Phi, Gamma = zoh(A, b, period_s)
    kp = proportional_gain(model)
    closed = np.zeros((3, 3))
    closed[:2, :2] = Phi + Gamma @ gain[:, :2]
    closed[:2, 2:] = Gamma @ gain[:, 2:]
    closed[2, 0] = -period_s
    closed[2, 2] = 1.0
    inp = np.vstack([Gamma * kp, [[period_s]]])
    out = np.array([[1.0, 0.0, 0.0]])
    return closed, inp, out


def proportional_gain(model: SeaModel) -> float:
    """K_p = -(c^T A^-1 b)^-1, eq. (20)."""
    A, b, cT = model.state_space()
    return float(-1.0 / (cT @ np.linalg.solve(A, b))[0, 0])


def _design_feedforward(
    model: SeaModel, t: DesignTargets
) -> tuple[Matrix, float, float, float, NDArray[np.complex128]]:
    A, b, _ = model.state_space()

    def damped_gain(q11: float) -> tuple[Matrix, NDArray[np.complex128], float]:
        def damping(q22: float) -> float:
            return _min_damping(_lqr_gain(A, b, np.diag([q11, q22]))[1])

        if damping(0.0) >= t.feedforward_damping_ratio:
            q22 = 0.0
        else:
            q22 = _solve_log(damping, t.feedforward_damping_ratio, 1e-9, 1e9)
        gain, poles = _lqr_gain(A, b, np.diag([q11, q22]))
        return gain, poles, q22

    def bandwidth(q11: float) -> float:
        gain, _, _ = damped_gain(q11)
        return bandwidth_Hz(*_feedforward_loop(model, gain, t.period_s)[:3], t.period_s)

    q11 = _solve_log(bandwidth, t.feedforward_bandwidth_Hz, 1e-12, 1e8)
    gain, poles, q22 = damped_gain(q11)
    return gain, q11, q22, bandwidth(q11), poles


def _design_feedback(
    model: SeaModel, t: DesignTargets
) -> tuple[Matrix, float, float, NDArray[np.complex128]]:
    A, b, _ = model.state_space()
    Ae = np.zeros((3, 3))
    Ae[:2, :2] = A
    Ae[2, 0] = -1.0
    be = np.vstack([b, [[0.0]]])
    w2 = t.integral_weight_rad_s**2

    def bandwidth(q: float) -> float:
        gain, _ = _lqr_gain(Ae, be, np.diag([q, 0.0, q * w2]))
        return bandwidth_Hz(*_feedback_loop(model, gain, t.period_s), t.period_s)

    q = _solve_log(bandwidth, t.feedback_bandwidth_Hz, 1e-12, 1e8)
    gain, poles = _lqr_gain(Ae, be, np.diag([q, 0.0, q * w2]))
    return gain, q, bandwidth(q), poles


def _group_delay_s(Ad: Matrix, Bd: Matrix, Cd: Matrix, period_s: float) -> float:
    f = 0.2  # well below the bandwidth: the delay of the slow gait content
    phase = np.angle(frequency_gain(Ad, Bd, Cd, period_s, f))
    return float(-phase / (2.0 * math.pi * f))


@functools.lru_cache(maxsize=32)
def design_sea_controller(model: SeaModel, targets: DesignTargets | None = None) -> SeaDesign:
    """Feedforward and PI state feedback for one actuator, eq. (14)-(22)."""
    t = targets or DesignTargets()
    ff_gain, q11, q22, ff_bw, ff_poles = _design_feedforward(model, t)
    fb_gain, qe, fb_bw, fb_poles = _design_feedback(model, t)
    closed, inp, out, prefilter = _feedforward_loop(model, ff_gain, t.period_s)
    A, b_i, b_L = model.position_state_space()
    Phi, Gamma_i = zoh(A, b_i, t.period_s)
    _, Gamma_L = zoh(A, b_L, t.period_s)
    two_pi = 2.0 * math.pi
    return SeaDesign(
        model=model,
        period_s=t.period_s,
        feedforward_gain=(float(ff_gain[0, 0]), float(ff_gain[0, 1])),
        prefilter=prefilter,
        feedforward_transition=(
            (float(Phi[0, 0]), float(Phi[0, 1])),
            (float(Phi[1, 0]), float(Phi[1, 1])),
        ),
        feedforward_input_current=(float(Gamma_i[0, 0]), float(Gamma_i[1, 0])),
        feedforward_input_load=(float(Gamma_L[0, 0]), float(Gamma_L[1, 0])),
        feedforward_current_limit_A=t.feedforward_current_fraction * model.current_limit_A,
        feedback_gain=(float(fb_gain[0, 0]), float(fb_gain[0, 1]), float(fb_gain[0, 2])),
        proportional_gain=proportional_gain(model),
        antiwindup_time_constant_s=t.antiwindup_time_constant_s,
        current_limit_A=model.current_limit_A,
        feedforward_weights=(q11, q22),
        feedback_weights=(qe, 0.0, qe * t.integral_weight_rad_s**2),
        feedforward_bandwidth_Hz=ff_bw,
        feedback_bandwidth_Hz=fb_bw,
        feedforward_poles_Hz=tuple(complex(p) / two_pi for p in ff_poles),
        feedback_poles_Hz=tuple(complex(p) / two_pi for p in fb_poles),
        feedforward_group_delay_s=_group_delay_s(closed, inp, out, t.period_s),
    )
