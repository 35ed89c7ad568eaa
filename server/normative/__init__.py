"""Normative gait curves: ankle, knee and thigh versus gait phase, stride time and toe-off.

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer. The ankle angle alpha_H and moment M_H/m come from Moore et al. 2015 (CC0), the knee and
thigh angles and the stride timing from a few fitted coefficients of Bovi et al. 2011; the fits
are shipped in ``fits.json`` and are rebuilt with ``tools/fit_normative.py``. Phase 0 is heel
strike; dorsiflexion, knee flexion and plantarflexion moment are positive.
"""

from server.normative.curves import (
    NORMATIVE_SPEED_RANGE_M_S,
    SUPPORTED_SPEED_RANGE_M_S,
    GaitCurves,
    normative_curves,
    stride_time_s,
    toe_off_phase,
)
from server.normative.reference import (
    AnkleReferenceCurves,
    ReferenceCurveError,
    ankle_reference,
    load_reference_csv,
)

__all__ = [
    "NORMATIVE_SPEED_RANGE_M_S",
    "SUPPORTED_SPEED_RANGE_M_S",
    "AnkleReferenceCurves",
    "GaitCurves",
    "ReferenceCurveError",
    "ankle_reference",
    "load_reference_csv",
    "normative_curves",
    "stride_time_s",
    "toe_off_phase",
]
