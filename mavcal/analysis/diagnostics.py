"""A model held against data: the views a report plots (waveforms, friction, spectrum, residual).

The data are prepared exactly as ``fit`` prepares them (sweep correction, the model's own
angle-offset correction if it made one), then compared with the model as written in the
file -- so a report shows how well *this* model explains *these* recordings, even when
they are not the recordings it was fitted to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import CoggingModel
from ..waveform import Waveform
from .fit import FitResult, profile_of
from .friction import FrictionCurve, friction_curve
from .points import Points, build_points
from .selection import joint_fit
from .selection import residual as fit_residual
from .spectrum import amplitude_spectrum, noise_floor, sampling
from .sweep import MotorConstants

AVERAGE_BINS = 1024  # angle bins of the plotted direction averages (at most)


@dataclass
class Diagnostics:
    points: Points  # prepared data (wrapped angles, corrected sweeps)
    cogging_data: np.ndarray  # data minus mean and friction scalar x direction: what the model should match
    residual: np.ndarray  # cogging_data minus the model
    spectrum: np.ndarray  # amplitude per order of the direction-averaged data (index = order)
    floor: np.ndarray  # Rayleigh noise floor per order, from the residual spectrum
    friction: FrictionCurve | None
    bin_angle_rad: np.ndarray  # centres of the averaging bins
    bin_average: dict[int, np.ndarray]  # direction -> binned mean effort (nan in empty bins)

    @property
    def residual_rms(self) -> float:
        w = self.points.weights()
        return float(np.sqrt(np.sum(w * self.residual**2) / np.sum(w)))


def diagnose(model: CoggingModel, waveforms: list[Waveform], motor: MotorConstants | None = None,
             fit: FitResult | None = None) -> Diagnostics:
    """Compare ``model`` with ``waveforms`` (see the module docstring). ``fit``: the fit that
    made ``model`` from ``waveforms``; its prepared points are used instead of preparing them again."""
    if motor is None:
        motor = MotorConstants.from_profile(profile_of(waveforms))
    top = max([h.order for h in model.harmonics] or [1])
    max_order = int(model.quality.get("max_order") or max(2 * top, 64))
    if fit is not None and fit.model is model:
        points = fit.points  # already offset-corrected
    else:
        points = build_points(waveforms, motor, max_order)
        offset = (model.friction.get("angle_offset") or {})
        if offset.get("corrected") and points.both_directions:
            points = points.shifted(float(offset["offset_rad"]))
    friction_scalar = float(model.friction.get("scalar") or 0.0) if points.both_directions else 0.0
    mean = float(np.sum(points.weights() * (points.effort - friction_scalar * points.direction)) / np.sum(points.weights()))
    cogging_data = points.effort - mean - friction_scalar * points.direction
    residual = cogging_data - model.evaluate(points.angle_rad)
    searched = min(max_order, sampling(points.angle_rad).resolvable_order)
    # The data's own spectrum without leakage: the model's orders fitted jointly to these data,
    # every other order from the spectrum of what that fit leaves (on non-uniform angles a
    # strong order leaks into all others if projected alone).
    kept = [h.order for h in model.harmonics if h.order <= searched]
    fit = joint_fit(points, kept)
    spectrum = amplitude_spectrum(points.angle_rad, fit_residual(points, fit), searched, points.weights())
    floor = noise_floor(spectrum, exclude=set(kept))
    spectrum[list(fit.orders)] = fit.amplitudes
    curve = friction_curve(points, points.effort - mean - model.evaluate(points.angle_rad))
    bins = int(min(AVERAGE_BINS, max(8, len(points) // 4)))
    index = np.minimum((points.angle_rad / (2 * math.pi) * bins).astype(np.int64), bins - 1)
    averages = {}
    for d in (1, -1):
        mask = points.direction == d
        if mask.any():
            n = np.bincount(index[mask], minlength=bins)
            total = np.bincount(index[mask], weights=points.effort[mask] - mean, minlength=bins)
            with np.errstate(invalid="ignore", divide="ignore"):
                averages[d] = np.where(n > 0, total / np.maximum(n, 1), np.nan)
    centres = (np.arange(bins) + 0.5) * 2 * math.pi / bins
    return Diagnostics(points, cogging_data, residual, spectrum, floor, curve, centres, averages)
