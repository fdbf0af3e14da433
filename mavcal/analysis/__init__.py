"""Cogging analysis: from waveforms to a harmonic model with quality figures.

``fit_waveforms`` / ``analyze`` (:mod:`.fit`) are the entry points; :mod:`.compare`
compares two calibrations of one motor.
"""

from .fit import FitResult, analyze, fit_waveforms

__all__ = ["FitResult", "analyze", "fit_waveforms"]
