"""The one error of the identification: a recording that cannot give trustworthy values."""

from __future__ import annotations


class IdentificationError(ValueError):
    """An experiment missing, cut short, too small, or a fit that failed or is non-physical.

    The message names the experiment and the problem, on one line.
    """
