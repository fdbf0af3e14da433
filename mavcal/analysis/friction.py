"""Friction separation: what differs between forward and backward travel.

Friction always opposes motion, cogging depends only on angle. So with both directions,
cogging is the direction average and friction half the difference -- as a scalar (the
direction coefficient of the joint fit, :mod:`.selection`) and as a function of angle
(half the forward-minus-backward difference of the data with the cogging model removed,
in angle bins). A direction-dependent angle offset (hysteresis, encoder or estimator lag)
shows as the two waveforms being shifted copies of each other; it is measured from the
phases of each direction's own fit and corrected when it is significant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..harmonics import fit_harmonics
from .points import Points

OFFSET_SIGNIFICANCE = 3.0  # standard errors an angle offset must exceed to be corrected
_FRICTION_BINS = 64


@dataclass(frozen=True)
class AngleOffset:
    """Forward waveform = backward waveform shifted: ``fwd(θ) = bwd(θ + offset)`` [rad]."""

    offset_rad: float
    stderr_rad: float

    @property
    def significant(self) -> bool:
        return abs(self.offset_rad) > OFFSET_SIGNIFICANCE * self.stderr_rad

    def as_dict(self, corrected: bool) -> dict:
        return {"offset_rad": self.offset_rad, "stderr_rad": _finite(self.stderr_rad),
                "significant": self.significant, "corrected": corrected,
                "convention": "forward(angle) = backward(angle + offset); corrected by angle + direction*offset/2"}


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def direction_offset(points: Points, orders, min_snr: float = 5.0) -> AngleOffset | None:
    """Angle offset between the forward and backward waveforms, from the harmonic ``orders``.

    Each direction is fitted on its own; the phase difference at order k is ``k*offset``.
    The offset is the least-squares shift over the orders clearly above their uncertainty,
    searched within half a period of the highest such order (beyond that it is ambiguous)
    and weighted by the phase uncertainties. None when there is nothing to compare.
    """
    if not points.both_directions or not len(orders):
        return None
    fits = [fit_harmonics(points.angle_rad[points.direction == d], points.effort[points.direction == d], orders)
            for d in (1, -1)]
    fwd, bwd = fits
    se2 = fwd.phase_stderr_rad**2 + bwd.phase_stderr_rad**2
    good = (fwd.amplitudes > min_snr * fwd.amplitude_stderr) & (bwd.amplitudes > min_snr * bwd.amplitude_stderr) & np.isfinite(se2)
    if not good.any():
        return None
    k = fwd.orders[good].astype(float)
    dphi = fwd.phases_rad[good] - bwd.phases_rad[good]
    w = 1.0 / se2[good]
    # fwd(θ) = bwd(θ + δ): a cos(kθ + φf) = a cos(kθ + kδ + φb)  =>  φf - φb = kδ (mod 2π)
    half_period = math.pi / k.max()
    grid = np.linspace(-half_period, half_period, 2001)
    cost = (w * (1 - np.cos(dphi[None, :] - grid[:, None] * k[None, :]))).sum(axis=1)
    delta = float(grid[np.argmin(cost)])
    for _ in range(3):  # Gauss-Newton on the wrapped phase residuals
        r = np.angle(np.exp(1j * (dphi - k * delta)))
        delta += float(np.sum(w * k * r) / np.sum(w * k * k))
    stderr = float(1.0 / math.sqrt(np.sum(w * k * k)))
    return AngleOffset(delta, stderr)


@dataclass(frozen=True)
class FrictionCurve:
    """Half the forward-minus-backward difference per angle bin [effort unit]."""

    angle_rad: np.ndarray  # bin centres
    friction: np.ndarray  # nan where a bin lacks one of the directions
    noise_sigma: float  # per-point noise implied by the bin-to-bin scatter (an upper bound)


def friction_curve(points: Points, cogging_residual: np.ndarray) -> FrictionCurve | None:
    """Friction vs angle from ``cogging_residual`` = data minus (offset + cogging model)."""
    if not points.both_directions:
        return None
    per_direction = min((points.direction == d).sum() for d in (1, -1))
    bins = int(min(_FRICTION_BINS, max(4, per_direction // 4)))
    index = np.minimum((points.angle_rad / (2 * math.pi) * bins).astype(np.int64), bins - 1)
    means, counts = [], []
    for d in (1, -1):
        mask = points.direction == d
        n = np.bincount(index[mask], minlength=bins)
        s = np.bincount(index[mask], weights=cogging_residual[mask], minlength=bins)
        with np.errstate(invalid="ignore", divide="ignore"):
            means.append(np.where(n > 0, s / np.maximum(n, 1), np.nan))
        counts.append(n)
    friction = (means[0] - means[1]) / 2.0
    centres = (np.arange(bins) + 0.5) * 2 * math.pi / bins
    both = (counts[0] > 0) & (counts[1] > 0)
    sigma = float("nan")
    if both.sum() > 2:
        # var of a bin's half difference = sigma^2/4 * (1/n_fwd + 1/n_bwd) (+ any real variation)
        scale = 0.25 * (1.0 / counts[0][both] + 1.0 / counts[1][both])
        sigma = float(np.sqrt(np.var(friction[both], ddof=1) / np.mean(scale)))
    return FrictionCurve(centres, friction, sigma)
