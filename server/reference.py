"""Reference ankle torque from normative gait, eq. (24) of Zeiss et al. 2020.

M_ref = M_H(t_g) + k_A (alpha - alpha_H(t_g)) with alpha dorsiflexion positive: a spring of
stiffness k_A = m_user * k_A,norm about the normative angle, on top of the normative moment
(docs/conventions.md explains the sign against the paper's). The normative curves are
tables over gait phase for one gait speed; swapping them (a new speed or a lab's own CSV)
is one attribute assignment, done off the tick path.

Preview (an extension of the paper, docs/control.md): the torque controllers' feedforward
loop follows its input with a known delay (about 28 ms for 8 Hz). The generator also
gives a command evaluated `preview_s` ahead: the normative part from the curves at the
phase `preview_s` later, the user's angle extrapolated with its measured velocity. The
delivered torque then lines up with M_ref of now. preview_s = 0 gives the paper's
command exactly.
Dataflow position: `step controllers`, after the phase estimate.
"""

from __future__ import annotations

import math

from server.normative import AnkleReferenceCurves


class ReferenceTable:
    """alpha_H and M_H/m as plain floats, periodic over phase, for per-tick lookup."""

    __slots__ = (
        "angle_rad",
        "handover_end_phase",
        "handover_start_phase",
        "moment_Nm_per_kg",
        "samples",
        "source",
        "swing_start_phase",
    )

    def __init__(self, curves: AnkleReferenceCurves) -> None:
        angle = [float(x) for x in curves.ankle_angle_rad]
        moment = [float(x) for x in curves.ankle_moment_Nm_per_kg]
        if len(angle) != len(moment) or len(angle) < 20:
            raise ValueError("reference curves need one phase grid of at least 20 samples")
        if not all(math.isfinite(x) for x in angle + moment):
            raise ValueError(f"reference curves from {curves.source} contain non-finite values")
        self.samples = len(angle)
        self.angle_rad = [*angle, angle[0]]
        self.moment_Nm_per_kg = [*moment, moment[0]]
        self.source = curves.source
        self.swing_start_phase = falling_phase(moment, UNLOADED_FRACTION)
        self.handover_start_phase = falling_phase(moment, HANDOVER_START_FRACTION)
        self.handover_end_phase = falling_phase(moment, HANDOVER_END_FRACTION)

    def lookup(self, phase: float) -> tuple[float, float]:
        """(alpha_H, M_H/m) at a phase; phases past 1 wrap into the next stride."""
        position = (phase % 1.0) * self.samples
        i = int(position)
        if i >= self.samples:  # a phase a hair below 0 gives 1.0 % 1.0 == 1.0
            i = self.samples - 1
        frac = position - i
        a, m = self.angle_rad, self.moment_Nm_per_kg
        return a[i] + frac * (a[i + 1] - a[i]), m[i] + frac * (m[i + 1] - m[i])


UNLOADED_FRACTION = 0.03
"""The normative moment is over (toe-off) once it has fallen to this fraction of its peak;
the swing guide (server/control/swing.py) may take over from there."""
HANDOVER_START_FRACTION = 0.5
HANDOVER_END_FRACTION = 0.1
"""The cable hands its share to the prosthesis while the normative moment falls from 70 %
to 10 % of its peak (server/allocation.py, `cable_share`)."""


def falling_phase(moment_Nm_per_kg: list[float], fraction: float) -> float:
    """The phase after the moment's peak where it has fallen below `fraction` of the peak."""
    peak_index = max(range(len(moment_Nm_per_kg)), key=moment_Nm_per_kg.__getitem__)
    peak = moment_Nm_per_kg[peak_index]
    for i in range(peak_index, len(moment_Nm_per_kg)):
        if moment_Nm_per_kg[i] < fraction * peak:
            return i / len(moment_Nm_per_kg)
    return 1.0


class ReferenceGenerator:
    """Eq. (24) for the present tick, plus the previewed command."""

    __slots__ = (
        "command_phase",
        "normative_angle_rad",
        "normative_torque_Nm",
        "preview_s",
        "stiffness_Nm_per_rad",
        "table",
        "user_mass_kg",
    )

    def __init__(
        self,
        table: ReferenceTable,
        user_mass_kg: float,
        stiffness_Nm_per_rad_kg: float,
        preview_s: float,
    ) -> None:
        self.table = table
        self.user_mass_kg = user_mass_kg
        self.stiffness_Nm_per_rad = user_mass_kg * stiffness_Nm_per_rad_kg
        self.preview_s = preview_s
        self.normative_angle_rad = 0.0
        self.normative_torque_Nm = 0.0
        self.command_phase = 0.0

    def set_user(self, user_mass_kg: float, stiffness_Nm_per_rad_kg: float) -> None:
        self.user_mass_kg = user_mass_kg
        self.stiffness_Nm_per_rad = user_mass_kg * stiffness_Nm_per_rad_kg

    def reference_torque_Nm(self, phase: float, ankle_angle_rad: float) -> float:
        """M_ref of eq. (24) now; also keeps alpha_H and M_H of now for telemetry."""
        angle_h, moment_h = self.table.lookup(phase)
        self.normative_angle_rad = angle_h
        self.normative_torque_Nm = self.user_mass_kg * moment_h
        return self.normative_torque_Nm + self.stiffness_Nm_per_rad * (ankle_angle_rad - angle_h)

    def command_torque_Nm(
        self,
        phase: float,
        stride_time_s: float,
        ankle_angle_rad: float,
        ankle_velocity_rad_s: float,
    ) -> float:
        """Eq. (24) `preview_s` ahead; the phase is not advanced while held at 1."""
        preview = max(self.preview_s, 0.0)
        ahead = phase if phase >= 1.0 else phase + preview / stride_time_s
        self.command_phase = ahead
        angle_h, moment_h = self.table.lookup(ahead)
        angle = ankle_angle_rad + preview * ankle_velocity_rad_s
        return self.user_mass_kg * moment_h + self.stiffness_Nm_per_rad * (angle - angle_h)
