"""Comparing units (dissertation ch. 5): TRR after vs before, outliers, yield.

Pure functions on arrays. TRR values are dimensionless ratios (see docs/fleet.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OUTLIER_Z = 3.5  # modified z-score beyond which a unit is flagged (Iglewicz & Hoaglin)


@dataclass(frozen=True)
class OriginFit:
    """Least-squares line through the origin, ``y = slope * x`` (Fig 5.13)."""

    slope: float
    r2: float  # 1 - SS_res / SS_tot, SS_tot about the mean of y (negative when worse than a constant)
    points: int


def fit_through_origin(x: np.ndarray, y: np.ndarray) -> OriginFit:
    """Slope minimizing sum (y - k x)^2: k = sum(xy) / sum(x^2); R² about the mean of y.

    Needs two points with some x != 0; R² is nan when all y are equal.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 2 or not np.any(x):
        raise ValueError("a line through the origin needs two points with x != 0")
    slope = float(np.dot(x, y) / np.dot(x, x))
    ss_res = float(np.sum((y - slope * x) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return OriginFit(slope, 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"), int(x.size))


def residual_outliers(x: np.ndarray, y: np.ndarray, slope: float, z: float = OUTLIER_Z) -> np.ndarray:
    """Units whose distance from the fleet's line is unusual: modified z-score of the residual
    ``0.6745 (r - median r) / MAD`` beyond ``z``. Robust: one wild unit does not hide itself by
    inflating the spread. Nothing is flagged when the residuals have no spread (MAD 0)."""
    r = np.asarray(y, float) - slope * np.asarray(x, float)
    deviation = np.abs(r - np.median(r))
    mad = float(np.median(deviation))
    if mad == 0.0:
        return np.zeros(r.shape, bool)
    return 0.6745 * deviation / mad > z


@dataclass(frozen=True)
class FleetYield:
    passed: int
    units: int

    @property
    def percent(self) -> float:
        return 100.0 * self.passed / self.units if self.units else float("nan")


def fleet_yield(passed: np.ndarray) -> FleetYield:
    """Share of units whose latest calibration passed verification."""
    passed = np.asarray(passed, bool)
    return FleetYield(int(passed.sum()), int(passed.size))
